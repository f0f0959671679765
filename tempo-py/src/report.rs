//! Episode reports as Python objects: the outcome, every chunk and every decision, `to_dict()` (the
//! fields of `tempo_core::EpisodeReport`'s JSON, for pandas) and `trace()` (the deterministic JSONL
//! trace, timings left out).

use pyo3::prelude::*;
use serde::Serialize;
use tempo_core::{ChunkRecord, DecisionRecord, EpisodeReport as CoreReport, Error};

use crate::convert::to_py;
use crate::error::IntoPy;

/// The snake-case name serde gives a unit variant (`continue`, `step_limit`).
fn serde_name(v: &impl Serialize) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        _ => String::new(),
    }
}

/// One slice decision of TempoWAM (NaN where a scheme did not compute a signal).
#[pyclass(module = "tempowam", frozen, get_all)]
pub struct Decision {
    /// Call index of the chunk the slice belongs to.
    call: usize,
    /// Decision index in the episode.
    t: usize,
    /// Steps executed when deciding (`u_t`).
    u: usize,
    /// Candidate slice length.
    n_t: usize,
    /// `continue` or `replan`.
    decision: String,
    /// The environment's stage at the decision.
    stage: String,
    /// Whether that stage is hard (contact-rich).
    hard: bool,
    /// The monitor had failed in this chunk: the decision is fixed execution's.
    fallback: bool,
    /// Previous estimate used by the rates.
    v_prev: f32,
    /// This decision's progress estimate `v_t`.
    v_t: f32,
    /// `rho_cur`.
    rho_cur: f32,
    /// `rho_need`.
    rho_need: f32,
    /// Raw ratio `r~_t`.
    raw_ratio: f32,
    /// `kappa` used.
    kappa: f32,
    /// `delta'` used.
    delta: f32,
    /// Calibrated ratio `r_t`.
    ratio: f32,
}

impl Decision {
    fn new(d: &DecisionRecord) -> Self {
        let s = &d.signals;
        Decision {
            call: d.call,
            t: d.t,
            u: d.u,
            n_t: d.n_t,
            decision: serde_name(&d.decision),
            stage: d.stage.name.to_string(),
            hard: d.stage.hard,
            fallback: d.fallback,
            v_prev: s.v_prev,
            v_t: s.v_t,
            rho_cur: s.rho_cur,
            rho_need: s.rho_need,
            raw_ratio: s.raw_ratio,
            kappa: s.kappa,
            delta: s.delta,
            ratio: s.ratio,
        }
    }
}

#[pymethods]
impl Decision {
    fn __repr__(&self) -> String {
        format!(
            "Decision(t={}, u={}, n_t={}, {}, v_t={}, ratio={})",
            self.t, self.u, self.n_t, self.decision, self.v_t, self.ratio
        )
    }
}

/// One model call and what became of its chunk.
#[pyclass(module = "tempowam", frozen, get_all)]
pub struct Chunk {
    /// Call index in the episode.
    call: usize,
    /// Steps executed before the call.
    u: usize,
    /// Actions in the chunk.
    horizon: usize,
    /// Unconditional prefix the scheme planned.
    prefix: usize,
    /// Actions of this chunk actually executed.
    executed: usize,
    /// `exhausted`, `replan` or `episode_end`.
    end: String,
}

#[pymethods]
impl Chunk {
    fn __repr__(&self) -> String {
        format!(
            "Chunk(call={}, u={}, executed={}/{}, {})",
            self.call, self.u, self.executed, self.horizon, self.end
        )
    }
}

impl Chunk {
    fn new(c: &ChunkRecord) -> Self {
        Chunk {
            call: c.call,
            u: c.u,
            horizon: c.horizon,
            prefix: c.prefix,
            executed: c.executed,
            end: serde_name(&c.end),
        }
    }
}

/// Everything about one episode.
#[pyclass(module = "tempowam", frozen)]
pub struct EpisodeReport {
    pub(crate) report: CoreReport,
}

#[pymethods]
impl EpisodeReport {
    /// Scheme name (`fixed-24`, `tempowam`, ...).
    #[getter]
    fn scheme(&self) -> &str {
        &self.report.scheme
    }
    /// Model name.
    #[getter]
    fn model(&self) -> &str {
        &self.report.model
    }
    /// Task id.
    #[getter]
    fn task(&self) -> &str {
        &self.report.task
    }
    /// Setting.
    #[getter]
    fn setting(&self) -> &str {
        &self.report.setting
    }
    /// Episode seed.
    #[getter]
    fn seed(&self) -> u64 {
        self.report.seed
    }
    /// Whether the task was solved.
    #[getter]
    fn success(&self) -> bool {
        self.report.success
    }
    /// Why it stopped: `success`, `failure`, `step_limit` or `model_error`.
    #[getter]
    fn stop(&self) -> String {
        serde_name(&self.report.stop)
    }
    /// Actions executed.
    #[getter]
    fn steps(&self) -> usize {
        self.report.steps
    }
    /// Model calls.
    #[getter]
    fn calls(&self) -> usize {
        self.report.calls
    }
    /// `replan` decisions (early discards).
    #[getter]
    fn replans(&self) -> usize {
        self.report.replans()
    }
    /// Sum of rewards.
    #[getter]
    fn total_reward(&self) -> f32 {
        self.report.total_reward
    }
    /// Seconds spent inside the model.
    #[getter]
    fn model_seconds(&self) -> f64 {
        self.report.model_seconds
    }
    /// Seconds spent in scheme decisions (monitor included).
    #[getter]
    fn decide_seconds(&self) -> f64 {
        self.report.decide_seconds
    }
    /// Chunks whose monitor failed and that fell back to fixed execution.
    #[getter]
    fn monitor_failures(&self) -> usize {
        self.report.monitor_failures
    }
    /// Why the episode stopped on a model error (`stop == "model_error"`), with its causes.
    #[getter]
    fn error(&self) -> Option<&str> {
        self.report.error.as_deref()
    }
    /// Every chunk, in order.
    #[getter]
    fn chunks(&self) -> Vec<Chunk> {
        self.report.chunks.iter().map(Chunk::new).collect()
    }
    /// Every slice decision, in order.
    #[getter]
    fn decisions(&self) -> Vec<Decision> {
        self.report.decisions.iter().map(Decision::new).collect()
    }

    /// The report as a dict with the fields of its JSON (`chunks` and `decisions` as lists of
    /// dicts; NaN signals as None): `pandas.DataFrame([r.to_dict() for r in reports])`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.report, "report")
    }

    /// The report as JSON text.
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.report).map_err(|e| Error::config("report", e.to_string())).py()
    }

    /// The episode's JSONL trace (a `chunk` line with its `decision` lines per call, then the
    /// `episode` line), timings left out: the same seed gives the same text.
    fn trace(&self) -> PyResult<String> {
        let mut out = Vec::new();
        tempo_core::write_trace(&self.report, &mut out)
            .map_err(|e| Error::io("cannot write trace", "<memory>", e))
            .py()?;
        Ok(String::from_utf8_lossy(&out).into_owned())
    }

    fn __repr__(&self) -> String {
        let r = &self.report;
        format!(
            "EpisodeReport(scheme={:?}, task={:?}, seed={}, success={}, steps={}, calls={})",
            r.scheme, r.task, r.seed, r.success, r.steps, r.calls
        )
    }
}
