//! The step graph's inputs as every runtime checks them before it runs (`docs/MONITOR.md`, "The
//! one-decision step graph"): their number, shapes and values.

use tempo_core::{Error, Result, check_finite};

use super::card::STEP_INPUTS;
use super::config::RpmConfig;
use crate::graph::Tensor;

/// What the checked inputs hold.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StepShape {
    /// Batch rows.
    pub b: usize,
    /// Actions in the slice.
    pub n_t: usize,
    /// Each row's decision index `t`.
    pub positions: Vec<usize>,
}

/// Checks `inputs` against `cfg`: seven tensors in [`STEP_INPUTS`] order, of the contract's shapes
/// (any batch `B >= 1`), finite (`v_prev` only where `first != 1`: it is ignored where `first = 1`,
/// even when NaN), `t` whole and `>= 0`. Errors name the input and the runtime `backend`.
pub fn check_step_inputs(cfg: &RpmConfig, inputs: &[Tensor], backend: &'static str) -> Result<StepShape> {
    if inputs.len() != STEP_INPUTS.len() {
        return Err(Error::Shape {
            what: format!("number of step-graph inputs (want {:?})", STEP_INPUTS),
            expected: STEP_INPUTS.len(),
            got: inputs.len(),
            hint: "pass the inputs docs/MONITOR.md lists, in its order",
        });
    }
    let b = inputs[0].shape.first().copied().unwrap_or(0).max(1);
    let n_t = inputs[1].shape.get(1).copied().unwrap_or(0);
    let wants: [Vec<usize>; 7] = [
        vec![b, cfg.feature_dim],
        vec![b, n_t.clamp(1, cfg.n_max), cfg.action_dim],
        vec![b, 1],
        vec![b, 1],
        vec![b],
        vec![b, cfg.tasks],
        vec![b, cfg.state_dim()],
    ];
    for (i, want) in wants.iter().enumerate() {
        let t = &inputs[i];
        if t.shape != *want || t.data.len() != want.iter().product::<usize>() {
            return Err(Error::Shape {
                what: format!("input `{}` of shape {:?} (want {want:?})", STEP_INPUTS[i], t.shape),
                expected: want.iter().product(),
                got: t.data.len(),
                hint: "feed features [1, F], slice [1, n_t, A] with 1 <= n_t <= n_max, first [1, 1], \
                       v_prev [1, 1], t [1], task [1, T], state [1, S]",
            });
        }
    }
    let [features, slice, first, v_prev, t, task, state] = inputs else { unreachable!("checked above") };
    for (name, x) in [
        ("features", features),
        ("slice", slice),
        ("first", first),
        ("t", t),
        ("task", task),
        ("state", state),
    ] {
        check_finite(&format!("step-graph input `{name}`"), &x.data)?;
    }
    let used: Vec<f32> =
        first.data.iter().zip(&v_prev.data).map(|(&f, &v)| if f == 1.0 { 0.0 } else { v }).collect();
    check_finite("step-graph input `v_prev`", &used)?;
    let mut positions = Vec::with_capacity(b);
    for &x in &t.data {
        if x < 0.0 || x.fract() != 0.0 {
            return Err(Error::backend(
                backend,
                format!("step-graph input `t` holds {x}; a decision index is a whole number >= 0"),
            ));
        }
        positions.push(x as usize);
    }
    Ok(StepShape { b, n_t, positions })
}
