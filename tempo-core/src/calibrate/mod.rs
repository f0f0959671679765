//! Calibrators: factors that align the raw ratio with the execution state.
//!
//! The TempoWAM scheme divides the raw ratio by the product of its calibrators' factors
//! (`kappa_final = kappa * delta'`). Each calibrator sees the task at episode start, every raw ratio
//! after its decision, and the episode's outcome.

mod delta;
mod ema;
mod kappa;

pub use delta::{DeltaBook, DeltaCalibrator, DeltaEntry, DeltaParams, SharedDeltaBook};
pub use ema::EmaKappa;
pub use kappa::{KappaTable, OfflineKappa, fit_kappa_episode, kappa_task, median};

use crate::error::Result;
use crate::spec::TaskInfo;

/// Which part of `kappa_final` a calibrator provides (reports record the two separately).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CalibratorRole {
    /// The per-task, in-episode factor `kappa`.
    Kappa,
    /// A scaling factor such as the cross-episode `delta'`.
    Scale,
}

/// One factor of `kappa_final`.
pub trait Calibrator: Send {
    /// Which part of `kappa_final` this is.
    fn role(&self) -> CalibratorRole {
        CalibratorRole::Scale
    }
    /// An episode of `task` starts.
    fn on_episode_start(&mut self, _task: &TaskInfo) -> Result<()> {
        Ok(())
    }
    /// The current factor (positive, finite).
    fn factor(&self) -> f32;
    /// The raw ratio of the decision just made (after the decision used [`factor`](Self::factor)).
    fn observe(&mut self, _raw_ratio: f32) {}
    /// The episode ended.
    fn on_episode_end(&mut self, _success: bool) -> Result<()> {
        Ok(())
    }
}

impl<C: Calibrator + ?Sized> Calibrator for Box<C> {
    fn role(&self) -> CalibratorRole {
        (**self).role()
    }
    fn on_episode_start(&mut self, task: &TaskInfo) -> Result<()> {
        (**self).on_episode_start(task)
    }
    fn factor(&self) -> f32 {
        (**self).factor()
    }
    fn observe(&mut self, raw_ratio: f32) {
        (**self).observe(raw_ratio)
    }
    fn on_episode_end(&mut self, success: bool) -> Result<()> {
        (**self).on_episode_end(success)
    }
}
