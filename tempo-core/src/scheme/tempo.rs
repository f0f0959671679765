//! The TempoWAM scheme: `n_p` unconditional actions, then a monitored decision per slice.

use super::{ChunkContext, ChunkPlan, Decision, DecisionContext, DecisionOutcome, ExecutionScheme, Signals};
use crate::calibrate::{Calibrator, CalibratorRole};
use crate::error::{Error, Result};
use crate::monitor::{MonitorQuery, ProgressMonitor};
use crate::rate::{RateContext, RateRule};
use crate::spec::{ModelSpec, TaskInfo};

/// What a TempoWAM episode does when its monitor fails (returns an error, NaN or a value outside
/// [0, 1]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnMonitorError {
    /// Run the rest of the chunk as fixed execution would (up to the model's default execution
    /// horizon, in whole slices), count the failure in the report, and try the monitor again on the
    /// next chunk.
    #[default]
    Fallback,
    /// Stop the episode with the monitor's error.
    Fail,
}

/// TempoWAM (paper Sec. "Method"): a [`ProgressMonitor`] estimates the progress a slice would reach,
/// a [`RateRule`] turns it into the raw ratio `r~_t`, the [`Calibrator`]s give
/// `kappa_final = kappa * delta'`, and the slice runs if `r~_t / kappa_final >= threshold` (1).
///
/// ```
/// use tempo_core::{AepRate, EmaKappa, DeltaCalibrator, DeltaParams, KappaTable, SharedDeltaBook,
///                  TempoScheme, fn_monitor, Calibrator};
/// let monitor = fn_monitor(|q| Ok(((q.u + q.n_t) as f32 / q.task.t_bar).min(1.0)));
/// let calibrators: Vec<Box<dyn Calibrator>> = vec![
///     Box::new(EmaKappa::new(KappaTable::default(), 0.5)),
///     Box::new(DeltaCalibrator::new(DeltaParams::default(), SharedDeltaBook::in_memory())),
/// ];
/// let scheme = TempoScheme::new(monitor, AepRate::default(), calibrators).with_n_p(10);
/// # let _ = scheme;
/// ```
pub struct TempoScheme {
    monitor: Box<dyn ProgressMonitor>,
    on_error: OnMonitorError,
    fallback_k: usize,
    falling_back: bool,
    rule: Box<dyn RateRule>,
    calibrators: Vec<Box<dyn Calibrator>>,
    n_p: usize,
    threshold: f32,
    name: String,
    v_prev: Option<f32>,
    /// The step `v_prev` described (`u + n_t` of the decision that made it; 0 before the first).
    u_ref: usize,
    t_bar: f32,
}

impl TempoScheme {
    /// A scheme with the paper's defaults (`n_p = 10`, threshold 1), named `tempowam`.
    pub fn new(
        monitor: impl ProgressMonitor + 'static,
        rule: impl RateRule + 'static,
        calibrators: Vec<Box<dyn Calibrator>>,
    ) -> Self {
        TempoScheme {
            monitor: Box::new(monitor),
            on_error: OnMonitorError::default(),
            fallback_k: usize::MAX,
            falling_back: false,
            rule: Box::new(rule),
            calibrators,
            n_p: 10,
            threshold: 1.0,
            name: "tempowam".into(),
            v_prev: None,
            u_ref: 0,
            t_bar: 1.0,
        }
    }

    /// Sets the unconditional prefix and maximum slice length `n_p` (10 in simulation, 4 on real robots).
    pub fn with_n_p(mut self, n_p: usize) -> Self {
        self.n_p = n_p;
        self
    }

    /// Sets the continue threshold on the calibrated ratio (1 in the paper).
    pub fn with_threshold(mut self, threshold: f32) -> Self {
        self.threshold = threshold;
        self
    }

    /// Sets the name used in reports.
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }

    /// Sets what a monitor failure does (default: fall back to fixed execution for the chunk).
    pub fn with_on_monitor_error(mut self, on_error: OnMonitorError) -> Self {
        self.on_error = on_error;
        self
    }

    /// `n_p`.
    pub fn n_p(&self) -> usize {
        self.n_p
    }

    /// One decision from the monitor; `Err` when the monitor fails.
    fn monitored(&mut self, cx: &DecisionContext<'_>) -> Result<DecisionOutcome> {
        let action_dim = cx.output.actions.action_dim();
        let q = MonitorQuery::new(cx.obs, cx.task, cx.remaining, action_dim, cx.n_t, self.v_prev, cx.t, cx.u)
            .with_features(cx.output.features.as_deref());
        let v_t = self.monitor.estimate(&q)?;
        if !(v_t.is_finite() && (0.0..=1.0).contains(&v_t)) {
            return Err(Error::MonitorOutput { value: v_t, decision: cx.t });
        }
        self.rate_decision(cx, v_t)
    }

    /// Fixed execution for the rest of a chunk whose monitor failed: continue while the next slice
    /// stays within the model's default execution horizon.
    fn fixed_fallback(&self, cx: &DecisionContext<'_>) -> DecisionOutcome {
        let d = cx.output.actions.action_dim();
        let executed = cx.output.actions.horizon() - cx.remaining.len() / d;
        let decision =
            if executed + cx.n_t <= self.fallback_k { Decision::Continue } else { Decision::Replan };
        DecisionOutcome { decision, signals: Signals::NONE, fallback: true }
    }

    /// The AEP decision for estimate `v_t`.
    fn rate_decision(&mut self, cx: &DecisionContext<'_>, v_t: f32) -> Result<DecisionOutcome> {
        let v_prev = self.v_prev.unwrap_or(0.0);
        let rates = self.rule.rates(&RateContext {
            v_prev,
            v_t,
            n_t: cx.n_t,
            u: cx.u,
            u_ref: self.u_ref,
            t_bar: self.t_bar,
        });
        if !rates.raw_ratio.is_finite() {
            return Err(Error::NonFinite {
                what: "raw ratio of the rate rule".into(),
                index: cx.t,
                value: rates.raw_ratio,
            });
        }
        let (mut kappa, mut delta) = (1.0f32, 1.0f32);
        for c in &self.calibrators {
            match c.role() {
                CalibratorRole::Kappa => kappa *= c.factor(),
                _ => delta *= c.factor(),
            }
        }
        let kappa_final = kappa * delta;
        if !(kappa_final.is_finite() && kappa_final > 0.0) {
            return Err(Error::config(
                "tempo calibrators",
                format!("give kappa = {kappa}, delta' = {delta}: the product must be positive and finite"),
            ));
        }
        let ratio = rates.raw_ratio / kappa_final;
        let decision = if ratio >= self.threshold { Decision::Continue } else { Decision::Replan };
        for c in &mut self.calibrators {
            c.observe(rates.raw_ratio);
        }
        self.v_prev = Some(v_t);
        self.u_ref = cx.u + cx.n_t;
        let signals = Signals {
            v_prev,
            v_t,
            rho_cur: rates.rho_cur,
            rho_need: rates.rho_need,
            raw_ratio: rates.raw_ratio,
            kappa,
            delta,
            ratio,
        };
        Ok(DecisionOutcome::new(decision, signals))
    }
}

impl ExecutionScheme for TempoScheme {
    fn name(&self) -> &str {
        &self.name
    }

    fn check(&self, spec: &ModelSpec) -> Result<()> {
        if self.n_p == 0 || self.n_p >= spec.horizon {
            return Err(Error::config(
                "tempo.n_p",
                format!(
                    "= {}: must be in 1..{} (below the horizon of model `{}`)",
                    self.n_p, spec.horizon, spec.name
                ),
            ));
        }
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return Err(Error::config("tempo.threshold", format!("= {}: must be positive", self.threshold)));
        }
        Ok(())
    }

    fn bind(&mut self, spec: &ModelSpec) -> Result<()> {
        self.check(spec)?;
        self.fallback_k = spec.default_execution;
        Ok(())
    }

    fn on_episode_start(&mut self, task: &TaskInfo) -> Result<()> {
        task.validate()?;
        self.t_bar = task.t_bar;
        self.v_prev = None;
        self.u_ref = 0;
        self.monitor.reset();
        for c in &mut self.calibrators {
            c.on_episode_start(task)?;
        }
        Ok(())
    }

    fn plan_chunk(&mut self, _cx: &ChunkContext<'_>) -> Result<ChunkPlan> {
        self.falling_back = false;
        Ok(ChunkPlan::monitored(self.n_p))
    }

    fn decide(&mut self, cx: &DecisionContext<'_>) -> Result<DecisionOutcome> {
        if self.falling_back {
            return Ok(self.fixed_fallback(cx));
        }
        match self.monitored(cx) {
            Ok(outcome) => Ok(outcome),
            Err(e) if self.on_error == OnMonitorError::Fail => Err(e),
            Err(_) => {
                self.falling_back = true;
                Ok(self.fixed_fallback(cx))
            }
        }
    }

    fn on_episode_end(&mut self, success: bool) -> Result<()> {
        for c in &mut self.calibrators {
            c.on_episode_end(success)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::{EmaKappa, KappaTable};
    use crate::chunk::{ActionChunk, ChunkOutput};
    use crate::monitor::fn_monitor;
    use crate::observation::Observation;
    use crate::rate::AepRate;
    use crate::scheme::ChunkContext;

    /// A calibrator with a fixed factor.
    struct Fixed(f32, CalibratorRole);
    impl Calibrator for Fixed {
        fn role(&self) -> CalibratorRole {
            self.1
        }
        fn factor(&self) -> f32 {
            self.0
        }
    }

    fn decide_with(v: f32, calibrators: Vec<Box<dyn Calibrator>>) -> Result<DecisionOutcome> {
        let mut s = TempoScheme::new(fn_monitor(move |_| Ok(v)), AepRate::slice(), calibrators)
            .with_on_monitor_error(OnMonitorError::Fail);
        let task = TaskInfo::new("t", "", "clean", 100.0);
        s.on_episode_start(&task).unwrap();
        let obs = Observation::new(vec![0.0], "t", "");
        let out = ChunkOutput::new(ActionChunk::new(vec![0.0; 32], 32, 1).unwrap());
        // First decision at u = 10 with n_t = 10: rho_need = max(1 / 90, 0.002) = 1/90.
        let cx = DecisionContext::new(&obs, &task, &out, out.actions.steps(10, 32), 10, 10, 0);
        s.decide(&cx)
    }

    #[test]
    fn calibrated_ratio_exactly_one_continues() {
        // v = 0.1: rho_cur = 0.01, r~ = 0.01 * 90 = 0.9; kappa 0.9 x delta' 1 -> r = 1 -> continue.
        let d = decide_with(0.1, vec![Box::new(Fixed(0.9, CalibratorRole::Kappa))]).unwrap();
        assert!((d.signals.raw_ratio - 0.9).abs() < 1e-6);
        assert_eq!(d.signals.ratio, 1.0);
        assert_eq!(d.decision, Decision::Continue);
        // Slightly more calibration pushes it below 1 -> replan.
        let d = decide_with(
            0.1,
            vec![Box::new(Fixed(0.9, CalibratorRole::Kappa)), Box::new(Fixed(1.01, CalibratorRole::Scale))],
        )
        .unwrap();
        assert!(d.signals.ratio < 1.0);
        assert_eq!((d.signals.kappa, d.signals.delta), (0.9, 1.01));
        assert_eq!(d.decision, Decision::Replan);
    }

    #[test]
    fn kappa_times_delta_divides_the_raw_ratio() {
        // v = 0.2: r~ = 0.02 * 90 = 1.8; kappa 1.5 x delta' 0.8 = 1.2 -> r = 1.5.
        let d = decide_with(
            0.2,
            vec![Box::new(Fixed(1.5, CalibratorRole::Kappa)), Box::new(Fixed(0.8, CalibratorRole::Scale))],
        )
        .unwrap();
        assert!((d.signals.ratio - 1.5).abs() < 1e-5, "{}", d.signals.ratio);
        assert_eq!(d.decision, Decision::Continue);
    }

    #[test]
    fn the_elapsed_span_counts_the_steps_between_estimates() {
        // T_bar = 100, n_p = 10. The monitor reads v = (u + n_t) / 100, a perfect estimate.
        let monitor = fn_monitor(|q| Ok((q.u + q.n_t) as f32 / 100.0));
        let mut s = TempoScheme::new(monitor, AepRate::default(), vec![]);
        let task = TaskInfo::new("t", "", "clean", 100.0);
        s.on_episode_start(&task).unwrap();
        let obs = Observation::new(vec![0.0], "t", "");
        let out = ChunkOutput::new(ActionChunk::new(vec![0.0; 32], 32, 1).unwrap());
        let at = |executed: usize, u: usize, t: usize| {
            DecisionContext::new(&obs, &task, &out, out.actions.steps(executed, 32), 10, u, t)
        };
        // First decision, u = 10: v = 0.2 over the 20 steps since step 0 -> rho_cur = 0.01;
        // rho_need = max(1 / 90, 0.002) -> r~ = 0.9 (the slice span would give 1.8).
        let d = s.decide(&at(10, 10, 0)).unwrap().signals;
        assert!((d.rho_cur - 0.01).abs() < 1e-6 && (d.raw_ratio - 0.9).abs() < 1e-5, "{d:?}");
        // Its slice ran: u = 20, v = 0.3 over 10 steps -> rho_cur = 0.01; rho_need = 0.8 / 80 -> r~ = 1.
        let d = s.decide(&at(20, 20, 1)).unwrap().signals;
        assert!((d.rho_cur - 0.01).abs() < 1e-6 && (d.raw_ratio - 1.0).abs() < 1e-5, "{d:?}");
        // The chunk ran out after that slice (u = 30) and a new chunk's prefix ran: u = 40,
        // v = 0.5 describes step 50, v_prev described 30 -> rho_cur = 0.2 / 20 = 0.01;
        // rho_need = 0.7 / 60 -> r~ = 0.857143.
        let d = s.decide(&at(10, 40, 2)).unwrap().signals;
        assert!((d.rho_cur - 0.01).abs() < 1e-6 && (d.raw_ratio - 0.857_143).abs() < 1e-5, "{d:?}");
        // A new episode starts over from step 0.
        s.on_episode_start(&task).unwrap();
        let d = s.decide(&at(10, 10, 0)).unwrap().signals;
        assert!((d.raw_ratio - 0.9).abs() < 1e-5, "{d:?}");
    }

    #[test]
    fn bad_monitor_values_are_typed_errors() {
        for v in [f32::NAN, -0.1, 1.5, f32::INFINITY] {
            let err = decide_with(v, vec![]).unwrap_err();
            assert!(matches!(err, Error::MonitorOutput { decision: 0, .. }), "{err}");
        }
        let err = decide_with(0.5, vec![Box::new(Fixed(0.0, CalibratorRole::Scale))]).unwrap_err();
        assert!(matches!(err, Error::Config { .. }), "{err}");
    }

    #[test]
    fn v_prev_carries_across_decisions_whether_the_slice_ran_or_not() {
        let mut seen = Vec::new();
        let values = [0.3f32, 0.25, 0.5];
        let mut i = 0;
        let monitor = fn_monitor(move |q| {
            let v = values[i];
            i += 1;
            Ok(v + 0.0 * q.v_prev.unwrap_or(0.0))
        });
        let mut s = TempoScheme::new(
            monitor,
            AepRate::slice(),
            vec![Box::new(EmaKappa::new(KappaTable::default(), 0.5))],
        );
        let task = TaskInfo::new("t", "", "clean", 100.0);
        s.on_episode_start(&task).unwrap();
        let obs = Observation::new(vec![0.0], "t", "");
        let out = ChunkOutput::new(ActionChunk::new(vec![0.0; 32], 32, 1).unwrap());
        for t in 0..3 {
            let cx = DecisionContext::new(&obs, &task, &out, out.actions.steps(10, 32), 10, 10, t);
            seen.push(s.decide(&cx).unwrap().signals);
        }
        assert_eq!(seen[0].v_prev, 0.0);
        assert_eq!(seen[1].v_prev, 0.3);
        assert!(seen[1].raw_ratio < 0.0, "progress went backward");
        assert_eq!(seen[2].v_prev, 0.25);
        // EMA: kappa_0 = 1, r~_0 = 0.03 * 90 = 2.7 -> kappa_1 = 1.85.
        assert!((seen[1].kappa - 1.85).abs() < 1e-5, "{}", seen[1].kappa);
    }

    #[test]
    fn a_failed_monitor_falls_back_to_fixed_execution_for_the_chunk() {
        let mut calls = 0;
        let monitor = fn_monitor(move |_| {
            calls += 1;
            if calls == 1 { Err(Error::backend("test", "monitor crashed")) } else { Ok(0.2) }
        });
        let mut s = TempoScheme::new(monitor, AepRate::slice(), vec![]);
        s.bind(&ModelSpec::new("m", 1, 32, 24)).unwrap();
        let task = TaskInfo::new("t", "", "clean", 100.0);
        s.on_episode_start(&task).unwrap();
        let obs = Observation::new(vec![0.0], "t", "");
        let out = ChunkOutput::new(ActionChunk::new(vec![0.0; 32], 32, 1).unwrap());
        let cx = ChunkContext::new(&out, &obs, &task, 0, 0);
        s.plan_chunk(&cx).unwrap();
        // 10 executed: 10 + 10 <= 24 -> continue; 20 executed: 20 + 10 > 24 -> replan.
        let at = |executed: usize| {
            DecisionContext::new(&obs, &task, &out, out.actions.steps(executed, 32), 10, executed, 0)
        };
        let d = s.decide(&at(10)).unwrap();
        assert!(d.fallback && d.decision == Decision::Continue);
        let d = s.decide(&at(20)).unwrap();
        assert!(d.fallback && d.decision == Decision::Replan);
        // The next chunk asks the monitor again.
        s.plan_chunk(&cx).unwrap();
        assert!(!s.decide(&at(10)).unwrap().fallback);
    }

    #[test]
    fn n_p_must_be_below_the_horizon() {
        let s = TempoScheme::new(fn_monitor(|_| Ok(0.0)), AepRate::slice(), vec![]).with_n_p(32);
        let err = s.check(&ModelSpec::new("m", 2, 32, 24)).unwrap_err();
        assert!(err.to_string().contains("tempo.n_p"), "{err}");
        assert!(s.with_n_p(10).check(&ModelSpec::new("m", 2, 32, 24)).is_ok());
    }
}
