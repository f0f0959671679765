//! The toy's true state, which the environment writes and the oracle monitor reads.

use std::sync::{Arc, Mutex, MutexGuard};

use super::geometry::Geometry;

/// The true state, shared with the oracle monitor.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ToyState {
    pub geometry: Geometry,
    pub pos: [f32; 2],
    /// Remaining path length at reset (progress is measured against it).
    pub start_remaining: f32,
    pub done: bool,
    pub success: bool,
}

impl ToyState {
    /// True progress at `p`: the fraction of the start's remaining path already covered.
    pub fn progress_at(&self, p: [f32; 2]) -> f32 {
        (1.0 - self.geometry.remaining(p) / self.start_remaining).clamp(0.0, 1.0)
    }
}

pub(crate) type SharedState = Arc<Mutex<ToyState>>;

pub(crate) fn lock(s: &SharedState) -> MutexGuard<'_, ToyState> {
    // Plain numbers: a panic elsewhere cannot leave them half-written.
    s.lock().unwrap_or_else(|e| e.into_inner())
}
