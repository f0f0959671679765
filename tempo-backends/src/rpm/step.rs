//! The one-decision step graph of the RPM on burn (`docs/MONITOR.md`, "The one-decision step
//! graph"): one call per decision, the recurrent state carried by the caller.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use burn::prelude::*;
use tempo_core::{Error, Result};

use super::config::RpmConfig;
use super::inputs::{StepShape, check_step_inputs};
use super::model::{Prev, Rpm};
use super::{SAFETENSORS_FILE, burn_device, weights};
use crate::graph::{Graph, Tensor as HostTensor};
use crate::runtime::{BurnDevice, Runtime};

/// The RPM's step graph on a burn device.
///
/// Inputs, in order (all `f32`; the contract's batch is 1, any `B >= 1` works):
/// `features [B, F]`, `slice [B, n_t, A]` (`1 <= n_t <= n_max`), `first [B, 1]`,
/// `v_prev [B, 1]` (ignored where `first = 1`), `t [B]` (decision index, a whole number),
/// `task [B, T]` (one-hot), `state [B, S]` (zeros at the first decision).
/// Outputs: `v [B, 1]`, `state_next [B, S]`.
#[derive(Debug)]
pub struct BurnRpmStep {
    config: RpmConfig,
    model: Rpm,
    device: Device,
    runtime: Runtime,
}

impl BurnRpmStep {
    /// The input names, in order.
    pub const INPUTS: [&'static str; 7] = ["features", "slice", "first", "v_prev", "t", "task", "state"];
    /// The output names, in order.
    pub const OUTPUTS: [&'static str; 2] = ["v", "state_next"];

    /// Loads `rpm.safetensors` (`path` is the file or the monitor folder) onto `device`.
    pub fn open(config: &RpmConfig, path: &Path, device: BurnDevice) -> Result<Self> {
        config.validate()?;
        let dev = burn_device(device)?;
        let file = if path.is_dir() { path.join(SAFETENSORS_FILE) } else { path.to_path_buf() };
        let model = weights::load_safetensors(config, &file, &dev)?;
        Ok(BurnRpmStep { config: *config, model, device: dev, runtime: Runtime::Burn(device) })
    }

    /// The step graph of `model`, its weights copied onto `device` (without autodiff).
    pub fn from_model(config: &RpmConfig, model: &Rpm, device: BurnDevice) -> Result<Self> {
        let dev = burn_device(device)?;
        let model = Rpm::from_torch(config, &model.to_torch()?, &dev)?;
        Ok(BurnRpmStep { config: *config, model, device: dev, runtime: Runtime::Burn(device) })
    }

    /// The monitor's sizes.
    pub fn config(&self) -> &RpmConfig {
        &self.config
    }

    /// The state to feed at the first decision: zeros `[1, S]`.
    pub fn initial_state(&self) -> HostTensor {
        HostTensor { shape: vec![1, self.config.state_dim()], data: vec![0.0; self.config.state_dim()] }
    }

    fn forward(&self, inputs: &[HostTensor]) -> Result<Vec<HostTensor>> {
        let cfg = &self.config;
        let StepShape { b, n_t, positions } = check_step_inputs(cfg, inputs, "burn")?;
        let pos: Vec<i64> = positions.into_iter().map(|p| p as i64).collect();
        let [features, slice, first, v_prev, _t, task, state] = inputs else { unreachable!("checked") };
        let dev = &self.device;
        let tensor2 = |x: &HostTensor| {
            Tensor::<2>::from_data(TensorData::new(x.data.clone(), [x.shape[0], x.shape[1]]), dev)
        };
        let prev = if first.data.iter().all(|&f| f == 1.0) {
            Prev::First
        } else if first.data.iter().all(|&f| f == 0.0) {
            Prev::Value(tensor2(v_prev))
        } else {
            // v_prev is ignored where first = 1: zero it there so a NaN cannot leak through 0 * NaN.
            let vp: Vec<f32> =
                first.data.iter().zip(&v_prev.data).map(|(&f, &v)| if f == 1.0 { 0.0 } else { v }).collect();
            Prev::Mixed {
                first: tensor2(first),
                v_prev: tensor2(&HostTensor { shape: vec![b, 1], data: vp }),
            }
        };
        let slice =
            Tensor::<3>::from_data(TensorData::new(slice.data.clone(), [b, n_t, cfg.action_dim]), dev);
        let t = Tensor::<1, Int>::from_data(TensorData::new(pos, [b]), dev);
        let (v, next) =
            self.model.forward_step(tensor2(features), slice, prev, t, tensor2(task), tensor2(state));
        Ok(vec![host(v)?, host(next)?])
    }
}

/// A burn tensor back as a row-major host tensor.
fn host<const D: usize>(t: Tensor<D>) -> Result<HostTensor> {
    let shape = t.dims().to_vec();
    let data = t.try_into_vec_as::<f32>().map_err(|e| Error::backend("burn", e))?;
    HostTensor::new(shape, data)
}

impl Graph for BurnRpmStep {
    fn runtime(&self) -> Runtime {
        self.runtime
    }

    fn run(&mut self, inputs: &[HostTensor]) -> Result<Vec<HostTensor>> {
        // Shapes and values are checked first; a panic left is the backend's own (a lost GPU).
        catch_unwind(AssertUnwindSafe(|| self.forward(inputs))).unwrap_or_else(|panic| {
            let msg = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("a panic without a message");
            Err(Error::backend("burn", format!("the RPM step panicked: {msg}")))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rpm::data::tests::episodes;
    use crate::rpm::{Core, EpisodeSeq, SeqBatch, SeqControl, TrainedRpm, predict, predict_batch};

    /// The step graph's inputs for decision `l` of `ep`.
    fn inputs(cfg: &RpmConfig, ep: &EpisodeSeq, l: usize, v_prev: f32, state: HostTensor) -> Vec<HostTensor> {
        ep.decisions[l].step_input(ep.task, (l > 0).then_some(v_prev), state.data).tensors(cfg)
    }

    /// Runs `step` decision by decision over `ep`; `v_prev` is the previous output, or the
    /// previous label with `teacher`.
    fn run_steps(step: &mut BurnRpmStep, ep: &EpisodeSeq, teacher: bool) -> Vec<f32> {
        let cfg = *step.config();
        let (mut state, mut v_prev, mut out) = (step.initial_state(), f32::NAN, Vec::new());
        for l in 0..ep.decisions.len() {
            let res = step.run(&inputs(&cfg, ep, l, v_prev, state)).unwrap();
            assert_eq!(res[0].shape, [1, 1]);
            assert_eq!(res[1].shape, [1, cfg.state_dim()]);
            out.push(res[0].data[0]);
            v_prev = if teacher { ep.decisions[l].label } else { res[0].data[0] };
            state = res[1].clone();
        }
        out
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    #[test]
    fn steps_equal_predict_and_the_batched_sequence_forward() {
        for core in [Core::Gru, Core::Lstm] {
            // t_max 4 < episode lengths: the position index clamps; n_t runs 1..=6.
            let cfg = RpmConfig::small(6, 3, 2).with_n_max(6).with_t_max(4).with_core(core);
            let model = TrainedRpm::init(&cfg, 3, BurnDevice::Flex).unwrap();
            let eps = episodes(&cfg, &[5, 1, 7, 3]);
            let batched = predict_batch(&model, &eps).unwrap();
            for device in [BurnDevice::Flex, BurnDevice::Ndarray] {
                let mut step = model.step(device).unwrap();
                for (e, ep) in eps.iter().enumerate() {
                    let stepped = run_steps(&mut step, ep, false);
                    let alone = predict(&model, ep).unwrap();
                    let (d1, d2) = (max_diff(&stepped, &alone), max_diff(&stepped, &batched[e]));
                    eprintln!("{core:?} {device:?} episode {e}: step vs predict {d1:e}, vs batched {d2:e}");
                    assert!(d1 <= 1e-5 && d2 <= 1e-5, "{core:?} {device:?} episode {e}: {d1:e}, {d2:e}");
                    assert!(stepped.iter().all(|v| (0.0..=1.0).contains(v)));
                }
            }
        }
    }

    #[test]
    fn teacher_forcing_feeds_the_previous_label_and_keep_all_masks_nothing() {
        let cfg = RpmConfig::small(4, 2, 3).with_n_max(5);
        let model = TrainedRpm::init(&cfg, 5, BurnDevice::Flex).unwrap();
        let eps = episodes(&cfg, &[4, 6]);
        let refs: Vec<&EpisodeSeq> = eps.iter().collect();
        let batch = SeqBatch::new(&cfg, &refs).unwrap();
        let n = batch.decisions();
        let control = SeqControl { teacher: Some(vec![true; n]), keep: Some(vec![true; n]) };
        let out = model.model().forward_sequence(&batch, &control);
        let v = burn::tensor::activation::sigmoid(out.logits.clone()).try_into_vec_as::<f32>().unwrap();
        let masked = out.masked_logits.unwrap().try_into_vec_as::<f32>().unwrap();
        assert_eq!(masked, out.logits.try_into_vec_as::<f32>().unwrap());
        let mut step = model.step(BurnDevice::Flex).unwrap();
        for (e, per) in batch.per_episode(&v).iter().enumerate() {
            let d = max_diff(per, &run_steps(&mut step, &eps[e], true));
            assert!(d <= 1e-5, "episode {e}: {d:e}");
        }
    }

    #[test]
    fn rows_of_a_batch_are_independent_and_first_mixes_per_row() {
        let cfg = RpmConfig::small(4, 2, 3).with_n_max(5).with_core(Core::Lstm);
        let model = TrainedRpm::init(&cfg, 9, BurnDevice::Flex).unwrap();
        let mut step = model.step(BurnDevice::Flex).unwrap();
        let eps = episodes(&cfg, &[3, 3]);
        // Row 0 is a first decision (with a NaN v_prev, ignored), row 1 is not.
        let state1 = HostTensor::new(vec![1, 64], (0..64).map(|i| (i as f32 * 0.1).sin()).collect()).unwrap();
        let a = inputs(&cfg, &eps[0], 0, f32::NAN, step.initial_state());
        let mut b = inputs(&cfg, &eps[1], 2, 0.4, state1);
        b[1] = a[1].clone(); // the same n_t in both rows
        let stack = |x: &HostTensor, y: &HostTensor| {
            let mut shape = x.shape.clone();
            shape[0] = 2;
            HostTensor::new(shape, [x.data.clone(), y.data.clone()].concat()).unwrap()
        };
        let both: Vec<HostTensor> = a.iter().zip(&b).map(|(x, y)| stack(x, y)).collect();
        let out = step.run(&both).unwrap();
        let (ra, rb) = (step.run(&a).unwrap(), step.run(&b).unwrap());
        assert!(max_diff(&out[0].data, &[ra[0].data[0], rb[0].data[0]]) <= 1e-6);
        assert!(max_diff(&out[1].data, &[ra[1].data.clone(), rb[1].data.clone()].concat()) <= 1e-6);
    }

    #[test]
    fn step_graphs_and_models_are_send() {
        fn send<T: Send>() {}
        send::<BurnRpmStep>();
        send::<TrainedRpm>();
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let cfg = RpmConfig::small(4, 2, 3).with_n_max(5);
        let model = TrainedRpm::init(&cfg, 5, BurnDevice::Flex).unwrap();
        let mut step = model.step(BurnDevice::Flex).unwrap();
        assert_eq!(step.runtime(), Runtime::Burn(BurnDevice::Flex));
        let ep = &episodes(&cfg, &[2])[0];
        let good = inputs(&cfg, ep, 1, 0.5, step.initial_state());
        assert!(step.run(&good).is_ok());
        let e = step.run(&good[..6]).unwrap_err().to_string();
        assert!(e.contains("number of step-graph inputs"), "{e}");
        let mut bad = good.clone();
        bad[1] = HostTensor::new(vec![1, 6, 3], vec![0.0; 18]).unwrap();
        let e = step.run(&bad).unwrap_err().to_string();
        assert!(e.contains("input `slice` of shape [1, 6, 3] (want [1, 5, 3])"), "{e}");
        let mut bad = good.clone();
        bad[6] = HostTensor::new(vec![1, 64], vec![0.0; 64]).unwrap();
        let e = step.run(&bad).unwrap_err().to_string();
        assert!(e.contains("input `state` of shape [1, 64] (want [1, 32])"), "{e}");
        let mut bad = good.clone();
        bad[4].data[0] = -1.0;
        let e = step.run(&bad).unwrap_err().to_string();
        assert!(e.contains("input `t` holds -1"), "{e}");
        let mut bad = good.clone();
        bad[3].data[0] = f32::NAN;
        assert!(matches!(step.run(&bad).unwrap_err(), Error::NonFinite { .. }));
        // v_prev is ignored at the first decision, even when NaN.
        let mut first = inputs(&cfg, ep, 0, f32::NAN, step.initial_state());
        let v = step.run(&first).unwrap()[0].data[0];
        first[3].data[0] = 0.25;
        assert_eq!(step.run(&first).unwrap()[0].data[0], v);
        if !cfg!(feature = "burn-wgpu") {
            let e = model.step(BurnDevice::Wgpu).unwrap_err();
            assert!(
                matches!(e, Error::FeatureDisabled { backend: "burn-wgpu", feature: "burn-wgpu" }),
                "{e}"
            );
        }
    }
}
