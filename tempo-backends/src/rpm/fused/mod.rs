//! The RPM's one-decision step on tempowam's own CPU kernels (runtime `fused`): the network of
//! `docs/MONITOR.md` written out layer by layer over `rpm.safetensors`, at any precision.
//!
//! At batch 1 a decision is a chain of matrix-vector products whose cost is the bytes of weights
//! they read. The general runtimes pay a dispatch per node on top (ONNX Runtime runs about 15 nodes
//! per action of the slice at `int8`); here one call runs the whole decision with no allocation:
//! the action encoder's `n_t` input projections, its hidden-to-hidden product per further action
//! with the gates fused after it, the core cell and the head. At `int8` the action encoder's
//! recurrent matrix is 0.37 MB, so it stays in a core's L2 across the actions of a slice.
//!
//! The weights are quantised when the step is opened (`bf16` and `int8`: see [`kernels`]); the
//! embeddings, biases, `e0`, and the matrices with fewer than 8 rows or columns (the action
//! encoder's and `v.fc1`'s input projections, the head's last layer) stay `f32` at every precision. Same
//! inputs and outputs as every other runtime's step graph, any batch `B >= 1` (row by row).

mod activations;
pub mod kernels;

use std::path::Path;

use tempo_core::{Error, Result, check_finite};

use super::config::{Core, RpmConfig};
use super::inputs::{StepShape, check_step_inputs};
use super::state_dict::{StateDict, load_state_dict};
use super::{Precision, SAFETENSORS_FILE};
use crate::graph::{Graph, Tensor};
use crate::runtime::Runtime;
pub use kernels::Isa;
use kernels::{Matrix, Scratch};

/// The RPM's step graph on the fused kernels.
#[derive(Debug)]
pub struct FusedRpmStep {
    cfg: RpmConfig,
    precision: Precision,
    isa: Isa,
    obs_fc1: Matrix,
    obs_fc2: Matrix,
    act_ih: Matrix,
    act_hh: Matrix,
    len_emb: Vec<f32>,
    e0: Vec<f32>,
    v_fc1: Matrix,
    v_fc2: Matrix,
    pos_emb: Vec<f32>,
    core_ih: Matrix,
    core_hh: Matrix,
    task_emb: Vec<f32>,
    head_fc1: Matrix,
    head_fc2: Matrix,
    buf: Buffers,
}

/// Every intermediate of a decision, allocated once.
#[derive(Debug, Default)]
struct Buffers {
    scratch: Scratch,
    hidden: Vec<f32>,
    z_o: Vec<f32>,
    h_act: Vec<f32>,
    gi: Vec<f32>,
    gh: Vec<f32>,
    z: Vec<f32>,
    z_v: Vec<f32>,
    head_in: Vec<f32>,
    head_hidden: Vec<f32>,
}

impl FusedRpmStep {
    /// Loads `rpm.safetensors` (`path` is the file or the monitor folder) at `precision`, on the
    /// best instruction set this CPU has.
    pub fn open(cfg: &RpmConfig, path: &Path, precision: Precision) -> Result<Self> {
        cfg.validate()?;
        let file = if path.is_dir() { path.join(SAFETENSORS_FILE) } else { path.to_path_buf() };
        // load_state_dict checks the keys and shapes, naming the file
        Self::build(cfg, &load_state_dict(cfg, &file)?, precision, Isa::detect())
    }

    /// The step of a checked `state_dict` (PyTorch names and layout) at `precision` on `isa`
    /// (one of [`Isa::available`]).
    pub fn from_state_dict(
        cfg: &RpmConfig,
        dict: &StateDict,
        precision: Precision,
        isa: Isa,
    ) -> Result<Self> {
        super::state_dict::check_state_dict(cfg, dict).map_err(|r| Error::model_file("<state dict>", r))?;
        Self::build(cfg, dict, precision, isa)
    }

    /// [`FusedRpmStep::from_state_dict`] of a dictionary whose keys and shapes were checked.
    fn build(cfg: &RpmConfig, dict: &StateDict, precision: Precision, isa: Isa) -> Result<Self> {
        if !Isa::available().contains(&isa) {
            return Err(Error::backend(
                "fused",
                format!("this CPU has no {} instructions (it has {:?})", isa.name(), Isa::available()),
            ));
        }
        // A NaN weight would vanish into int8's codes (its row's scale ignores it): refuse it here.
        for (key, t) in dict {
            check_finite(&format!("weight `{key}`"), &t.data)?;
        }
        let data = |key: &str| dict[key].data.clone();
        let matrix = |weight: &str, bias: &str| {
            let w = &dict[weight];
            Matrix::new(&w.data, w.shape[0], w.shape[1], data(bias), precision)
        };
        let linear = |prefix: &str| matrix(&format!("{prefix}.weight"), &format!("{prefix}.bias"));
        let d = cfg.d;
        let buf = Buffers {
            hidden: vec![0.0; d],
            z_o: vec![0.0; d],
            h_act: vec![0.0; d],
            gi: vec![0.0; cfg.core.gates().max(3) * d],
            gh: vec![0.0; cfg.core.gates().max(3) * d],
            z: vec![0.0; d],
            z_v: vec![0.0; d],
            head_in: vec![0.0; 3 * d],
            head_hidden: vec![0.0; cfg.hh],
            ..Buffers::default()
        };
        Ok(FusedRpmStep {
            cfg: *cfg,
            precision,
            isa,
            obs_fc1: linear("obs.fc1"),
            obs_fc2: linear("obs.fc2"),
            act_ih: matrix("act_gru.weight_ih_l0", "act_gru.bias_ih_l0"),
            act_hh: matrix("act_gru.weight_hh_l0", "act_gru.bias_hh_l0"),
            len_emb: data("len_emb.weight"),
            e0: data("e0"),
            v_fc1: linear("v.fc1"),
            v_fc2: linear("v.fc2"),
            pos_emb: data("pos_emb.weight"),
            core_ih: matrix("core.weight_ih", "core.bias_ih"),
            core_hh: matrix("core.weight_hh", "core.bias_hh"),
            task_emb: data("task_emb.weight"),
            head_fc1: linear("head.fc1"),
            head_fc2: linear("head.fc2"),
            buf,
        })
    }

    /// The precision its weights are stored at.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The instruction set its kernels run.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// One row of the batch: `v` and the core's next state (written over `state`).
    #[allow(clippy::too_many_arguments)]
    fn decide(
        &mut self,
        features: &[f32],
        slice: &[f32],
        first: f32,
        v_prev: f32,
        t: usize,
        task: &[f32],
        state: &mut [f32],
    ) -> f32 {
        let (cfg, isa, d) = (self.cfg, self.isa, self.cfg.d);
        let b = &mut self.buf;
        // z_o = obs.fc2(ReLU(obs.fc1(features)))
        self.obs_fc1.apply(isa, &mut b.scratch, features, &mut b.hidden);
        b.hidden.iter_mut().for_each(|v| *v = v.max(0.0));
        self.obs_fc2.apply(isa, &mut b.scratch, &b.hidden, &mut b.z_o);
        // z_a = act_gru(slice)[n_t - 1] + len_emb[n_t], from h = 0 (whose product is the bias)
        let n_t = slice.len() / cfg.action_dim;
        b.h_act.fill(0.0);
        let (gi, gh) = (&mut b.gi[..3 * d], &mut b.gh[..3 * d]);
        for (i, action) in slice.chunks_exact(cfg.action_dim).enumerate() {
            self.act_ih.apply(isa, &mut b.scratch, action, gi);
            if i == 0 {
                gh.copy_from_slice(self.act_hh.bias());
            } else {
                self.act_hh.apply(isa, &mut b.scratch, &b.h_act, gh);
            }
            activations::gru(isa, gi, gh, &mut b.h_act);
        }
        let len = &self.len_emb[n_t * d..(n_t + 1) * d];
        let pos = &self.pos_emb[t.min(cfg.t_max - 1) * d..][..d];
        // z_v = first * e0 + (1 - first) * v.fc2(ReLU(v.fc1(v_prev))): e0 alone where first = 1
        if first == 1.0 {
            b.z_v.copy_from_slice(&self.e0);
        } else {
            self.v_fc1.apply(isa, &mut b.scratch, &[v_prev], &mut b.hidden);
            b.hidden.iter_mut().for_each(|v| *v = v.max(0.0));
            self.v_fc2.apply(isa, &mut b.scratch, &b.hidden, &mut b.z_v);
            if first != 0.0 {
                b.z_v.iter_mut().zip(&self.e0).for_each(|(z, e)| *z = first * e + (1.0 - first) * *z);
            }
        }
        for j in 0..d {
            b.z[j] = b.z_o[j] + b.h_act[j] + len[j] + b.z_v[j] + pos[j];
        }
        // h_t = core(z, h_{t-1})
        let g = cfg.core.gates() * d;
        let (gi, gh) = (&mut b.gi[..g], &mut b.gh[..g]);
        self.core_ih.apply(isa, &mut b.scratch, &b.z, gi);
        self.core_hh.apply(isa, &mut b.scratch, &state[..d], gh);
        match cfg.core {
            Core::Gru => activations::gru(isa, gi, gh, state),
            Core::Lstm => {
                gi.iter_mut().zip(gh.iter()).for_each(|(a, b)| *a += b);
                let (h, c) = state.split_at_mut(d);
                activations::lstm(gi, h, c);
            }
        }
        // v_t = sigmoid(head.fc2(ReLU(head.fc1(concat(z_o, h_t, z_g))))), z_g = task @ task_emb
        b.head_in[..d].copy_from_slice(&b.z_o);
        b.head_in[d..2 * d].copy_from_slice(&state[..d]);
        let z_g = &mut b.head_in[2 * d..];
        z_g.fill(0.0);
        for (&w, row) in task.iter().zip(self.task_emb.chunks_exact(d)) {
            if w != 0.0 {
                z_g.iter_mut().zip(row).for_each(|(z, r)| *z += w * r);
            }
        }
        self.head_fc1.apply(isa, &mut b.scratch, &b.head_in, &mut b.head_hidden);
        b.head_hidden.iter_mut().for_each(|v| *v = v.max(0.0));
        let mut logit = [0.0];
        self.head_fc2.apply(isa, &mut b.scratch, &b.head_hidden, &mut logit);
        activations::sigmoid(logit[0])
    }
}

impl Graph for FusedRpmStep {
    fn runtime(&self) -> Runtime {
        Runtime::Fused
    }

    fn run(&mut self, inputs: &[Tensor]) -> Result<Vec<Tensor>> {
        let cfg = self.cfg;
        let StepShape { b, n_t, positions } = check_step_inputs(&cfg, inputs, "fused")?;
        let [features, slice, first, v_prev, _, task, state] = inputs else { unreachable!("checked") };
        let (f, a, s) = (cfg.feature_dim, cfg.action_dim, cfg.state_dim());
        let mut v = Vec::with_capacity(b);
        let mut next = state.data.clone();
        for row in 0..b {
            v.push(self.decide(
                &features.data[row * f..(row + 1) * f],
                &slice.data[row * n_t * a..(row + 1) * n_t * a],
                first.data[row],
                v_prev.data[row],
                positions[row],
                &task.data[row * cfg.tasks..(row + 1) * cfg.tasks],
                &mut next[row * s..(row + 1) * s],
            ));
        }
        // Inputs and weights are finite and the activations clamped; a product can still overflow.
        check_finite("fused step output `v`", &v)?;
        check_finite("fused step output `state_next`", &next)?;
        Ok(vec![Tensor { shape: vec![b, 1], data: v }, Tensor { shape: vec![b, s], data: next }])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::StepInput;

    /// The committed GRU and LSTM fixtures (`tests/fixtures/rpm*`, d = 16, F = 12, T = 3).
    fn fixture(name: &str) -> (RpmConfig, StateDict) {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name);
        let card = crate::MonitorCard::load(&dir).unwrap();
        (card.config, load_state_dict(&card.config, &dir.join(SAFETENSORS_FILE)).unwrap())
    }

    fn input(cfg: &RpmConfig, i: usize, v_prev: Option<f32>, state: Vec<f32>) -> Vec<Tensor> {
        let n_t = 1 + i * 7 % 10;
        StepInput {
            features: (0..cfg.feature_dim).map(|k| ((i * 31 + k) as f32 * 0.37).sin()).collect(),
            slice: (0..n_t * cfg.action_dim).map(|k| ((i * 17 + k) as f32 * 0.53).cos()).collect(),
            n_t,
            v_prev,
            t: 5 * i,
            task: i % cfg.tasks,
            state,
        }
        .tensors(cfg)
    }

    /// `v` over 12 decisions, carrying the step's own state and estimates.
    fn episode(step: &mut FusedRpmStep, cfg: &RpmConfig) -> Vec<f32> {
        let (mut state, mut v_prev, mut out) = (vec![0.0; cfg.state_dim()], None, Vec::new());
        for i in 0..12 {
            let res = step.run(&input(cfg, i, v_prev, state)).unwrap();
            assert_eq!(
                (res[0].shape.as_slice(), res[1].shape.as_slice()),
                ([1, 1].as_slice(), [1, cfg.state_dim()].as_slice())
            );
            v_prev = Some(res[0].data[0]);
            state = res[1].data.clone();
            out.push(res[0].data[0]);
        }
        out
    }

    #[test]
    fn every_instruction_set_gives_the_portable_path_s_decisions() {
        for name in ["rpm", "rpm-lstm"] {
            let (cfg, dict) = fixture(name);
            for p in Precision::ALL {
                let base =
                    episode(&mut FusedRpmStep::from_state_dict(&cfg, &dict, p, Isa::Portable).unwrap(), &cfg);
                assert!(base.iter().all(|v| (0.0..=1.0).contains(v)), "{name} {p}: {base:?}");
                for isa in Isa::available() {
                    let mut step = FusedRpmStep::from_state_dict(&cfg, &dict, p, isa).unwrap();
                    assert_eq!((step.isa(), step.precision()), (isa, p));
                    let got = episode(&mut step, &cfg);
                    let diff = got.iter().zip(&base).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
                    assert!(diff <= 1e-5, "{name} {p} on {isa:?}: {diff:e}");
                }
            }
        }
    }

    #[test]
    fn rows_of_a_batch_are_decided_alone() {
        let (cfg, dict) = fixture("rpm-lstm");
        let mut step = FusedRpmStep::from_state_dict(&cfg, &dict, Precision::Int8, Isa::detect()).unwrap();
        // Row 0 is a first decision with a NaN v_prev (ignored), row 1 is not; the same n_t.
        let a = input(&cfg, 0, None, vec![0.0; cfg.state_dim()]);
        let mut b = input(&cfg, 3, Some(0.4), (0..cfg.state_dim()).map(|k| (k as f32 * 0.1).sin()).collect());
        b[1] = a[1].clone();
        let mut a_nan = a.clone();
        a_nan[3].data[0] = f32::NAN;
        let both: Vec<Tensor> = a_nan
            .iter()
            .zip(&b)
            .map(|(x, y)| {
                let mut shape = x.shape.clone();
                shape[0] = 2;
                Tensor::new(shape, [x.data.clone(), y.data.clone()].concat()).unwrap()
            })
            .collect();
        let out = step.run(&both).unwrap();
        let (ra, rb) = (step.run(&a).unwrap(), step.run(&b).unwrap());
        assert_eq!(out[0].data, [ra[0].data[0], rb[0].data[0]]);
        assert_eq!(out[1].data, [ra[1].data.clone(), rb[1].data.clone()].concat());
    }

    #[test]
    fn bad_inputs_and_bad_weights_are_errors_that_say_what_is_wrong() {
        let (cfg, dict) = fixture("rpm");
        let mut step = FusedRpmStep::from_state_dict(&cfg, &dict, Precision::Fp32, Isa::detect()).unwrap();
        assert_eq!(step.runtime(), Runtime::Fused);
        let good = input(&cfg, 1, Some(0.5), vec![0.0; cfg.state_dim()]);
        assert!(step.run(&good).is_ok());
        let e = step.run(&good[..6]).unwrap_err().to_string();
        assert!(e.contains("number of step-graph inputs"), "{e}");
        let mut bad = good.clone();
        bad[6] = Tensor::new(vec![1, 32], vec![0.0; 32]).unwrap();
        let e = step.run(&bad).unwrap_err().to_string();
        assert!(e.contains("input `state` of shape [1, 32] (want [1, 16])"), "{e}");
        let mut bad = good.clone();
        bad[4].data[0] = 2.5;
        let e = step.run(&bad).unwrap_err().to_string();
        assert!(e.contains("fused") && e.contains("input `t` holds 2.5"), "{e}");
        let mut bad = good.clone();
        bad[3].data[0] = f32::NAN;
        assert!(matches!(step.run(&bad).unwrap_err(), Error::NonFinite { .. }));
        // A NaN weight is refused when the step is built, at every precision.
        let mut broken = dict.clone();
        broken.get_mut("head.fc1.weight").unwrap().data[3] = f32::NAN;
        for p in Precision::ALL {
            let e = FusedRpmStep::from_state_dict(&cfg, &broken, p, Isa::detect()).unwrap_err();
            assert!(
                matches!(&e, Error::NonFinite { .. }) && e.to_string().contains("head.fc1.weight"),
                "{e}"
            );
        }
        // A missing key is refused when the step is built.
        let mut partial = dict.clone();
        partial.remove("core.weight_hh");
        let e = FusedRpmStep::from_state_dict(&cfg, &partial, Precision::Int8, Isa::detect()).unwrap_err();
        assert!(e.to_string().contains("key `core.weight_hh` missing"), "{e}");
    }
}
