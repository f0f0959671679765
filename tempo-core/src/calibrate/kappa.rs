//! Offline calibration: the per-task factor `kappa_task` fitted on demonstrations.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Calibrator, CalibratorRole};
use crate::atomic::write_atomic;
use crate::error::{Error, Result};
use crate::spec::TaskInfo;

/// Least-squares fit of one demonstration episode (paper Eq. "kappa-offline"):
/// `kappa_ep = argmin_k sum_u (v_u - k x_u)^2 = sum(v_u x_u) / sum(x_u^2)` with `x_u = u / T_bar`.
///
/// `points` are `(u, v_u)`: the step an estimate refers to (after its slice) and the estimate.
pub fn fit_kappa_episode(points: &[(usize, f32)], t_bar: f32) -> Result<f32> {
    if !(t_bar.is_finite() && t_bar > 0.0) {
        return Err(Error::InvalidTBar { task: "<kappa fit>".into(), value: t_bar });
    }
    let (mut vx, mut xx) = (0.0f64, 0.0f64);
    for &(u, v) in points {
        if !v.is_finite() {
            return Err(Error::NonFinite {
                what: "monitor estimate in a kappa fit".into(),
                index: u,
                value: v,
            });
        }
        let x = u as f64 / t_bar as f64;
        vx += v as f64 * x;
        xx += x * x;
    }
    if xx == 0.0 {
        return Err(Error::config("calibration", "a kappa fit needs at least one decision with u > 0"));
    }
    Ok((vx / xx) as f32)
}

/// The median (mean of the two middle values for an even count); `None` for no values or any NaN.
pub fn median(values: &[f32]) -> Option<f32> {
    if values.is_empty() || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f32::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// `kappa_task = median(kappa_ep)` over a task's demonstration episodes.
pub fn kappa_task(kappa_eps: &[f32]) -> Result<f32> {
    let k = median(kappa_eps).ok_or_else(|| {
        Error::config("calibration", "kappa_task needs at least one finite per-episode kappa")
    })?;
    if k > 0.0 {
        Ok(k)
    } else {
        Err(Error::config(
            "calibration",
            format!(
                "kappa_task = {k} is not positive: the monitor's estimates do not grow along the demonstrations; retrain it"
            ),
        ))
    }
}

/// Per-task `kappa_task` values, as written by `tempo monitor calibrate`. Tasks without an entry use
/// 1 (the paper's rule for tasks without demonstrations).
///
/// File format (JSON): `{"tasks": {"<task id>": <kappa_task>, ...}}`; other top-level keys are
/// metadata and ignored here.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KappaTable {
    /// `kappa_task` per task id.
    pub tasks: BTreeMap<String, f32>,
}

impl KappaTable {
    /// The factor of `task` (1 when the task has no entry).
    pub fn get(&self, task: &str) -> f32 {
        self.tasks.get(task).copied().unwrap_or(1.0)
    }

    /// Sets the factor of `task`.
    pub fn insert(&mut self, task: impl Into<String>, kappa: f32) -> Result<()> {
        check_kappa(kappa)?;
        self.tasks.insert(task.into(), kappa);
        Ok(())
    }

    /// Reads a table; every value must be positive and finite.
    pub fn load(path: &Path) -> Result<Self> {
        let bad = |source: crate::error::BoxError| Error::CalibrationFile { path: path.to_owned(), source };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.into()))?;
        let table: KappaTable = serde_json::from_str(&text).map_err(|e| bad(e.into()))?;
        for (task, k) in &table.tasks {
            check_kappa(*k).map_err(|_| bad(format!("task `{task}` has kappa {k}, must be > 0").into()))?;
        }
        Ok(table)
    }

    /// Writes the table atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("a map of floats serialises");
        write_atomic(path, text.as_bytes())
    }
}

fn check_kappa(k: f32) -> Result<()> {
    if k.is_finite() && k > 0.0 {
        Ok(())
    } else {
        Err(Error::config("kappa", format!("{k} must be positive and finite")))
    }
}

/// The offline factor alone, constant through the episode (an ablation: no online adaptation).
#[derive(Debug, Clone)]
pub struct OfflineKappa {
    table: KappaTable,
    current: f32,
}

impl OfflineKappa {
    /// Uses `table` for every episode.
    pub fn new(table: KappaTable) -> Self {
        OfflineKappa { table, current: 1.0 }
    }
}

impl Calibrator for OfflineKappa {
    fn role(&self) -> CalibratorRole {
        CalibratorRole::Kappa
    }
    fn on_episode_start(&mut self, task: &TaskInfo) -> Result<()> {
        self.current = self.table.get(&task.task);
        Ok(())
    }
    fn factor(&self) -> f32 {
        self.current
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_squares_by_hand() {
        // T_bar = 10; (u, v) = (2, 0.3), (4, 0.5), (6, 0.6): x = 0.2, 0.4, 0.6.
        // sum(v x) = 0.06 + 0.2 + 0.36 = 0.62; sum(x^2) = 0.04 + 0.16 + 0.36 = 0.56; k = 1.107142857.
        let k = fit_kappa_episode(&[(2, 0.3), (4, 0.5), (6, 0.6)], 10.0).unwrap();
        assert!((k - 0.62 / 0.56).abs() < 1e-6, "{k}");
        // A monitor exactly on the demonstrations' clock fits kappa = 1.
        let exact: Vec<_> = (1..=5).map(|i| (i * 10, i as f32 * 10.0 / 50.0)).collect();
        assert!((fit_kappa_episode(&exact, 50.0).unwrap() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn fit_rejects_degenerate_input() {
        assert!(fit_kappa_episode(&[], 10.0).is_err());
        assert!(fit_kappa_episode(&[(0, 0.5)], 10.0).is_err());
        assert!(fit_kappa_episode(&[(1, f32::NAN)], 10.0).is_err());
        assert!(matches!(fit_kappa_episode(&[(1, 0.1)], 0.0), Err(Error::InvalidTBar { .. })));
    }

    #[test]
    fn median_odd_even_and_kappa_task() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[1.0, f32::NAN]), None);
        assert_eq!(kappa_task(&[0.9, 1.3, 1.1]).unwrap(), 1.1);
        assert!(kappa_task(&[-1.0, -2.0, 0.5]).is_err());
    }

    #[test]
    fn table_defaults_to_one_and_round_trips() {
        let mut t = KappaTable::default();
        t.insert("reach", 1.25).unwrap();
        assert!(t.insert("bad", 0.0).is_err());
        assert_eq!(t.get("reach"), 1.25);
        assert_eq!(t.get("unknown"), 1.0);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("kappa.json");
        t.save(&p).unwrap();
        assert_eq!(KappaTable::load(&p).unwrap(), t);
        std::fs::write(&p, r#"{"tasks": {"reach": -2}}"#).unwrap();
        assert!(matches!(KappaTable::load(&p), Err(Error::CalibrationFile { .. })));
    }

    #[test]
    fn offline_kappa_is_constant_per_task() {
        let mut t = KappaTable::default();
        t.insert("a", 2.0).unwrap();
        let mut c = OfflineKappa::new(t);
        c.on_episode_start(&TaskInfo::new("a", "", "clean", 10.0)).unwrap();
        c.observe(5.0);
        assert_eq!(c.factor(), 2.0);
        c.on_episode_start(&TaskInfo::new("b", "", "clean", 10.0)).unwrap();
        assert_eq!(c.factor(), 1.0);
    }
}
