//! Execution schemes: how much of each chunk runs before the next WAM call.
//!
//! The executor asks a scheme twice: once per chunk ([`ExecutionScheme::plan_chunk`]: how many
//! actions run unconditionally, and whether the rest is then decided slice by slice), and once per
//! slice ([`ExecutionScheme::decide`]). Fixed-k, AAC and Auto-Horizon plan a prefix from the chunk
//! (AAC reads [`ChunkOutput::samples`], Auto-Horizon [`ChunkOutput::attention`]) and never decide;
//! TempoWAM runs `n_p` and then decides every slice with its monitor.

mod aac;
mod auto_horizon;
mod fixed;
mod tempo;

pub use aac::{
    AacParams, AacScheme, AacVariant, aac_horizon, entropy_horizon, motion_floor, motion_magnitudes,
    step_entropies,
};
pub use auto_horizon::{AutoHorizonParams, AutoHorizonScheme, AutoHorizonVariant, auto_horizon};
pub use fixed::FixedScheme;
pub use tempo::{OnMonitorError, TempoScheme};

use serde::{Deserialize, Serialize};

use crate::chunk::ChunkOutput;
use crate::error::{Error, Result};
use crate::observation::Observation;
use crate::spec::{ModelSpec, TaskInfo};

/// What a scheme needs from every model call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct SchemeNeeds {
    /// Samples per call (AAC: 5).
    pub samples: usize,
    /// The action self-attention map (Auto-Horizon).
    pub attention: bool,
}

impl Default for SchemeNeeds {
    fn default() -> Self {
        SchemeNeeds { samples: 1, attention: false }
    }
}

impl SchemeNeeds {
    /// Needs `n` samples per call.
    pub fn samples(n: usize) -> Self {
        SchemeNeeds { samples: n, attention: false }
    }

    /// Needs the attention map.
    pub fn attention() -> Self {
        SchemeNeeds { samples: 1, attention: true }
    }

    /// Fails with [`Error::Capability`] when `spec` cannot provide these.
    pub fn check(&self, scheme: &str, spec: &ModelSpec) -> Result<()> {
        let missing =
            |need: String| Error::Capability { scheme: scheme.into(), model: spec.name.clone(), need };
        if self.samples > spec.max_samples {
            return Err(missing(format!(
                "{} samples per call (the model gives {})",
                self.samples, spec.max_samples
            )));
        }
        if self.attention && !spec.attention {
            return Err(missing("the action self-attention map".into()));
        }
        Ok(())
    }
}

/// A fresh chunk, as the scheme sees it.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub struct ChunkContext<'a> {
    /// What the model returned.
    pub output: &'a ChunkOutput,
    /// The observation the chunk was made from.
    pub obs: &'a Observation,
    /// The task.
    pub task: &'a TaskInfo,
    /// Steps executed so far.
    pub u: usize,
    /// Index of this call in the episode (0 for the first).
    pub call: usize,
}

impl<'a> ChunkContext<'a> {
    /// A context (the executor builds these; scheme tests and ports build them by hand).
    pub fn new(
        output: &'a ChunkOutput,
        obs: &'a Observation,
        task: &'a TaskInfo,
        u: usize,
        call: usize,
    ) -> Self {
        ChunkContext { output, obs, task, u, call }
    }
}

/// How a chunk runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct ChunkPlan {
    /// Actions executed unconditionally (clamped to the chunk; at least 1).
    pub prefix: usize,
    /// `Some(n)`: after the prefix, decide slices of `min(n, remaining)` actions; `None`: replan.
    pub slice: Option<usize>,
}

impl ChunkPlan {
    /// Run `k` actions, then replan.
    pub fn prefix(k: usize) -> Self {
        ChunkPlan { prefix: k, slice: None }
    }

    /// Run `n_p` actions, then decide slices of up to `n_p`.
    pub fn monitored(n_p: usize) -> Self {
        ChunkPlan { prefix: n_p, slice: Some(n_p) }
    }
}

/// A candidate slice, as the scheme sees it.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub struct DecisionContext<'a> {
    /// The current observation.
    pub obs: &'a Observation,
    /// The task.
    pub task: &'a TaskInfo,
    /// The chunk being executed.
    pub output: &'a ChunkOutput,
    /// Actions of the chunk not executed yet, flat.
    pub remaining: &'a [f32],
    /// Candidate slice length `n_t = min(slice, |rem|)`.
    pub n_t: usize,
    /// Steps executed so far `u_t`.
    pub u: usize,
    /// Decision index in the episode.
    pub t: usize,
}

impl<'a> DecisionContext<'a> {
    /// A context (the executor builds these; scheme tests and benchmarks build them by hand).
    pub fn new(
        obs: &'a Observation,
        task: &'a TaskInfo,
        output: &'a ChunkOutput,
        remaining: &'a [f32],
        n_t: usize,
        u: usize,
        t: usize,
    ) -> Self {
        DecisionContext { obs, task, output, remaining, n_t, u, t }
    }
}

/// Continue with the candidate slice, or discard the rest of the chunk and call the model again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Decision {
    /// Execute the `n_t` candidate actions.
    Continue,
    /// Discard the remainder and replan.
    Replan,
}

/// The signals behind one decision, recorded in reports and traces. Quantities a scheme does not
/// compute are NaN, serialised as `null` and read back from `null` as NaN, so a report with a
/// fallback decision (all NaN) reads back.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Signals {
    /// Previous estimate used by the rates (0 at the first decision).
    #[serde(deserialize_with = "nan_if_null")]
    pub v_prev: f32,
    /// This decision's estimate `v_t`.
    #[serde(deserialize_with = "nan_if_null")]
    pub v_t: f32,
    /// `rho_cur`.
    #[serde(deserialize_with = "nan_if_null")]
    pub rho_cur: f32,
    /// `rho_need`.
    #[serde(deserialize_with = "nan_if_null")]
    pub rho_need: f32,
    /// Raw ratio `r~_t`.
    #[serde(deserialize_with = "nan_if_null")]
    pub raw_ratio: f32,
    /// `kappa` used by this decision (product of the kappa-role calibrators).
    #[serde(deserialize_with = "nan_if_null")]
    pub kappa: f32,
    /// `delta'` used by this decision (product of the scale-role calibrators).
    #[serde(deserialize_with = "nan_if_null")]
    pub delta: f32,
    /// Calibrated ratio `r_t = r~_t / (kappa delta')`.
    #[serde(deserialize_with = "nan_if_null")]
    pub ratio: f32,
}

/// An `f32` that JSON wrote as `null` (serde_json writes NaN so) reads back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f32, D::Error> {
    Ok(Option::<f32>::deserialize(d)?.unwrap_or(f32::NAN))
}

impl Signals {
    /// All NaN.
    pub const NONE: Signals = Signals {
        v_prev: f32::NAN,
        v_t: f32::NAN,
        rho_cur: f32::NAN,
        rho_need: f32::NAN,
        raw_ratio: f32::NAN,
        kappa: f32::NAN,
        delta: f32::NAN,
        ratio: f32::NAN,
    };
}

/// A decision and its signals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecisionOutcome {
    /// What to do.
    pub decision: Decision,
    /// Why.
    pub signals: Signals,
    /// The scheme could not decide (its monitor failed) and fell back to fixed execution.
    pub fallback: bool,
}

impl DecisionOutcome {
    /// A decision with its signals.
    pub fn new(decision: Decision, signals: Signals) -> Self {
        DecisionOutcome { decision, signals, fallback: false }
    }
}

/// Decides how much of each chunk runs.
pub trait ExecutionScheme: Send {
    /// Name in reports (`fixed-24`, `tempowam`).
    fn name(&self) -> &str;
    /// What every model call must return.
    fn needs(&self) -> SchemeNeeds {
        SchemeNeeds::default()
    }
    /// Checks the scheme against the model before any episode (sizes, capabilities).
    fn check(&self, spec: &ModelSpec) -> Result<()> {
        self.needs().check(self.name(), spec)
    }
    /// Binds the scheme to the model it will run with; the executor calls it once, when built.
    /// Defaults to [`check`](Self::check).
    fn bind(&mut self, spec: &ModelSpec) -> Result<()> {
        self.check(spec)
    }
    /// An episode of `task` starts.
    fn on_episode_start(&mut self, _task: &TaskInfo) -> Result<()> {
        Ok(())
    }
    /// A new chunk arrived.
    fn plan_chunk(&mut self, cx: &ChunkContext<'_>) -> Result<ChunkPlan>;
    /// Decide one candidate slice (only called after a plan with `slice: Some(_)`).
    fn decide(&mut self, _cx: &DecisionContext<'_>) -> Result<DecisionOutcome> {
        Ok(DecisionOutcome::new(Decision::Replan, Signals::NONE))
    }
    /// The episode ended.
    fn on_episode_end(&mut self, _success: bool) -> Result<()> {
        Ok(())
    }
}

impl<S: ExecutionScheme + ?Sized> ExecutionScheme for Box<S> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn needs(&self) -> SchemeNeeds {
        (**self).needs()
    }
    fn check(&self, spec: &ModelSpec) -> Result<()> {
        (**self).check(spec)
    }
    fn bind(&mut self, spec: &ModelSpec) -> Result<()> {
        (**self).bind(spec)
    }
    fn on_episode_start(&mut self, task: &TaskInfo) -> Result<()> {
        (**self).on_episode_start(task)
    }
    fn plan_chunk(&mut self, cx: &ChunkContext<'_>) -> Result<ChunkPlan> {
        (**self).plan_chunk(cx)
    }
    fn decide(&mut self, cx: &DecisionContext<'_>) -> Result<DecisionOutcome> {
        (**self).decide(cx)
    }
    fn on_episode_end(&mut self, success: bool) -> Result<()> {
        (**self).on_episode_end(success)
    }
}

/// A scheme chosen at run time.
pub type BoxScheme = Box<dyn ExecutionScheme>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn needs_are_checked_against_the_spec() {
        let spec = ModelSpec::new("m", 2, 32, 24);
        assert!(SchemeNeeds::default().check("s", &spec).is_ok());
        let err = SchemeNeeds::samples(5).check("aac", &spec).unwrap_err();
        assert!(err.to_string().contains("5 samples per call"), "{err}");
        assert!(SchemeNeeds::attention().check("auto-horizon", &spec).is_err());
        assert!(SchemeNeeds::attention().check("auto-horizon", &spec.clone().with_attention()).is_ok());
        assert!(SchemeNeeds::samples(5).check("aac", &spec.with_max_samples(8)).is_ok());
    }

    #[test]
    fn a_fallback_decision_s_signals_read_back_from_json() {
        let record = crate::DecisionRecord {
            call: 1,
            t: 2,
            u: 10,
            n_t: 10,
            decision: Decision::Continue,
            stage: crate::Stage::easy("reach"),
            fallback: true,
            signals: Signals::NONE,
        };
        let json = serde_json::to_string(&record).unwrap();
        assert!(json.contains("\"v_t\":null") && !json.contains("NaN"), "{json}");
        let back: crate::DecisionRecord = serde_json::from_str(&json).unwrap();
        assert!(back.fallback && back.signals.v_t.is_nan() && back.signals.ratio.is_nan());
        let mut s = Signals::NONE;
        s.v_t = 0.5;
        let back: Signals = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back.v_t, 0.5);
        assert!(back.kappa.is_nan());
    }
}
