//! The progress monitor: how far the task would be after the candidate slice runs.

use crate::error::Result;
use crate::observation::Observation;
use crate::spec::TaskInfo;

/// What a monitor sees at decision `t`.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub struct MonitorQuery<'a> {
    /// The current observation `o_t`.
    pub obs: &'a Observation,
    /// The task (instruction, id, `T_bar`).
    pub task: &'a TaskInfo,
    /// The remaining actions of the chunk `c_rem`, flat; the candidate slice is its first `n_t`.
    pub remaining: &'a [f32],
    /// Values per action.
    pub action_dim: usize,
    /// Length of the candidate slice.
    pub n_t: usize,
    /// The previous decision's estimate in this episode; `None` at the first decision (start token).
    pub v_prev: Option<f32>,
    /// Decision index within the episode (0 at the first decision).
    pub t: usize,
    /// Steps executed so far (`u_t`).
    pub u: usize,
    /// Observation features the model returned with the current chunk, if any.
    pub features: Option<&'a [f32]>,
}

impl<'a> MonitorQuery<'a> {
    /// A query; the executor builds these, tests and monitor ports build them by hand.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        obs: &'a Observation,
        task: &'a TaskInfo,
        remaining: &'a [f32],
        action_dim: usize,
        n_t: usize,
        v_prev: Option<f32>,
        t: usize,
        u: usize,
    ) -> Self {
        MonitorQuery { obs, task, remaining, action_dim, n_t, v_prev, t, u, features: None }
    }

    /// Attaches the chunk's features.
    pub fn with_features(mut self, features: Option<&'a [f32]>) -> Self {
        self.features = features;
        self
    }

    /// The candidate slice `c_rem[..n_t]`, flat.
    pub fn slice(&self) -> &'a [f32] {
        &self.remaining[..self.n_t * self.action_dim]
    }
}

/// Estimates the task progress `v_t` in [0, 1] reached once the candidate slice has run.
///
/// Its recurrent state lives for a whole episode, across chunks; [`reset`](Self::reset) starts a new
/// one. One `estimate` call is one decision: implementations carry state instead of recomputing the
/// history.
pub trait ProgressMonitor: Send {
    /// Starts a new episode.
    fn reset(&mut self);
    /// The estimate for this decision; the scheme rejects NaN and values outside [0, 1].
    fn estimate(&mut self, q: &MonitorQuery<'_>) -> Result<f32>;
}

impl<M: ProgressMonitor + ?Sized> ProgressMonitor for Box<M> {
    fn reset(&mut self) {
        (**self).reset()
    }
    fn estimate(&mut self, q: &MonitorQuery<'_>) -> Result<f32> {
        (**self).estimate(q)
    }
}

/// A stateless monitor made from a closure; see [`fn_monitor`].
pub struct FnMonitor<F>(F);

/// Turns `|q| -> Result<f32>` into a [`ProgressMonitor`] (for tests and quick experiments).
///
/// ```
/// use tempo_core::{fn_monitor, ProgressMonitor};
/// // Time-based progress: where the episode would be after the slice, on the demonstrations' clock.
/// let monitor = fn_monitor(|q| Ok(((q.u + q.n_t) as f32 / q.task.t_bar).min(1.0)));
/// # let _: &dyn ProgressMonitor = &monitor;
/// ```
pub fn fn_monitor<F>(f: F) -> FnMonitor<F>
where
    F: FnMut(&MonitorQuery<'_>) -> Result<f32> + Send,
{
    FnMonitor(f)
}

impl<F> ProgressMonitor for FnMonitor<F>
where
    F: FnMut(&MonitorQuery<'_>) -> Result<f32> + Send,
{
    fn reset(&mut self) {}
    fn estimate(&mut self, q: &MonitorQuery<'_>) -> Result<f32> {
        (self.0)(q)
    }
}

/// A monitor that always says the same thing (benchmarks, tests).
#[derive(Debug, Clone, Copy)]
pub struct ConstantMonitor(pub f32);

impl ProgressMonitor for ConstantMonitor {
    fn reset(&mut self) {}
    fn estimate(&mut self, _q: &MonitorQuery<'_>) -> Result<f32> {
        Ok(self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slice_is_the_first_n_t_actions() {
        let obs = Observation::new(vec![], "t", "i");
        let task = TaskInfo::new("t", "i", "clean", 10.0);
        let rem = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let q = MonitorQuery::new(&obs, &task, &rem, 2, 2, None, 0, 10);
        assert_eq!(q.slice(), &[1.0, 2.0, 3.0, 4.0]);
        let mut m = fn_monitor(|q| Ok(q.n_t as f32 / 10.0));
        assert_eq!(m.estimate(&q).unwrap(), 0.2);
    }
}
