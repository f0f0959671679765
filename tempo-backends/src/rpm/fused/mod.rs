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
//! embeddings, biases, `e0` and the narrow input projections stay `f32` at every precision. Same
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
        let dict = load_state_dict(cfg, &file)?;
        Self::from_state_dict(cfg, &dict, precision, Isa::detect())
    }

    /// The step of a checked `state_dict` (PyTorch names and layout) at `precision` on `isa`
    /// (one of [`Isa::available`]).
    pub fn from_state_dict(cfg: &RpmConfig, dict: &StateDict, precision: Precision, isa: Isa) -> Result<Self> {
        super::state_dict::check_state_dict(cfg, dict).map_err(|r| Error::model_file("<state dict>", r))?;
        if !Isa::available().contains(&isa) {
            return Err(Error::backend(
                "fused",
                format!("this CPU has no {} instructions (it has {:?})", isa.name(), Isa::available()),
            ));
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

    /// Bytes of weights one decision with a slice of `n_t` actions reads, counting the action
    /// encoder's recurrent matrix once per action after the first (embeddings: one row each).
    pub fn bytes_per_decision(&self, n_t: usize) -> usize {
        let once = [&self.obs_fc1, &self.obs_fc2, &self.act_ih, &self.v_fc2, &self.core_ih, &self.core_hh]
            .iter()
            .chain([&&self.head_fc1, &&self.head_fc2])
            .map(|m| m.weight_bytes())
            .sum::<usize>();
        once + n_t.saturating_sub(1) * self.act_hh.weight_bytes() + 3 * self.cfg.d * 4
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
            // v_prev is ignored where first = 1, even when it is NaN.
            let first = first.data[row];
            if first != 1.0 {
                check_finite("step-graph input `v_prev`", &v_prev.data[row..row + 1])?;
            }
            v.push(self.decide(
                &features.data[row * f..(row + 1) * f],
                &slice.data[row * n_t * a..(row + 1) * n_t * a],
                first,
                v_prev.data[row],
                positions[row],
                &task.data[row * cfg.tasks..(row + 1) * cfg.tasks],
                &mut next[row * s..(row + 1) * s],
            ));
        }
        // Inputs are finite and the activations clamped: a NaN here comes from the weight file.
        check_finite("fused step output `v`", &v)?;
        check_finite("fused step output `state_next`", &next)?;
        Ok(vec![Tensor { shape: vec![b, 1], data: v }, Tensor { shape: vec![b, s], data: next }])
    }
}
