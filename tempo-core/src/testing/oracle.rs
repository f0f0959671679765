//! An oracle progress monitor for the toy.

use super::state::{SharedState, lock};
use crate::error::{Error, Result};
use crate::monitor::{MonitorQuery, ProgressMonitor};

/// Reads the toy's true state and simulates the candidate slice with the nominal (noise-free)
/// dynamics: the progress after the slice, 1 if it reaches the goal, and the current progress
/// minus 0.1 (at least 0) if it would touch the wall. A perfect monitor of the present, blind to
/// future noise: the upper bound a trained monitor approaches.
#[derive(Debug, Clone)]
pub struct OracleMonitor {
    state: SharedState,
}

impl OracleMonitor {
    pub(crate) fn new(state: SharedState) -> Self {
        OracleMonitor { state }
    }
}

impl ProgressMonitor for OracleMonitor {
    fn reset(&mut self) {}

    fn estimate(&mut self, q: &MonitorQuery<'_>) -> Result<f32> {
        if q.action_dim != 2 {
            return Err(Error::Shape {
                what: "oracle monitor action dim".into(),
                expected: 2,
                got: q.action_dim,
                hint: "the oracle only understands toy actions",
            });
        }
        let s = *lock(&self.state);
        let now = if s.success { 1.0 } else { s.progress_at(s.pos) };
        if s.done {
            return Ok(now);
        }
        let mut p = s.pos;
        for a in q.slice().chunks_exact(2) {
            let m = s.geometry.step(p, a);
            if m.collided {
                return Ok((now - 0.1).max(0.0));
            }
            p = m.pos;
            if s.geometry.at_goal(p) {
                return Ok(1.0);
            }
        }
        Ok(s.progress_at(p))
    }
}
