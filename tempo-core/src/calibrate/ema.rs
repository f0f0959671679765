//! In-episode calibration: `kappa` starts at `kappa_task` and follows the raw ratios by an EMA.

use super::{Calibrator, CalibratorRole, KappaTable};
use crate::error::Result;
use crate::spec::TaskInfo;

/// `kappa <- lambda * kappa + (1 - lambda) * r~_t` after each decision (paper Eq. "ema"), starting
/// each episode at the task's offline `kappa_task` (1 without one).
///
/// The factor is bounded below by `floor` (default 0.05): a run of negative raw ratios (the monitor
/// sees progress going backward) would otherwise drive `kappa` through zero and flip the sign of
/// every later calibrated ratio.
#[derive(Debug, Clone)]
pub struct EmaKappa {
    table: KappaTable,
    lambda: f32,
    floor: f32,
    kappa: f32,
}

impl EmaKappa {
    /// EMA with coefficient `lambda` in [0, 1] (paper: 0.5), starting from `table`.
    pub fn new(table: KappaTable, lambda: f32) -> Self {
        EmaKappa { table, lambda, floor: 0.05, kappa: 1.0 }
    }

    /// Sets the lower bound of the factor.
    pub fn with_floor(mut self, floor: f32) -> Self {
        self.floor = floor;
        self
    }

    /// The current `kappa` before the floor.
    pub fn kappa(&self) -> f32 {
        self.kappa
    }
}

impl Calibrator for EmaKappa {
    fn role(&self) -> CalibratorRole {
        CalibratorRole::Kappa
    }
    fn on_episode_start(&mut self, task: &TaskInfo) -> Result<()> {
        self.kappa = self.table.get(&task.task);
        Ok(())
    }
    fn factor(&self) -> f32 {
        self.kappa.max(self.floor)
    }
    fn observe(&mut self, raw_ratio: f32) {
        self.kappa = self.lambda * self.kappa + (1.0 - self.lambda) * raw_ratio;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ema_over_three_decisions_by_hand() {
        let mut table = KappaTable::default();
        table.insert("t", 1.2).unwrap();
        let mut c = EmaKappa::new(table, 0.5);
        c.on_episode_start(&TaskInfo::new("t", "", "clean", 100.0)).unwrap();
        assert_eq!(c.factor(), 1.2);
        // r~ = 1.6: 0.5 * 1.2 + 0.5 * 1.6 = 1.4
        c.observe(1.6);
        assert!((c.factor() - 1.4).abs() < 1e-6);
        // r~ = 0.4: 0.5 * 1.4 + 0.5 * 0.4 = 0.9
        c.observe(0.4);
        assert!((c.factor() - 0.9).abs() < 1e-6);
        // r~ = 1.1: 0.5 * 0.9 + 0.5 * 1.1 = 1.0
        c.observe(1.1);
        assert!((c.factor() - 1.0).abs() < 1e-6);
        // A new episode starts again from kappa_task.
        c.on_episode_start(&TaskInfo::new("t", "", "clean", 100.0)).unwrap();
        assert_eq!(c.factor(), 1.2);
    }

    #[test]
    fn floor_keeps_the_factor_positive() {
        let mut c = EmaKappa::new(KappaTable::default(), 0.5);
        c.on_episode_start(&TaskInfo::new("t", "", "clean", 100.0)).unwrap();
        c.observe(-3.0); // 0.5 - 1.5 = -1.0
        assert!((c.kappa() + 1.0).abs() < 1e-6);
        assert_eq!(c.factor(), 0.05);
    }
}
