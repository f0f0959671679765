//! The RPM as a burn module (`docs/MONITOR.md`, "Network"), with the one-decision step and the
//! batched, teacher-forced sequence forward used for training.
//!
//! Parameters are kept in burn's layout (`Linear` weights `[in, out]`; the fused recurrent
//! weights `[in, G * d]` with the gate column blocks in PyTorch's order, r, z, n for a GRU and i,
//! f, g, o for an LSTM). [`Rpm::to_torch`] and [`Rpm::from_torch`] convert from and to PyTorch's
//! `state_dict` (names of `docs/MONITOR.md`, `Linear` weights `[out, in]`, GRU rows r, z, n), which
//! is what `rpm.safetensors` holds.
//!
//! The recurrent layers are written here rather than taken from `burn::nn`: the gates are fused
//! (one matmul per input and step instead of three), the action GRU runs packed (rows sorted by
//! slice length, each row exactly `n_t` steps), and their parameters map one to one onto
//! `torch.nn.GRU` / `GRUCell` / `LSTMCell`.

use std::collections::BTreeMap;

use burn::module::Param;
use burn::nn::{Embedding, Linear};
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, tanh};
use burn::tensor::module::linear;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tempo_core::{Error, Result};

use super::config::{Core, RpmConfig};
use super::train::EpisodeSeq;

/// A PyTorch `state_dict`: key -> tensor in PyTorch's layout.
pub type StateDict = BTreeMap<String, crate::Tensor>;

/// `fc2(ReLU(fc1(x)))`.
#[derive(Module, Debug)]
pub struct Mlp {
    /// First layer.
    pub fc1: Linear,
    /// Second layer.
    pub fc2: Linear,
}

impl Mlp {
    /// `fc2(ReLU(fc1(x)))`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(relu(self.fc1.forward(x)))
    }
}

/// A GRU or LSTM cell with PyTorch's equations and fused gate weights.
#[derive(Module, Debug)]
pub struct RnnCell {
    /// `[in, G * d]`: PyTorch's `weight_ih` transposed.
    pub weight_ih: Param<Tensor<2>>,
    /// `[d, G * d]`: PyTorch's `weight_hh` transposed.
    pub weight_hh: Param<Tensor<2>>,
    /// `[G * d]`.
    pub bias_ih: Param<Tensor<1>>,
    /// `[G * d]`.
    pub bias_hh: Param<Tensor<1>>,
    /// Hidden width `d`.
    pub hidden: usize,
    /// LSTM (gates i, f, g, o) rather than GRU (gates r, z, n).
    pub lstm: bool,
}

/// The state of a recurrent cell: `h`, plus `c` for an LSTM.
#[derive(Debug, Clone)]
pub struct CellState {
    /// Hidden state `[B, d]`.
    pub h: Tensor<2>,
    /// LSTM cell state `[B, d]`.
    pub c: Option<Tensor<2>>,
}

impl CellState {
    /// Rows `start..start + len`.
    fn rows(&self, start: usize, len: usize) -> CellState {
        CellState {
            h: self.h.clone().narrow(0, start, len),
            c: self.c.clone().map(|c| c.narrow(0, start, len)),
        }
    }

    /// Rows of several states, stacked.
    fn cat(states: Vec<CellState>) -> CellState {
        let lstm = states[0].c.is_some();
        let (hs, cs): (Vec<_>, Vec<_>) = states.into_iter().map(|s| (s.h, s.c)).unzip();
        CellState {
            h: Tensor::cat(hs, 0),
            c: lstm.then(|| Tensor::cat(cs.into_iter().flatten().collect(), 0)),
        }
    }

    /// `[B, S]`: `h` for a GRU, `concat(h, c)` for an LSTM (`docs/MONITOR.md`).
    pub fn flat(self) -> Tensor<2> {
        match self.c {
            None => self.h,
            Some(c) => Tensor::cat(vec![self.h, c], 1),
        }
    }
}

impl RnnCell {
    /// A cell from PyTorch's fused tensors: `weight_ih [G * d, in]`, `weight_hh [G * d, d]`,
    /// `bias_ih`, `bias_hh [G * d]`, rows in gate order (r, z, n or i, f, g, o).
    pub fn from_torch(
        weight_ih: &crate::Tensor,
        weight_hh: &crate::Tensor,
        bias_ih: &crate::Tensor,
        bias_hh: &crate::Tensor,
        lstm: bool,
        device: &Device,
    ) -> RnnCell {
        let gates = if lstm { 4 } else { 3 };
        let w = |t: &crate::Tensor| {
            let (rows, cols) = (t.shape[0], t.shape[1]);
            Param::from_data(TensorData::new(transposed(&t.data, rows, cols), [cols, rows]), device)
        };
        let b = |t: &crate::Tensor| Param::from_data(TensorData::new(t.data.clone(), [t.data.len()]), device);
        RnnCell {
            weight_ih: w(weight_ih),
            weight_hh: w(weight_hh),
            bias_ih: b(bias_ih),
            bias_hh: b(bias_hh),
            hidden: weight_hh.shape[0] / gates,
            lstm,
        }
    }

    /// Zero state for `rows` rows.
    pub fn zeros(&self, rows: usize, device: &Device) -> CellState {
        let z = || Tensor::zeros([rows, self.hidden], device);
        CellState { h: z(), c: self.lstm.then(z) }
    }

    /// A state from its flat `[B, S]` form.
    pub fn unflat(&self, state: Tensor<2>) -> CellState {
        let d = self.hidden;
        if self.lstm {
            CellState { h: state.clone().narrow(1, 0, d), c: Some(state.narrow(1, d, d)) }
        } else {
            CellState { h: state, c: None }
        }
    }

    /// One step: `x [B, in]`, `state` -> the next state.
    pub fn step(&self, x: Tensor<2>, state: CellState) -> CellState {
        let d = self.hidden;
        let gi = linear(x, self.weight_ih.val(), Some(self.bias_ih.val()));
        let gh = linear(state.h.clone(), self.weight_hh.val(), Some(self.bias_hh.val()));
        match state.c {
            None => {
                // torch.nn.GRUCell: r = s(W_ir x + b_ir + W_hr h + b_hr), z likewise,
                // n = tanh(W_in x + b_in + r * (W_hn h + b_hn)), h' = (1 - z) * n + z * h.
                let rz = sigmoid(gi.clone().narrow(1, 0, 2 * d) + gh.clone().narrow(1, 0, 2 * d));
                let r = rz.clone().narrow(1, 0, d);
                let z = rz.narrow(1, d, d);
                let n = tanh(gi.narrow(1, 2 * d, d) + r * gh.narrow(1, 2 * d, d));
                let h = z.clone().neg().add_scalar(1.0) * n + z * state.h;
                CellState { h, c: None }
            }
            Some(c) => {
                // torch.nn.LSTMCell: gates i, f, g, o; c' = f * c + i * g, h' = o * tanh(c').
                let g = gi + gh;
                let i = sigmoid(g.clone().narrow(1, 0, d));
                let f = sigmoid(g.clone().narrow(1, d, d));
                let gg = tanh(g.clone().narrow(1, 2 * d, d));
                let o = sigmoid(g.narrow(1, 3 * d, d));
                let c = f * c + i * gg;
                CellState { h: o * tanh(c.clone()), c: Some(c) }
            }
        }
    }
}

/// The recurrent progress monitor (`docs/MONITOR.md`). Field names are the PyTorch names.
#[derive(Module, Debug)]
pub struct Rpm {
    /// `obs.fc1: Linear(F, d)`, `obs.fc2: Linear(d, d)`.
    pub obs: Mlp,
    /// `act_gru: GRU(A, d)`, one layer.
    pub act_gru: RnnCell,
    /// `len_emb: Embedding(n_max + 1, d)`.
    pub len_emb: Embedding,
    /// `e0 [d]`: `z_v` at the first decision.
    pub e0: Param<Tensor<1>>,
    /// `v.fc1: Linear(1, d)`, `v.fc2: Linear(d, d)`.
    pub v: Mlp,
    /// `pos_emb: Embedding(t_max, d)`.
    pub pos_emb: Embedding,
    /// `core: GRUCell(d, d)` or `LSTMCell(d, d)`.
    pub core: RnnCell,
    /// `task_emb: Embedding(T, d)`.
    pub task_emb: Embedding,
    /// `head.fc1: Linear(3d, hh)`, `head.fc2: Linear(hh, 1)`.
    pub head: Mlp,
    /// `n_max`.
    pub n_max: usize,
    /// `t_max`.
    pub t_max: usize,
}

/// Where `z_v` comes from in a step.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // built once per step and consumed at once
pub enum Prev {
    /// The first decision of every row: `z_v = e0`.
    First,
    /// No row is first: `z_v = v_branch(v_prev)`, `v_prev [B, 1]`.
    Value(Tensor<2>),
    /// The contract's formula `z_v = first * e0 + (1 - first) * v_branch(v_prev)`, both `[B, 1]`.
    Mixed {
        /// `first [B, 1]`.
        first: Tensor<2>,
        /// `v_prev [B, 1]`.
        v_prev: Tensor<2>,
    },
}

/// Per-decision choices of one training forward pass (rows in the batch's decision order,
/// [`SeqBatch::row`]).
#[derive(Debug, Clone, Default)]
pub struct SeqControl {
    /// `teacher[r]`: decision `r` (not the first of its episode) gets the label `y_{t-1}` as
    /// `v_prev`; otherwise, and when `None`, the network's own previous estimate (detached).
    pub teacher: Option<Vec<bool>>,
    /// `Some(keep)`: also run the HCR pass, in which decision `r`'s features are zeroed unless
    /// `keep[r]`. It uses the same `v_prev` as the unmasked pass.
    pub keep: Option<Vec<bool>>,
}

/// Logits of [`Rpm::forward_sequence`], one per decision in the batch's decision order.
#[derive(Debug, Clone)]
pub struct SeqOutput {
    /// `[N]` logits of `v_t` (`v_t = sigmoid(logit)`).
    pub logits: Tensor<1>,
    /// `[N]` logits of the HCR pass, when [`SeqControl::keep`] was given.
    pub masked_logits: Option<Tensor<1>>,
}

impl Rpm {
    /// A freshly initialised monitor: PyTorch's default initialisation (`Linear`, GRU and LSTM
    /// weights and biases `U(-1/sqrt(fan), 1/sqrt(fan))`, embeddings and `e0` `N(0, 1)`), drawn
    /// from a ChaCha8 stream seeded with `seed`, so the same seed gives the same weights on every
    /// device.
    pub fn new(cfg: &RpmConfig, seed: u64, device: &Device) -> Result<Rpm> {
        cfg.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut dict = StateDict::new();
        let mut fan_in = 1;
        for (key, shape) in torch_shapes(cfg) {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = if key.ends_with("emb.weight") || key == "e0" {
                (0..n).map(|_| normal(&mut rng)).collect()
            } else {
                // A Linear's bound is 1/sqrt(in) for weight and bias (its weight comes first);
                // a recurrent layer's is 1/sqrt(hidden).
                if key.starts_with("act_gru") || key.starts_with("core") {
                    fan_in = cfg.d;
                } else if key.ends_with(".weight") {
                    fan_in = shape[1];
                }
                let k = 1.0 / (fan_in as f32).sqrt();
                (0..n).map(|_| (rng.random::<f32>() * 2.0 - 1.0) * k).collect()
            };
            dict.insert(key, crate::Tensor { shape, data });
        }
        Rpm::from_torch(cfg, &dict, device)
    }

    /// Builds the module from a PyTorch `state_dict`; fails with [`Error::ModelFile`] (naming
    /// the key) unless its keys and shapes are exactly [`torch_shapes`].
    pub fn from_torch(cfg: &RpmConfig, dict: &StateDict, device: &Device) -> Result<Rpm> {
        cfg.validate()?;
        super::weights::check_state_dict(cfg, dict)
            .map_err(|reason| Error::model_file("<state dict>", reason))?;
        let get = |key: &str| -> Result<&crate::Tensor> {
            dict.get(key).ok_or_else(|| Error::model_file("<state dict>", format!("key `{key}` missing")))
        };
        let param2 = |key: &str, transpose: bool| -> Result<Param<Tensor<2>>> {
            let t = get(key)?;
            let (rows, cols) = (t.shape[0], t.shape[1]);
            let data = if transpose { transposed(&t.data, rows, cols) } else { t.data.clone() };
            let shape = if transpose { [cols, rows] } else { [rows, cols] };
            Ok(Param::from_data(TensorData::new(data, shape), device))
        };
        let param1 = |key: &str| -> Result<Param<Tensor<1>>> {
            let t = get(key)?;
            Ok(Param::from_data(TensorData::new(t.data.clone(), [t.data.len()]), device))
        };
        let lin = |prefix: &str| -> Result<Linear> {
            Ok(Linear {
                weight: param2(&format!("{prefix}.weight"), true)?,
                bias: Some(param1(&format!("{prefix}.bias"))?),
            })
        };
        let mlp = |prefix: &str| -> Result<Mlp> {
            Ok(Mlp { fc1: lin(&format!("{prefix}.fc1"))?, fc2: lin(&format!("{prefix}.fc2"))? })
        };
        let emb = |key: &str| -> Result<Embedding> { Ok(Embedding { weight: param2(key, false)? }) };
        let rnn = |prefix: &str, suffix: &str, lstm: bool| -> Result<RnnCell> {
            let part = |name: &str| get(&format!("{prefix}.{name}{suffix}"));
            Ok(RnnCell::from_torch(
                part("weight_ih")?,
                part("weight_hh")?,
                part("bias_ih")?,
                part("bias_hh")?,
                lstm,
                device,
            ))
        };
        Ok(Rpm {
            obs: mlp("obs")?,
            act_gru: rnn("act_gru", "_l0", false)?,
            len_emb: emb("len_emb.weight")?,
            e0: param1("e0")?,
            v: mlp("v")?,
            pos_emb: emb("pos_emb.weight")?,
            core: rnn("core", "", cfg.core == Core::Lstm)?,
            task_emb: emb("task_emb.weight")?,
            head: mlp("head")?,
            n_max: cfg.n_max,
            t_max: cfg.t_max,
        })
    }

    /// The PyTorch `state_dict` of the module (names of `docs/MONITOR.md`, PyTorch's layout).
    pub fn to_torch(&self) -> Result<StateDict> {
        fn host<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
            t.try_into_vec_as::<f32>().map_err(|e| Error::backend("burn", e))
        }
        let mut dict = StateDict::new();
        let put2 = |dict: &mut StateDict, key: String, p: &Param<Tensor<2>>, transpose: bool| -> Result<()> {
            let [rows, cols] = p.val().dims();
            let data = host(p.val())?;
            let (shape, data) = if transpose {
                (vec![cols, rows], transposed(&data, rows, cols))
            } else {
                (vec![rows, cols], data)
            };
            dict.insert(key, crate::Tensor { shape, data });
            Ok(())
        };
        let put1 = |dict: &mut StateDict, key: String, p: &Param<Tensor<1>>| -> Result<()> {
            let data = host(p.val())?;
            dict.insert(key, crate::Tensor { shape: vec![data.len()], data });
            Ok(())
        };
        for (prefix, mlp) in [("obs", &self.obs), ("v", &self.v), ("head", &self.head)] {
            for (name, l) in [("fc1", &mlp.fc1), ("fc2", &mlp.fc2)] {
                put2(&mut dict, format!("{prefix}.{name}.weight"), &l.weight, true)?;
                let bias = l.bias.as_ref().expect("every Linear of the RPM has a bias");
                put1(&mut dict, format!("{prefix}.{name}.bias"), bias)?;
            }
        }
        for (prefix, suffix, cell) in [("act_gru", "_l0", &self.act_gru), ("core", "", &self.core)] {
            put2(&mut dict, format!("{prefix}.weight_ih{suffix}"), &cell.weight_ih, true)?;
            put2(&mut dict, format!("{prefix}.weight_hh{suffix}"), &cell.weight_hh, true)?;
            put1(&mut dict, format!("{prefix}.bias_ih{suffix}"), &cell.bias_ih)?;
            put1(&mut dict, format!("{prefix}.bias_hh{suffix}"), &cell.bias_hh)?;
        }
        for (key, e) in [("len_emb", &self.len_emb), ("pos_emb", &self.pos_emb), ("task_emb", &self.task_emb)]
        {
            put2(&mut dict, format!("{key}.weight"), &e.weight, false)?;
        }
        put1(&mut dict, "e0".into(), &self.e0)?;
        Ok(dict)
    }

    /// `z_o = obs.fc2(ReLU(obs.fc1(features)))`.
    fn z_o(&self, features: Tensor<2>) -> Tensor<2> {
        self.obs.forward(features)
    }

    /// The head's logit, `head.fc2(ReLU(head.fc1(concat(z_o, h, z_g))))`, `[B, 1]`.
    fn logit(&self, z_o: Tensor<2>, h: Tensor<2>, z_g: Tensor<2>) -> Tensor<2> {
        self.head.forward(Tensor::cat(vec![z_o, h, z_g], 1))
    }

    /// One decision for `B` rows (the step graph of `docs/MONITOR.md`):
    /// `features [B, F]`, `slice [B, n_t, A]` (every row `n_t` actions, `1 <= n_t <= n_max`),
    /// `t [B]` decision indices, `task [B, T]` (one-hot), `state [B, S]` (zeros at the first
    /// decision) -> `v [B, 1]` and `state_next [B, S]`.
    ///
    /// # Panics
    ///
    /// On shapes that do not fit the config (the step graph checks them first).
    pub fn forward_step(
        &self,
        features: Tensor<2>,
        slice: Tensor<3>,
        prev: Prev,
        t: Tensor<1, Int>,
        task: Tensor<2>,
        state: Tensor<2>,
    ) -> (Tensor<2>, Tensor<2>) {
        let [b, n_t, a] = slice.dims();
        let device = slice.device();
        assert!((1..=self.n_max).contains(&n_t), "n_t = {n_t} outside 1..={}", self.n_max);
        // act_gru over exactly the n_t actions, h0 = 0.
        let mut h = self.act_gru.zeros(b, &device);
        for s in 0..n_t {
            h = self.act_gru.step(slice.clone().narrow(1, s, 1).reshape([b, a]), h);
        }
        let len = Tensor::<1, Int>::from_data(TensorData::new(vec![n_t as i64; b], [b]), &device);
        let z_a = h.h + self.len_emb.weight.val().select(0, len);
        let z_o = self.z_o(features);
        let p_t = self.pos_emb.weight.val().select(0, t.clamp_max((self.t_max - 1) as i64));
        let base = z_o.clone() + z_a + p_t;
        let z = base + self.z_v(prev);
        let state = self.core.step(z, self.core.unflat(state));
        let z_g = task.matmul(self.task_emb.weight.val());
        let v = sigmoid(self.logit(z_o, state.h.clone(), z_g));
        (v, state.flat())
    }

    /// `z_v` of a step: `[1, d]` (broadcast) or `[B, d]`.
    fn z_v(&self, prev: Prev) -> Tensor<2> {
        let e0 = || self.e0.val().unsqueeze_dim(0);
        match prev {
            Prev::First => e0(),
            Prev::Value(v_prev) => self.v.forward(v_prev),
            Prev::Mixed { first, v_prev } => {
                first.clone() * e0() + first.neg().add_scalar(1.0) * self.v.forward(v_prev)
            }
        }
    }

    /// The action GRU over every decision of `batch`, packed: rows sorted by `n_t` (longest
    /// first), each run exactly `n_t` steps. Returns `[N, d]` in the packed order.
    fn act_packed(&self, batch: &SeqBatch, device: &Device) -> Tensor<2> {
        let a = batch.action_dim;
        let mut h = self.act_gru.zeros(batch.act_ks[0], device);
        let mut done = Vec::new();
        for (s, &k) in batch.act_ks.iter().enumerate() {
            let x = Tensor::from_data(TensorData::new(batch.act_x[s].clone(), [k, a]), device);
            h = self.act_gru.step(x, h);
            let next = batch.act_ks.get(s + 1).copied().unwrap_or(0);
            if next < k {
                // Rows next..k have n_t = s + 1: their output is the GRU's at step n_t - 1.
                done.push(h.h.clone().narrow(0, next, k - next));
                if next > 0 {
                    h = h.rows(0, next);
                }
            }
        }
        done.reverse();
        Tensor::cat(done, 0)
    }

    /// The teacher-forced sequence forward over a batch of episodes (training and evaluation).
    ///
    /// Without teacher forcing and masking it computes what the step graph computes decision by
    /// decision, `v_prev` being the previous estimate; with [`SeqControl::teacher`] a decision's
    /// `v_prev` is its previous label instead. The network's own estimate is always detached.
    ///
    /// # Panics
    ///
    /// When `control.teacher` or `control.keep` does not hold one entry per decision of `batch`.
    pub fn forward_sequence(&self, batch: &SeqBatch, control: &SeqControl) -> SeqOutput {
        let device = self.e0.val().device();
        let n = batch.n;
        for v in [&control.teacher, &control.keep].into_iter().flatten() {
            assert_eq!(v.len(), n, "SeqControl needs one entry per decision of the batch");
        }
        let int = |v: &[i64]| Tensor::<1, Int>::from_data(TensorData::new(v.to_vec(), [v.len()]), &device);
        let rows = Tensor::<1, Int>::from_data(TensorData::new(batch.act_rows.clone(), [n]), &device);
        let z_a = self.act_packed(batch, &device).select(0, rows)
            + self.len_emb.weight.val().select(0, int(&batch.len_idx));
        let p_t = self.pos_emb.weight.val().select(0, int(&batch.pos));
        let features =
            Tensor::<2>::from_data(TensorData::new(batch.features.clone(), [n, batch.feature_dim]), &device);
        let z_o = self.z_o(features);
        let base = z_o.clone() + z_a.clone() + p_t.clone();
        let masked = control.keep.as_ref().map(|keep| {
            let f = batch.feature_dim;
            let mut data = batch.features.clone();
            for (r, kept) in keep.iter().enumerate() {
                if !kept {
                    data[r * f..(r + 1) * f].fill(0.0);
                }
            }
            let z_o = self.z_o(Tensor::from_data(TensorData::new(data, [n, f]), &device));
            let base = z_o.clone() + z_a + p_t;
            (z_o, base)
        });
        let halves = if masked.is_some() { 2 } else { 1 };
        let z_g_all = self.task_emb.weight.val().select(0, int(&batch.tasks));

        let (mut logits, mut masked_logits) = (Vec::new(), Vec::new());
        let mut state = self.core.zeros(halves * batch.ks[0], &device);
        let mut own: Option<Tensor<2>> = None;
        for (l, (&k, &off)) in batch.ks.iter().zip(&batch.offsets).enumerate() {
            let both = |x: Tensor<2>| if halves == 2 { Tensor::cat(vec![x.clone(), x], 0) } else { x };
            let (mut z, z_o_l) = match &masked {
                None => (base.clone().narrow(0, off, k), z_o.clone().narrow(0, off, k)),
                Some((z_o_m, base_m)) => (
                    Tensor::cat(vec![base.clone().narrow(0, off, k), base_m.clone().narrow(0, off, k)], 0),
                    Tensor::cat(vec![z_o.clone().narrow(0, off, k), z_o_m.clone().narrow(0, off, k)], 0),
                ),
            };
            let prev = if l == 0 {
                Prev::First
            } else {
                let own_l = own.take().expect("set at every decision").narrow(0, 0, k);
                let v_prev = match &control.teacher {
                    None => own_l,
                    Some(teacher) => {
                        let tf: Vec<f32> =
                            (off..off + k).map(|r| if teacher[r] { 1.0 } else { 0.0 }).collect();
                        let y: Vec<f32> = (0..k).map(|j| batch.labels[batch.offsets[l - 1] + j]).collect();
                        if tf.iter().all(|&m| m == 0.0) {
                            own_l
                        } else {
                            let y = Tensor::<2>::from_data(TensorData::new(y, [k, 1]), &device);
                            if tf.iter().all(|&m| m == 1.0) {
                                y
                            } else {
                                let m = Tensor::<2>::from_data(TensorData::new(tf, [k, 1]), &device);
                                own_l * m.clone().neg().add_scalar(1.0) + y * m
                            }
                        }
                    }
                };
                Prev::Value(both(v_prev))
            };
            z = z + self.z_v(prev);
            let prev_k = state.h.dims()[0] / halves;
            if prev_k > k {
                state = if halves == 2 {
                    CellState::cat(vec![state.rows(0, k), state.rows(prev_k, k)])
                } else {
                    state.rows(0, k)
                };
            }
            state = self.core.step(z, state);
            let logit = self.logit(z_o_l, state.h.clone(), both(z_g_all.clone().narrow(0, 0, k)));
            let un = if halves == 2 {
                masked_logits.push(logit.clone().narrow(0, k, k));
                logit.narrow(0, 0, k)
            } else {
                logit
            };
            own = Some(sigmoid(un.clone()).detach());
            logits.push(un);
        }
        let flat = |v: Vec<Tensor<2>>| Tensor::cat(v, 0).reshape([n]);
        SeqOutput { logits: flat(logits), masked_logits: masked.map(|_| flat(masked_logits)) }
    }
}

/// Episodes laid out for [`Rpm::forward_sequence`].
///
/// Episodes are sorted by length (longest first, ties in batch order); decision rows are
/// decision-major: row `offsets[l] + j` is decision `l` of sorted episode `j`, for
/// `j < ks[l]`, the number of episodes longer than `l`. Padding is never computed: the core runs
/// `ks[l]` rows at decision `l`, and the action GRU runs each slice exactly `n_t` steps.
#[derive(Debug, Clone)]
pub struct SeqBatch {
    pub(crate) feature_dim: usize,
    pub(crate) action_dim: usize,
    /// Total decisions `N`.
    pub(crate) n: usize,
    /// Sorted position -> index in the batch.
    pub(crate) order: Vec<usize>,
    /// Decisions of each sorted episode.
    pub(crate) lens: Vec<usize>,
    pub(crate) ks: Vec<usize>,
    pub(crate) offsets: Vec<usize>,
    /// `[N, F]`.
    pub(crate) features: Vec<f32>,
    /// `[N]`.
    pub(crate) labels: Vec<f32>,
    /// `[N]`, `min(t, t_max - 1)`.
    pub(crate) pos: Vec<i64>,
    /// `[N]`, `n_t`.
    pub(crate) len_idx: Vec<i64>,
    /// `[B]` task of each sorted episode.
    pub(crate) tasks: Vec<i64>,
    /// Packed action GRU: rows active at step `s` and their inputs `[act_ks[s], A]`.
    pub(crate) act_ks: Vec<usize>,
    pub(crate) act_x: Vec<Vec<f32>>,
    /// `[N]`: decision row -> packed row.
    pub(crate) act_rows: Vec<i64>,
}

impl SeqBatch {
    /// Lays out `episodes`; fails with [`Error::Shape`] when one does not fit `cfg`
    /// (`features.len() != F`, `slice.len() != n_t * A`, `n_t` outside `1..=n_max`, a task
    /// `>= T`, or no decisions).
    pub fn new(cfg: &RpmConfig, episodes: &[&EpisodeSeq]) -> Result<SeqBatch> {
        if episodes.is_empty() {
            return Err(Error::Shape {
                what: "episodes in a batch".into(),
                expected: 1,
                got: 0,
                hint: "pass at least one episode",
            });
        }
        for (i, ep) in episodes.iter().enumerate() {
            check_episode(cfg, ep, i)?;
        }
        let mut order: Vec<usize> = (0..episodes.len()).collect();
        order.sort_by_key(|&i| std::cmp::Reverse(episodes[i].decisions.len()));
        let lens: Vec<usize> = order.iter().map(|&i| episodes[i].decisions.len()).collect();
        let max_len = lens[0];
        let ks: Vec<usize> = (0..max_len).map(|l| lens.iter().filter(|&&n| n > l).count()).collect();
        let offsets: Vec<usize> =
            ks.iter().scan(0, |acc, &k| Some(std::mem::replace(acc, *acc + k))).collect();
        let n: usize = lens.iter().sum();
        let (f, a) = (cfg.feature_dim, cfg.action_dim);
        let mut batch = SeqBatch {
            feature_dim: f,
            action_dim: a,
            n,
            order: order.clone(),
            lens,
            ks: ks.clone(),
            offsets,
            features: Vec::with_capacity(n * f),
            labels: Vec::with_capacity(n),
            pos: Vec::with_capacity(n),
            len_idx: Vec::with_capacity(n),
            tasks: order.iter().map(|&i| episodes[i].task as i64).collect(),
            act_ks: Vec::new(),
            act_x: Vec::new(),
            act_rows: vec![0; n],
        };
        let mut decisions = Vec::with_capacity(n);
        for (l, &k) in ks.iter().enumerate() {
            for &i in &order[..k] {
                let dec = &episodes[i].decisions[l];
                batch.features.extend_from_slice(&dec.features);
                batch.labels.push(dec.label);
                batch.pos.push(dec.t.min(cfg.t_max - 1) as i64);
                batch.len_idx.push(dec.n_t as i64);
                decisions.push(dec);
            }
        }
        let mut packed: Vec<usize> = (0..n).collect();
        packed.sort_by_key(|&r| std::cmp::Reverse(decisions[r].n_t));
        for (p, &r) in packed.iter().enumerate() {
            batch.act_rows[r] = p as i64;
        }
        let longest = decisions[packed[0]].n_t;
        for s in 0..longest {
            let k = packed.iter().take_while(|&&r| decisions[r].n_t > s).count();
            batch.act_ks.push(k);
            batch.act_x.push(
                packed[..k]
                    .iter()
                    .flat_map(|&r| decisions[r].slice[s * a..(s + 1) * a].iter().copied())
                    .collect(),
            );
        }
        Ok(batch)
    }

    /// Total decisions `N`.
    pub fn decisions(&self) -> usize {
        self.n
    }

    /// The row of decision `l` of batch episode `i`.
    ///
    /// # Panics
    ///
    /// When the batch has no episode `i` or it has no decision `l`.
    pub fn row(&self, i: usize, l: usize) -> usize {
        let j = self.order.iter().position(|&o| o == i).expect("episode index within the batch");
        assert!(l < self.lens[j], "decision {l} of an episode with {} decisions", self.lens[j]);
        self.offsets[l] + j
    }

    /// Per-episode values (one per row) regrouped by batch episode, in decision order.
    pub fn per_episode<T: Copy>(&self, rows: &[T]) -> Vec<Vec<T>> {
        let mut out = vec![Vec::new(); self.order.len()];
        for (j, &i) in self.order.iter().enumerate() {
            out[i] = (0..self.lens[j]).map(|l| rows[self.offsets[l] + j]).collect();
        }
        out
    }
}

/// Fails with [`Error::Shape`] when episode `index` does not fit `cfg`.
pub(crate) fn check_episode(cfg: &RpmConfig, ep: &EpisodeSeq, index: usize) -> Result<()> {
    let shape = |what: String, expected: usize, got: usize, hint: &'static str| Error::Shape {
        what,
        expected,
        got,
        hint,
    };
    if ep.decisions.is_empty() {
        return Err(shape(
            format!("decisions of episode {index}"),
            1,
            0,
            "an episode needs at least one decision",
        ));
    }
    if ep.task >= cfg.tasks {
        return Err(shape(
            format!("task index of episode {index} (want < tasks = {})", cfg.tasks),
            cfg.tasks,
            ep.task,
            "task indices count from 0; raise `tasks` in the monitor config or fix the index",
        ));
    }
    for (l, dec) in ep.decisions.iter().enumerate() {
        if dec.features.len() != cfg.feature_dim {
            return Err(shape(
                format!("features of episode {index}, decision {l}"),
                cfg.feature_dim,
                dec.features.len(),
                "the features must have the monitor's feature_dim",
            ));
        }
        if !(1..=cfg.n_max).contains(&dec.n_t) {
            return Err(shape(
                format!("n_t of episode {index}, decision {l} (want 1..={})", cfg.n_max),
                cfg.n_max,
                dec.n_t,
                "a candidate slice holds 1 to n_max actions",
            ));
        }
        if dec.slice.len() != dec.n_t * cfg.action_dim {
            return Err(shape(
                format!("slice of episode {index}, decision {l} (n_t = {}, A = {})", dec.n_t, cfg.action_dim),
                dec.n_t * cfg.action_dim,
                dec.slice.len(),
                "a slice holds n_t * action_dim values, row-major",
            ));
        }
    }
    Ok(())
}

/// Every key of the PyTorch `state_dict` with its PyTorch shape, in `docs/MONITOR.md`'s order.
pub fn torch_shapes(cfg: &RpmConfig) -> Vec<(String, Vec<usize>)> {
    let (f, d, hh, a) = (cfg.feature_dim, cfg.d, cfg.hh, cfg.action_dim);
    let g = cfg.core.gates();
    let mut out: Vec<(String, Vec<usize>)> = Vec::new();
    let lin = |out: &mut Vec<(String, Vec<usize>)>, name: &str, i: usize, o: usize| {
        out.push((format!("{name}.weight"), vec![o, i]));
        out.push((format!("{name}.bias"), vec![o]));
    };
    lin(&mut out, "obs.fc1", f, d);
    lin(&mut out, "obs.fc2", d, d);
    for (name, shape) in [
        ("weight_ih_l0", vec![3 * d, a]),
        ("weight_hh_l0", vec![3 * d, d]),
        ("bias_ih_l0", vec![3 * d]),
        ("bias_hh_l0", vec![3 * d]),
    ] {
        out.push((format!("act_gru.{name}"), shape));
    }
    out.push(("len_emb.weight".into(), vec![cfg.n_max + 1, d]));
    out.push(("e0".into(), vec![d]));
    lin(&mut out, "v.fc1", 1, d);
    lin(&mut out, "v.fc2", d, d);
    out.push(("pos_emb.weight".into(), vec![cfg.t_max, d]));
    for (name, shape) in [
        ("weight_ih", vec![g * d, d]),
        ("weight_hh", vec![g * d, d]),
        ("bias_ih", vec![g * d]),
        ("bias_hh", vec![g * d]),
    ] {
        out.push((format!("core.{name}"), shape));
    }
    out.push(("task_emb.weight".into(), vec![cfg.tasks, d]));
    lin(&mut out, "head.fc1", 3 * d, hh);
    lin(&mut out, "head.fc2", hh, 1);
    out
}

/// Row-major `[rows, cols]` -> `[cols, rows]`.
fn transposed(data: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; data.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = data[r * cols + c];
        }
    }
    out
}

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::rpm::train::Decision;

    fn dev() -> Device {
        Device::flex()
    }

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.try_into_vec_as::<f32>().unwrap()
    }

    fn t1(data: Vec<f32>) -> crate::Tensor {
        crate::Tensor { shape: vec![data.len()], data }
    }

    fn t2(rows: usize, cols: usize, data: Vec<f32>) -> crate::Tensor {
        crate::Tensor::new(vec![rows, cols], data).unwrap()
    }

    fn sig(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    /// Episodes of lengths `lens` with varying slice lengths, tasks and features.
    pub(crate) fn episodes(cfg: &RpmConfig, lens: &[usize]) -> Vec<EpisodeSeq> {
        lens.iter()
            .enumerate()
            .map(|(e, &len)| EpisodeSeq {
                task: e % cfg.tasks,
                decisions: (0..len)
                    .map(|l| {
                        let n_t = 1 + (e * 7 + l * 3) % cfg.n_max;
                        let wave = |i: usize, s: f32| ((e * 31 + l * 17 + i) as f32 * s).sin();
                        Decision {
                            features: (0..cfg.feature_dim).map(|i| wave(i, 0.37)).collect(),
                            slice: (0..n_t * cfg.action_dim).map(|i| wave(i, 0.71)).collect(),
                            n_t,
                            t: l,
                            label: (l + 1) as f32 / (len + 1) as f32,
                        }
                    })
                    .collect(),
            })
            .collect()
    }

    #[test]
    fn parameter_counts() {
        // small(8, 2, 5): d = 32, hh = 32, n_max = 32, t_max = 64, A = 5, T = 2.
        //   obs.fc1 8*32 + 32 = 288, obs.fc2 32*32 + 32 = 1056
        //   act_gru 3*32*5 + 3*32*32 + 2*96 = 480 + 3072 + 192 = 3744
        //   len_emb 33*32 = 1056, e0 32, v.fc1 1*32 + 32 = 64, v.fc2 1056, pos_emb 64*32 = 2048
        //   core (GRUCell) 3*32*32 * 2 + 2*96 = 6336, task_emb 2*32 = 64
        //   head.fc1 96*32 + 32 = 3104, head.fc2 32 + 1 = 33
        //   total 18881
        let small = RpmConfig::small(8, 2, 5);
        assert_eq!(Rpm::new(&small, 0, &dev()).unwrap().num_params(), 18881);
        let lstm = small.with_core(Core::Lstm);
        assert_eq!(Rpm::new(&lstm, 0, &dev()).unwrap().num_params(), 18881 + 4 * 32 * 64 + 256 - 6336);
        let paper = RpmConfig::paper(128, 8, 5);
        let n = Rpm::new(&paper, 0, &dev()).unwrap().num_params();
        println!("paper(128, 8, 5) parameters: {n}");
        assert_eq!(n, paper.num_params());
        assert_eq!(n, 2_201_409);
        assert!((2_000_000..2_500_000).contains(&n), "{n}");
        assert_eq!(torch_shapes(&paper).iter().map(|(_, s)| s.iter().product::<usize>()).sum::<usize>(), n);
    }

    #[test]
    fn gru_cell_follows_pytorch_gate_order_r_z_n() {
        // d = 1, in = 1: weight_ih rows [r, z, n] = [0.5, -0.3, 0.8], weight_hh [0.2, 0.4, -0.6],
        // bias_ih [0.1, 0.2, 0.3], bias_hh [-0.1, 0.05, 0.2]; x = 0.7, h = -0.4.
        let cell = RnnCell::from_torch(
            &t2(3, 1, vec![0.5, -0.3, 0.8]),
            &t2(3, 1, vec![0.2, 0.4, -0.6]),
            &t1(vec![0.1, 0.2, 0.3]),
            &t1(vec![-0.1, 0.05, 0.2]),
            false,
            &dev(),
        );
        let (x, h) = (0.7f64, -0.4f64);
        let r = sig(0.5 * x + 0.1 + 0.2 * h - 0.1);
        let z = sig(-0.3 * x + 0.2 + 0.4 * h + 0.05);
        let n = (0.8 * x + 0.3 + r * (-0.6 * h + 0.2)).tanh();
        let want = (1.0 - z) * n + z * h;
        let xs = Tensor::<2>::from_data([[0.7f32]], &dev());
        let state = CellState { h: Tensor::from_data([[-0.4f32]], &dev()), c: None };
        let got = host(cell.step(xs, state).h)[0] as f64;
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
    }

    #[test]
    fn lstm_cell_follows_pytorch_gate_order_i_f_g_o() {
        let cell = RnnCell::from_torch(
            &t2(4, 1, vec![0.5, -0.3, 0.8, 0.1]),
            &t2(4, 1, vec![0.2, 0.4, -0.6, 0.3]),
            &t1(vec![0.1, 0.2, 0.3, -0.2]),
            &t1(vec![-0.1, 0.05, 0.2, 0.1]),
            true,
            &dev(),
        );
        let (x, h, c) = (0.7f64, -0.4f64, 0.9f64);
        let i = sig(0.5 * x + 0.1 + 0.2 * h - 0.1);
        let f = sig(-0.3 * x + 0.2 + 0.4 * h + 0.05);
        let g = (0.8 * x + 0.3 - 0.6 * h + 0.2).tanh();
        let o = sig(0.1 * x - 0.2 + 0.3 * h + 0.1);
        let c2 = f * c + i * g;
        let h2 = o * c2.tanh();
        let state = cell.unflat(Tensor::from_data([[-0.4f32, 0.9]], &dev()));
        let next = cell.step(Tensor::from_data([[0.7f32]], &dev()), state).flat();
        let got = host(next);
        assert!(
            (got[0] as f64 - h2).abs() < 1e-6 && (got[1] as f64 - c2).abs() < 1e-6,
            "{got:?} vs {h2} {c2}"
        );
    }

    #[test]
    fn state_dict_is_pytorch_layout_and_round_trips() {
        let cfg = RpmConfig::small(3, 2, 2).with_d(4).with_hh(5).with_n_max(3).with_t_max(4);
        let model = Rpm::new(&cfg, 1, &dev()).unwrap();
        let dict = model.to_torch().unwrap();
        let keys: Vec<_> =
            torch_shapes(&cfg).into_iter().map(|(k, s)| (k.clone(), dict[&k].shape.clone(), s)).collect();
        assert_eq!(keys.len(), 24);
        for (k, got, want) in &keys {
            assert_eq!(got, want, "{k}");
        }
        assert_eq!(dict["obs.fc1.weight"].shape, [4, 3]); // [out, in]
        assert_eq!(dict["act_gru.weight_ih_l0"].shape, [12, 2]);
        assert_eq!(dict["head.fc1.weight"].shape, [5, 12]);
        // z_o by hand from the PyTorch tensors: relu(W1 x + b1), then W2 . + b2.
        let x = [0.3f32, -1.2, 0.5];
        let (w1, b1) = (&dict["obs.fc1.weight"].data, &dict["obs.fc1.bias"].data);
        let (w2, b2) = (&dict["obs.fc2.weight"].data, &dict["obs.fc2.bias"].data);
        let hidden: Vec<f32> =
            (0..4).map(|o| (b1[o] + (0..3).map(|i| w1[o * 3 + i] * x[i]).sum::<f32>()).max(0.0)).collect();
        let want: Vec<f32> =
            (0..4).map(|o| b2[o] + (0..4).map(|i| w2[o * 4 + i] * hidden[i]).sum::<f32>()).collect();
        let got = host(model.z_o(Tensor::from_data([x], &dev())));
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-6, "{got:?} vs {want:?}");
        }
        let again = Rpm::from_torch(&cfg, &dict, &dev()).unwrap().to_torch().unwrap();
        assert_eq!(again, dict);
    }

    #[test]
    fn the_seed_fixes_the_weights() {
        let cfg = RpmConfig::small(8, 2, 5);
        let a = Rpm::new(&cfg, 7, &dev()).unwrap().to_torch().unwrap();
        let b = Rpm::new(&cfg, 7, &dev()).unwrap().to_torch().unwrap();
        #[allow(deprecated)]
        let on_ndarray = Rpm::new(&cfg, 7, &Device::ndarray()).unwrap().to_torch().unwrap();
        let c = Rpm::new(&cfg, 8, &dev()).unwrap().to_torch().unwrap();
        assert_eq!(a, b);
        assert_eq!(a, on_ndarray);
        assert_ne!(a, c);
        // PyTorch's bounds: obs.fc1 (in 8) within 1/sqrt(8), the GRUs within 1/sqrt(d).
        assert!(a["obs.fc1.weight"].data.iter().all(|w| w.abs() <= 1.0 / 8f32.sqrt()));
        assert!(a["core.weight_hh"].data.iter().all(|w| w.abs() <= 1.0 / 32f32.sqrt()));
    }

    #[test]
    fn batches_sort_episodes_and_pack_slices() {
        let cfg = RpmConfig::small(2, 2, 1).with_n_max(4);
        let eps = episodes(&cfg, &[2, 3, 1]);
        let refs: Vec<&EpisodeSeq> = eps.iter().collect();
        let b = SeqBatch::new(&cfg, &refs).unwrap();
        // Sorted by length: episode 1 (3), 0 (2), 2 (1); decision-major rows.
        assert_eq!(b.order, [1, 0, 2]);
        assert_eq!(b.ks, [3, 2, 1]);
        assert_eq!(b.offsets, [0, 3, 5]);
        assert_eq!(b.decisions(), 6);
        assert_eq!(b.row(0, 1), 4);
        assert_eq!(b.row(1, 2), 5);
        let ids: Vec<Vec<usize>> = b.per_episode(&(0..6).collect::<Vec<usize>>());
        assert_eq!(ids, [vec![1, 4], vec![0, 3, 5], vec![2]]);
        // The packed GRU runs, at step s, the rows with n_t > s.
        let n_ts: Vec<usize> = (0..6).map(|r| b.len_idx[r] as usize).collect();
        assert_eq!(b.act_ks.len(), *n_ts.iter().max().unwrap());
        for (s, &k) in b.act_ks.iter().enumerate() {
            assert_eq!(k, n_ts.iter().filter(|&&n| n > s).count());
        }
        let e = SeqBatch::new(&cfg, &[]).unwrap_err();
        assert!(matches!(e, Error::Shape { .. }), "{e}");
        let mut bad = eps[0].clone();
        bad.decisions[1].n_t = 5;
        let e = SeqBatch::new(&cfg, &[&bad]).unwrap_err().to_string();
        assert!(e.contains("n_t of episode 0, decision 1 (want 1..=4)"), "{e}");
    }
}
