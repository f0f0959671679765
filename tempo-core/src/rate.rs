//! The AEP rate rule: compare the progress rate a slice achieves with the rate needed to finish on time.

use serde::{Deserialize, Serialize};

/// Inputs of one rate computation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateContext {
    /// Previous estimate (0 at the first decision of an episode).
    pub v_prev: f32,
    /// This decision's estimate.
    pub v_t: f32,
    /// Candidate slice length `n_t` (>= 1).
    pub n_t: usize,
    /// Steps executed so far `u_t`.
    pub u: usize,
    /// `u_ref`: the step the previous estimate described (0 at the first decision of an episode,
    /// `u_{t-1} + n_{t-1}` afterwards). Only the [`RateSpan::Elapsed`] span reads it.
    pub u_ref: usize,
    /// Mean demonstration length `T_bar` (> 0).
    pub t_bar: f32,
}

/// The rates of one decision.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rates {
    /// `rho_cur`: progress per step the slice would achieve.
    pub rho_cur: f32,
    /// `rho_need`: progress per step still needed.
    pub rho_need: f32,
    /// `r~ = rho_cur / rho_need`.
    pub raw_ratio: f32,
}

/// Turns an estimate into a scale-free raw ratio.
pub trait RateRule: Send {
    /// The rates for one decision.
    fn rates(&self, cx: &RateContext) -> Rates;
}

/// The steps that divide `v_t - v_prev` in `rho_cur`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RateSpan {
    /// `n_t`: the paper's literal formula. At an episode's first decision `v_prev = 0` describes
    /// step 0 while `v_t` describes step `u_t + n_t = n_p + n_t`, so the first rate comes out about
    /// twice the true one.
    Slice,
    /// `(u_t + n_t) - u_ref`: the steps between what `v_prev` and `v_t` describe (`n_p + n_t` at the
    /// first decision, `n_t` in steady state, `n_p + n_t` after a chunk ran out). Never below 1.
    #[default]
    Elapsed,
}

impl RateSpan {
    /// The span of one decision, at least 1.
    pub fn steps(self, cx: &RateContext) -> usize {
        self.between(cx.u, cx.n_t, cx.u_ref)
    }

    /// The span of a decision at step `u` over a slice of `n_t`, when the previous estimate
    /// described step `u_ref` (see [`RateContext`]); at least 1.
    pub fn between(self, u: usize, n_t: usize, u_ref: usize) -> usize {
        let span = match self {
            RateSpan::Slice => n_t,
            RateSpan::Elapsed => (u + n_t).saturating_sub(u_ref),
        };
        span.max(1)
    }
}

/// The paper's rule (Sec. "AEP Module"):
/// `rho_cur = (v_t - v_prev) / span` (`span = n_t` in the paper, see [`RateSpan`]),
/// `rho_need = max((1 - v_prev) / max(T_bar - u_t, n_t), floor / T_bar)`, `r~ = rho_cur / rho_need`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AepRate {
    /// The floor of the needed rate, in units of `1 / T_bar` (paper: 0.2).
    pub floor: f32,
    /// What divides the estimate's change.
    pub span: RateSpan,
}

impl Default for AepRate {
    fn default() -> Self {
        AepRate { floor: 0.2, span: RateSpan::default() }
    }
}

impl AepRate {
    /// The paper's literal formula (`span = n_t`).
    pub fn slice() -> Self {
        AepRate { span: RateSpan::Slice, ..AepRate::default() }
    }
}

impl RateRule for AepRate {
    fn rates(&self, cx: &RateContext) -> Rates {
        let n = cx.n_t.max(1) as f32;
        let rho_cur = (cx.v_t - cx.v_prev) / self.span.steps(cx) as f32;
        let left = (cx.t_bar - cx.u as f32).max(n);
        let rho_need = ((1.0 - cx.v_prev) / left).max(self.floor / cx.t_bar);
        Rates { rho_cur, rho_need, raw_ratio: rho_cur / rho_need }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A steady-state decision: the previous estimate described step `u` (both spans are `n_t`).
    fn cx(v_prev: f32, v_t: f32, n_t: usize, u: usize, t_bar: f32) -> RateContext {
        RateContext { v_prev, v_t, n_t, u, u_ref: u, t_bar }
    }

    fn close(a: f32, b: f32) {
        assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "{a} != {b}");
    }

    #[test]
    fn rates_on_schedule() {
        // T_bar = 100, u = 20, v_prev = 0.2, v_t = 0.3, n_t = 10:
        // rho_cur = 0.1 / 10 = 0.01; rho_need = max(0.8 / 80, 0.2 / 100) = 0.01; r~ = 1.
        let r = AepRate::default().rates(&cx(0.2, 0.3, 10, 20, 100.0));
        close(r.rho_cur, 0.01);
        close(r.rho_need, 0.01);
        close(r.raw_ratio, 1.0);
    }

    #[test]
    fn rho_need_floor_binds_near_the_end() {
        // v_prev = 0.95, u = 50 of T_bar = 100: (0.05 / 50) = 0.001 < 0.2 / 100 = 0.002 -> floor.
        let r = AepRate::default().rates(&cx(0.95, 0.97, 10, 50, 100.0));
        close(r.rho_need, 0.002);
        close(r.rho_cur, 0.002);
        close(r.raw_ratio, 1.0);
    }

    #[test]
    fn remaining_steps_are_guarded_by_n_t_past_t_bar() {
        // u = 95 > T_bar - n_t: max(100 - 95, 10) = 10, so rho_need = max(0.5 / 10, 0.002) = 0.05.
        let r = AepRate::default().rates(&cx(0.5, 0.6, 10, 95, 100.0));
        close(r.rho_need, 0.05);
        close(r.raw_ratio, 0.2);
        // u = 130 past T_bar: T_bar - u < 0, the guard still gives 10.
        let r = AepRate::default().rates(&cx(0.5, 0.6, 10, 130, 100.0));
        close(r.rho_need, 0.05);
    }

    #[test]
    fn first_decision_and_backward_progress() {
        // First decision: v_prev = 0 describes step 0, u = 10, T_bar = 60, n_t = 10, v_t = 0.25.
        let first = RateContext { u_ref: 0, ..cx(0.0, 0.25, 10, 10, 60.0) };
        // slice: rho_cur = 0.25 / 10 = 0.025, rho_need = max(1 / 50, 0.2 / 60) = 0.02, r~ = 1.25.
        let r = AepRate::slice().rates(&first);
        close(r.rho_cur, 0.025);
        close(r.raw_ratio, 1.25);
        // elapsed: span = (10 + 10) - 0 = 20, rho_cur = 0.0125, r~ = 0.625.
        let r = AepRate::default().rates(&first);
        close(r.rho_cur, 0.0125);
        close(r.rho_need, 0.02);
        close(r.raw_ratio, 0.625);
        // Progress going backward gives a negative ratio.
        let r = AepRate::default().rates(&cx(0.5, 0.4, 5, 10, 60.0));
        close(r.rho_cur, -0.02);
        assert!(r.raw_ratio < 0.0);
    }

    #[test]
    fn elapsed_span_after_a_replan_and_after_an_exhausted_chunk() {
        // Previous decision at u = 30 with n_t = 10 replanned: v_prev describes step 40. The new
        // chunk's prefix of 10 ran, so u = 40 and v_t describes 50: span 10, as the slice.
        let after_replan = RateContext { u_ref: 40, ..cx(0.4, 0.5, 10, 40, 100.0) };
        assert_eq!(RateSpan::Elapsed.steps(&after_replan), 10);
        assert_eq!(RateSpan::Slice.steps(&after_replan), 10);
        // The previous slice (u = 20, n_t = 10) ran and the chunk ran out; the next chunk's prefix of
        // 10 ran too, so u = 40 and v_t describes 50 while v_prev described 30: span 20.
        let exhausted = RateContext { u_ref: 30, ..cx(0.3, 0.5, 10, 40, 100.0) };
        assert_eq!(RateSpan::Elapsed.steps(&exhausted), 20);
        // rho_cur = 0.2 / 20 = 0.01; rho_need = max(0.7 / 60, 0.002) = 0.011667; r~ = 0.857143.
        let r = AepRate::default().rates(&exhausted);
        close(r.rho_cur, 0.01);
        close(r.rho_need, 0.7 / 60.0);
        close(r.raw_ratio, 0.857_143);
        // A short tail slice: n_t = 4 at u = 28, v_prev described 28: span 4.
        assert_eq!(RateSpan::Elapsed.steps(&RateContext { u_ref: 28, ..cx(0.3, 0.4, 4, 28, 100.0) }), 4);
        // A reference past the slice (never produced by the scheme) is held at one step.
        assert_eq!(RateSpan::Elapsed.steps(&RateContext { u_ref: 90, ..cx(0.3, 0.4, 4, 28, 100.0) }), 1);
    }
}
