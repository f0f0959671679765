//! The calibration file: the offline `kappa_task` of every task for one trained monitor
//! (`docs/MONITOR.md`, "the calibration file"), as `tempo monitor calibrate` writes it and the
//! TempoWAM scheme loads it.
//!
//! The file names the monitor it belongs to by the identity of its weights ([`MonitorCard::hash`]),
//! so a calibration is never applied to another monitor.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tempo_core::{Error, KappaTable, Result, write_atomic};

use super::card::{FeatureSource, MonitorCard};
use crate::files::hex_sha256;

/// The calibration file's `format`.
pub const CALIBRATION_FORMAT: &str = "tempowam-calibration/1";

/// One task's calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskCalibration {
    /// Instruction.
    pub instruction: String,
    /// `T_bar` the fit used.
    pub t_bar: f32,
    /// Demonstrations fitted.
    pub episodes: usize,
    /// `kappa_task = median(kappa_ep)`.
    pub kappa: f32,
    /// Smallest and largest `kappa_ep`.
    pub kappa_ep_range: (f32, f32),
}

/// A calibration file (`calibration.json` by default, in the monitor's folder).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Always [`CALIBRATION_FORMAT`].
    pub format: String,
    /// The monitor's name.
    pub monitor: String,
    /// The monitor's weights identity ([`MonitorCard::hash`]: SHA-256 of its `rpm.safetensors`).
    pub monitor_sha256: String,
    /// Chunk size of the deployment the decision points follow.
    pub horizon: usize,
    /// Unconditional prefix.
    pub n_p: usize,
    /// Feature source.
    pub source: FeatureSource,
    /// Datasets.
    pub datasets: Vec<PathBuf>,
    /// Per task id.
    pub tasks: BTreeMap<String, TaskCalibration>,
    /// SHA-256 of the file's other fields (as [`Calibration::save`] writes them), set by `save`, so
    /// a value changed on disk is refused; files written before it existed load without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub check: Option<String>,
}

/// The `kappa_task` values a calibration file may hold.
pub const KAPPA_RANGE: (f32, f32) = (0.1, 10.0);

impl Calibration {
    /// Reads `path` and checks that it belongs to `card`.
    pub fn load(path: &Path, card: &MonitorCard) -> Result<Self> {
        let bad = |reason: String| Error::CalibrationFile { path: path.to_path_buf(), source: reason.into() };
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            action: "cannot read calibration file",
            path: path.to_path_buf(),
            source,
        })?;
        let c: Calibration =
            serde_json::from_str(&text).map_err(|e| bad(format!("not a calibration file ({e})")))?;
        if c.format != CALIBRATION_FORMAT {
            return Err(bad(format!("format {:?}, expected {CALIBRATION_FORMAT:?}", c.format)));
        }
        if c.monitor_sha256 != card.hash() {
            return Err(bad(format!(
                "it calibrates monitor `{}` (weights sha256 {}), not `{}` ({}): run `tempo monitor calibrate --monitor {}`",
                c.monitor,
                c.monitor_sha256,
                card.name,
                card.hash(),
                card.dir().display()
            )));
        }
        if let Some(check) = &c.check
            && *check != c.digest()
        {
            return Err(bad(
                "its check does not match its contents: the file was changed after tempo monitor calibrate wrote it; recalibrate".into(),
            ));
        }
        for (task, t) in &c.tasks {
            if !(t.kappa.is_finite() && (KAPPA_RANGE.0..=KAPPA_RANGE.1).contains(&t.kappa)) {
                return Err(bad(format!(
                    "task `{task}` has kappa_task {}, outside {:?}..={:?} (a fit of progress against u / T_bar is near 1): recalibrate with `tempo monitor calibrate`",
                    t.kappa, KAPPA_RANGE.0, KAPPA_RANGE.1
                )));
            }
            if !(t.t_bar.is_finite() && t.t_bar > 0.0) {
                return Err(bad(format!(
                    "task `{task}` has T_bar {}: must be a positive number of steps",
                    t.t_bar
                )));
            }
        }
        Ok(c)
    }

    /// Checks that the file was fitted for the deployment it is used in: chunks of `horizon`
    /// actions with `n_p` unconditional ones (the decision points the fit used).
    pub fn check_deployment(&self, path: &Path, horizon: usize, n_p: usize) -> Result<()> {
        if (self.horizon, self.n_p) == (horizon, n_p) {
            return Ok(());
        }
        Err(Error::CalibrationFile {
            path: path.to_path_buf(),
            source: format!(
                "it was fitted for chunks of {} actions with n_p = {}, and this deployment runs {horizon} with n_p = {n_p}: run `tempo monitor calibrate --horizon {horizon}` for it",
                self.horizon, self.n_p
            )
            .into(),
        })
    }

    /// Writes the file to `path` (pretty-printed JSON, with its [`Calibration::check`]),
    /// atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let checked = Calibration { check: Some(self.digest()), ..self.clone() };
        let text = serde_json::to_string_pretty(&checked).expect("a calibration serialises");
        write_atomic(path, text.as_bytes())
    }

    /// SHA-256 (hex) of the pretty JSON of every field but `check`.
    fn digest(&self) -> String {
        let bare = Calibration { check: None, ..self.clone() };
        hex_sha256(serde_json::to_string_pretty(&bare).expect("a calibration serialises").as_bytes())
    }

    /// The per-task factors, as the TempoWAM scheme takes them.
    pub fn kappa_table(&self) -> Result<KappaTable> {
        let mut t = KappaTable::default();
        for (task, c) in &self.tasks {
            t.insert(task.clone(), c.kappa)?;
        }
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    /// A calibration of the GRU fixture monitor with two tasks.
    fn calibration(card: &MonitorCard) -> Calibration {
        let task = |instruction: &str, kappa: f32| TaskCalibration {
            instruction: instruction.into(),
            t_bar: 80.0,
            episodes: 3,
            kappa,
            kappa_ep_range: (kappa - 0.1, kappa + 0.1),
        };
        Calibration {
            format: CALIBRATION_FORMAT.into(),
            monitor: card.name.clone(),
            monitor_sha256: card.hash().into(),
            horizon: 32,
            n_p: card.n_p,
            source: FeatureSource::Shared,
            datasets: vec!["runs/demos/clean".into()],
            tasks: [
                ("reach".to_owned(), task("reach the cube", 0.9)),
                ("push".to_owned(), task("push it", 1.2)),
            ]
            .into(),
            check: None,
        }
    }

    fn fixture_card() -> MonitorCard {
        MonitorCard::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rpm")).unwrap()
    }

    #[test]
    fn the_committed_calibrations_load_against_their_monitors() {
        for (monitor, files) in [
            ("rpm-fastwam-s2", ["calibration.json", "calibration-motus.json"]),
            ("rpm-fastwam-s", ["calibration.json", "calibration-motus.json"]),
        ] {
            let dir = root().join("monitors").join(monitor);
            let card = MonitorCard::load(&dir).unwrap();
            for file in files {
                let c =
                    Calibration::load(&dir.join(file), &card).unwrap_or_else(|e| panic!("{monitor}: {e}"));
                assert_eq!(c.monitor_sha256, card.hash());
                let kappa = c.kappa_table().unwrap();
                for (task, t) in &c.tasks {
                    assert_eq!(kappa.tasks.get(task), Some(&t.kappa), "{monitor}/{file}: {task}");
                }
            }
        }
    }

    #[test]
    fn save_then_load_round_trips_and_writes_what_the_cli_wrote() {
        let card = fixture_card();
        let cal = calibration(&card);
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let path = dir.join("calibration.json");
        cal.save(&path).unwrap();
        // The file is the calibration's JSON with its check last; it loads back equal.
        let text = std::fs::read_to_string(&path).unwrap();
        let bare = serde_json::to_string_pretty(&cal).unwrap();
        assert_eq!(text.split_once(",\n  \"check\"").unwrap().0, bare.strip_suffix("\n}").unwrap());
        let loaded = Calibration::load(&path, &card).unwrap();
        assert_eq!(Calibration { check: None, ..loaded.clone() }, cal);
        assert_eq!(loaded.check.as_deref().map(str::len), Some(64));
        let kappa = cal.kappa_table().unwrap();
        assert_eq!(kappa.tasks, [("push".to_owned(), 1.2), ("reach".to_owned(), 0.9)].into());
        // A value changed on disk, still plausible, is refused by the check.
        std::fs::write(&path, text.replace("\"kappa\": 1.2,", "\"kappa\": 1.3,")).unwrap();
        let e = Calibration::load(&path, &card).unwrap_err().to_string();
        assert!(e.contains("its check does not match"), "{e}");
    }

    #[test]
    fn a_calibration_of_another_monitor_says_how_to_recalibrate() {
        let card = fixture_card();
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let path = dir.join("calibration.json");
        Calibration { monitor_sha256: "0".repeat(64), ..calibration(&card) }.save(&path).unwrap();
        let e = Calibration::load(&path, &card).unwrap_err();
        assert!(matches!(e, Error::CalibrationFile { .. }), "{e}");
        let msg = e.to_string();
        assert!(msg.contains("run `tempo monitor calibrate --monitor"), "{msg}");
        assert!(msg.contains("the file was left as it is"), "{msg}");
    }

    #[test]
    fn unknown_fields_and_other_formats_are_refused() {
        let card = fixture_card();
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let path = dir.join("calibration.json");
        let mut json = serde_json::to_value(calibration(&card)).unwrap();
        json["tasks"]["reach"]["kappa_task"] = 0.5.into();
        std::fs::write(&path, json.to_string()).unwrap();
        let msg = Calibration::load(&path, &card).unwrap_err().to_string();
        assert!(
            msg.contains("not a calibration file") && msg.contains("unknown field `kappa_task`"),
            "{msg}"
        );
        let mut json = serde_json::to_value(calibration(&card)).unwrap();
        json["monitor_hash"] = "abc".into();
        std::fs::write(&path, json.to_string()).unwrap();
        let msg = Calibration::load(&path, &card).unwrap_err().to_string();
        assert!(msg.contains("unknown field `monitor_hash`"), "{msg}");
        Calibration { format: "tempowam-calibration/0".into(), ..calibration(&card) }.save(&path).unwrap();
        let msg = Calibration::load(&path, &card).unwrap_err().to_string();
        assert!(
            msg.contains("format \"tempowam-calibration/0\", expected \"tempowam-calibration/1\""),
            "{msg}"
        );
    }

    #[test]
    fn an_implausible_kappa_and_another_deployment_are_refused() {
        let card = fixture_card();
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("calibration.json");
        for (kappa, t_bar) in [(1e30, 80.0), (0.0, 80.0), (0.05, 80.0), (1.0, -3.0)] {
            let mut cal = calibration(&card);
            let t = cal.tasks.get_mut("push").unwrap();
            (t.kappa, t.t_bar) = (kappa, t_bar);
            cal.save(&path).unwrap();
            let e = Calibration::load(&path, &card).unwrap_err().to_string();
            assert!(e.contains("task `push`"), "{kappa} {t_bar}: {e}");
        }
        let cal = calibration(&card);
        assert!(cal.check_deployment(&path, 32, card.n_p).is_ok());
        let e = cal.check_deployment(&path, 16, card.n_p).unwrap_err().to_string();
        assert!(e.contains("chunks of 32 actions") && e.contains("--horizon 16"), "{e}");
        assert!(cal.check_deployment(&path, 32, card.n_p + 1).is_err());
    }
}
