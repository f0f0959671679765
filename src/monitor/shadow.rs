//! A monitor run beside another on the same queries: the primary's estimate drives the decisions,
//! the shadow's is recorded, so that two precisions of one monitor can be compared decision by
//! decision on one trajectory (`tempo monitor diagnose precision`), and the decision the shadow's
//! estimate would have made, recomputed from the primary's recorded signals.

use std::sync::{Arc, Mutex};

use tempo_core::{Decision, DecisionRecord, MonitorQuery, ProgressMonitor, RateSpan, Result};

/// The primary monitor, with a shadow asked the same queries (the same features, slice and
/// `v_prev`; the shadow carries its own recurrent state).
pub struct ShadowMonitor {
    primary: Box<dyn ProgressMonitor>,
    shadow: Box<dyn ProgressMonitor>,
    log: Arc<Mutex<Vec<f32>>>,
}

impl ShadowMonitor {
    /// `primary` decides; `shadow`'s estimates go to the returned log, one per estimate, in order.
    pub fn new(
        primary: Box<dyn ProgressMonitor>,
        shadow: Box<dyn ProgressMonitor>,
    ) -> (Self, Arc<Mutex<Vec<f32>>>) {
        let log = Arc::new(Mutex::new(Vec::new()));
        (ShadowMonitor { primary, shadow, log: log.clone() }, log)
    }
}

impl ProgressMonitor for ShadowMonitor {
    fn reset(&mut self) {
        self.primary.reset();
        self.shadow.reset();
    }

    fn estimate(&mut self, q: &MonitorQuery<'_>) -> Result<f32> {
        let v = self.primary.estimate(q)?;
        let shadow = self.shadow.estimate(q)?;
        self.log.lock().unwrap_or_else(|e| e.into_inner()).push(shadow);
        Ok(v)
    }
}

/// The TempoWAM rule's constants a recomputed decision needs.
#[derive(Debug, Clone, Copy)]
pub struct Rule {
    /// The rate span of the scheme.
    pub span: RateSpan,
    /// The continue threshold on the calibrated ratio.
    pub threshold: f32,
}

impl Rule {
    /// The decision of estimate `v_t` in place of `d`'s own, everything else as `d` recorded it:
    /// `rho_cur = (v_t - v_prev) / span`, `ratio = rho_cur / rho_need / (kappa * delta')`, continue
    /// when `ratio >= threshold` (tempo-core's `TempoScheme`); `u_ref` is the step the previous
    /// estimate described.
    pub fn decide(&self, d: &DecisionRecord, v_t: f32, u_ref: usize) -> Decision {
        let s = &d.signals;
        let span = self.span.between(d.u, d.n_t, u_ref);
        let ratio = (v_t - s.v_prev) / span as f32 / s.rho_need / (s.kappa * s.delta);
        if ratio >= self.threshold { Decision::Continue } else { Decision::Replan }
    }

    /// For each monitored decision of an episode (not a fallback), `(primary's decision
    /// recomputed, the shadow's)`, pairing the k-th monitored decision with the k-th shadow
    /// estimate; `None` when the counts differ.
    pub fn pairs(&self, decisions: &[DecisionRecord], shadow: &[f32]) -> Option<Vec<(Decision, Decision)>> {
        let monitored: Vec<&DecisionRecord> = decisions.iter().filter(|d| !d.fallback).collect();
        if monitored.len() != shadow.len() {
            return None;
        }
        let mut u_ref = 0;
        let mut out = Vec::with_capacity(shadow.len());
        for (d, &v) in monitored.into_iter().zip(shadow) {
            out.push((self.decide(d, d.signals.v_t, u_ref), self.decide(d, v, u_ref)));
            u_ref = d.u + d.n_t;
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tempo_core::{Signals, Stage};

    fn record(u: usize, n_t: usize, v_prev: f32, v_t: f32, rho_need: f32, kappa: f32) -> DecisionRecord {
        let mut signals = Signals::NONE;
        signals.v_prev = v_prev;
        signals.v_t = v_t;
        signals.rho_need = rho_need;
        signals.kappa = kappa;
        signals.delta = 1.0;
        DecisionRecord {
            call: 0,
            t: 0,
            u,
            n_t,
            decision: Decision::Continue,
            stage: Stage { name: "s".into(), hard: false },
            fallback: false,
            signals,
        }
    }

    #[test]
    fn a_decision_is_recomputed_from_the_recorded_rates() {
        let rule = Rule { span: RateSpan::Elapsed, threshold: 1.0 };
        // u = 10, n_t = 10, u_ref = 0: span 20. v_prev = 0.1, rho_need = 0.01, kappa 1:
        // v = 0.35 -> rho_cur = 0.25 / 20 = 0.0125, ratio 1.25: continue;
        // v = 0.25 -> 0.15 / 20 = 0.0075, ratio 0.75: replan.
        let d = record(10, 10, 0.1, 0.35, 0.01, 1.0);
        assert_eq!(rule.decide(&d, 0.35, 0), Decision::Continue);
        assert_eq!(rule.decide(&d, 0.25, 0), Decision::Replan);
        // The slice span divides by n_t = 10: v = 0.25 -> 0.015, ratio 1.5: continue.
        let slice = Rule { span: RateSpan::Slice, threshold: 1.0 };
        assert_eq!(slice.decide(&d, 0.25, 0), Decision::Continue);
        // kappa 2 halves the ratio: 1.25 -> 0.625.
        assert_eq!(rule.decide(&record(10, 10, 0.1, 0.35, 0.01, 2.0), 0.35, 0), Decision::Replan);
    }

    #[test]
    fn pairs_skip_fallbacks_and_carry_u_ref() {
        let rule = Rule { span: RateSpan::Elapsed, threshold: 1.0 };
        let mut fb = record(0, 10, 0.0, 0.0, 0.01, 1.0);
        fb.fallback = true;
        // Second monitored decision: u = 20, n_t = 10, u_ref = 10 + 10 = 20: span 10.
        // v_prev 0.2, rho_need 0.01: v = 0.31 -> ratio 1.1 (continue), v = 0.29 -> 0.9 (replan).
        let ds = [record(10, 10, 0.0, 0.3, 0.01, 1.0), fb, record(20, 10, 0.2, 0.31, 0.01, 1.0)];
        let pairs = rule.pairs(&ds, &[0.3, 0.29]).unwrap();
        assert_eq!(
            pairs,
            vec![(Decision::Continue, Decision::Continue), (Decision::Continue, Decision::Replan)]
        );
        assert!(rule.pairs(&ds, &[0.3]).is_none());
    }
}
