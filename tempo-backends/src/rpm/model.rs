//! The RPM as a burn module (`docs/MONITOR.md`, "Network"), with the one-decision step and the
//! batched, teacher-forced sequence forward used for training.
//!
//! Parameters are kept in burn's layout (`Linear` weights `[in, out]`; the recurrent layers of
//! `cell.rs`); `torch.rs` converts them from and to PyTorch's `state_dict`, which is
//! what `rpm.safetensors` holds. The action GRU runs packed (rows sorted by slice length, each row
//! exactly `n_t` steps).

use burn::module::Param;
use burn::nn::Embedding;
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use super::cell::{CellState, Mlp, RnnCell};
use super::data::SeqBatch;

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
    /// `z_o = obs.fc2(ReLU(obs.fc1(features)))`.
    pub(crate) fn z_o(&self, features: Tensor<2>) -> Tensor<2> {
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
