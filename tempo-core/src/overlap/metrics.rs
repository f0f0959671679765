//! What an overlapped episode leaves behind: the executor's [`EpisodeReport`] plus the control
//! loop's counters, and the jerk of the executed actions at chunk switches and inside chunks.

use serde::{Deserialize, Serialize};

use crate::report::EpisodeReport;

/// One episode of an overlapped loop.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OverlapReport {
    /// Success, steps, calls, chunks and decisions, as the synchronous executor reports them.
    pub episode: EpisodeReport,
    /// The control period (ms).
    pub period_ms: f64,
    /// Control ticks the episode took: executed steps plus starved ticks.
    pub ticks: usize,
    /// Ticks the robot held because it had no action left.
    pub starved_ticks: usize,
    /// Those of them before the first action: the first call's round trip, which no loop hides
    /// (the floor of the wall time counts it).
    pub startup_ticks: usize,
    /// Actions the model predicted: the sum of the horizons of the chunks that came back, plus
    /// the model's horizon for a request still in flight at the end.
    pub predicted_actions: usize,
    /// Requests started early (before the chunk ran out or the scheme replanned).
    pub early_starts: usize,
    /// Chunks that came back too late to use (the robot had passed their last step).
    pub dropped_chunks: usize,
    /// Every executed action, flat, `steps x action_dim` (left out of JSON).
    #[serde(skip)]
    pub actions: Vec<f32>,
    /// Per executed step: whether its action mixes chunks differently from the step before (a
    /// chunk switch, a blend step, the end of a merge); left out of JSON.
    #[serde(skip)]
    pub transitions: Vec<bool>,
}

impl OverlapReport {
    /// Steps executed.
    pub fn executed_actions(&self) -> usize {
        self.episode.steps
    }

    /// Wall time in virtual ms: ticks x period, which is (executed + starved) x period.
    pub fn wall_ms(&self) -> f64 {
        self.ticks as f64 * self.period_ms
    }

    /// The mean |jerk| at chunk switches and inside chunks ([`jerk`]).
    pub fn jerk(&self) -> JerkSums {
        let dim = self.actions.len().checked_div(self.transitions.len()).unwrap_or(1).max(1);
        jerk(&self.actions, dim, &self.transitions)
    }
}

/// Sums of the jerk norms at chunk switches and inside chunks, so that episodes pool by adding.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct JerkSums {
    /// Sum of |jerk| over windows that span a chunk switch.
    pub switch_sum: f64,
    /// Such windows.
    pub switch_n: usize,
    /// Sum of |jerk| over the other windows.
    pub inside_sum: f64,
    /// Such windows.
    pub inside_n: usize,
}

impl JerkSums {
    /// Adds another episode's sums.
    pub fn add(&mut self, o: &JerkSums) {
        self.switch_sum += o.switch_sum;
        self.switch_n += o.switch_n;
        self.inside_sum += o.inside_sum;
        self.inside_n += o.inside_n;
    }

    /// Mean |jerk| at switches (`None` without such windows).
    pub fn at_switch(&self) -> Option<f64> {
        (self.switch_n > 0).then(|| self.switch_sum / self.switch_n as f64)
    }

    /// Mean |jerk| inside chunks (`None` without such windows).
    pub fn inside(&self) -> Option<f64> {
        (self.inside_n > 0).then(|| self.inside_sum / self.inside_n as f64)
    }
}

/// The jerk of an executed action sequence (`steps x dim`, flat): the third finite difference
/// `j_k = a_k - 3 a_{k-1} + 3 a_{k-2} - a_{k-3}` for `k >= 3`, its Euclidean norm, summed
/// separately over windows at a chunk switch (a step `k-2..=k` whose action mixes chunks
/// differently from the step before: the window holds actions of both sides) and the others.
///
/// # Panics
/// When `transitions` does not hold one flag per step.
pub fn jerk(actions: &[f32], dim: usize, transitions: &[bool]) -> JerkSums {
    let steps = actions.len() / dim.max(1);
    assert_eq!(transitions.len(), steps, "one transition flag per executed step");
    let a = |k: usize, d: usize| f64::from(actions[k * dim + d]);
    let mut sums = JerkSums::default();
    for k in 3..steps {
        let norm = (0..dim)
            .map(|d| a(k, d) - 3.0 * a(k - 1, d) + 3.0 * a(k - 2, d) - a(k - 3, d))
            .map(|j| j * j)
            .sum::<f64>()
            .sqrt();
        if transitions[k - 2..=k].iter().any(|&t| t) {
            sums.switch_sum += norm;
            sums.switch_n += 1;
        } else {
            sums.inside_sum += norm;
            sums.inside_n += 1;
        }
    }
    sums
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jerk_is_the_third_difference_split_at_switches() {
        // 1-D: 0 0 0 0 | 1 1 1 1, the switch at step 4. j_3 = 0; j_4 = 1; j_5 = 1 - 3 = -2;
        // j_6 = 1 - 3 + 3 = 1; j_7 = 0. Windows 4..=6 span the switch.
        let actions = [0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0];
        let mut transitions = [false; 8];
        transitions[4] = true;
        let s = jerk(&actions, 1, &transitions);
        assert_eq!((s.switch_n, s.inside_n), (3, 2));
        assert!((s.at_switch().unwrap() - 4.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.inside(), Some(0.0));
        // 2-D: the norm over the dimensions; a cubic ramp has a constant jerk of 6.
        let cubic: Vec<f32> = (0..5).flat_map(|k| [(k * k * k) as f32, 0.0]).collect();
        let s = jerk(&cubic, 2, &[false; 5]);
        assert_eq!((s.inside_n, s.inside()), (2, Some(6.0)));
        assert_eq!(s.at_switch(), None);
        let mut pooled = JerkSums::default();
        pooled.add(&s);
        pooled.add(&s);
        assert_eq!((pooled.inside_n, pooled.inside_sum), (4, 24.0));
    }

    #[test]
    fn wall_time_is_ticks_times_the_period() {
        let mut r = OverlapReport { period_ms: 25.0, ticks: 12, starved_ticks: 4, ..Default::default() };
        r.episode.steps = 8;
        assert_eq!(r.wall_ms(), 300.0);
        assert_eq!(r.wall_ms(), (r.executed_actions() + r.starved_ticks) as f64 * 25.0);
        let json = serde_json::to_string(&r).unwrap();
        assert!(!json.contains("transitions") && json.contains("\"starved_ticks\":4"), "{json}");
    }
}
