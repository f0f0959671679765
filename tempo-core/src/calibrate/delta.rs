//! Cross-episode calibration: a per-task factor `delta'` steered toward a target success rate and
//! persisted between runs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

use serde::{Deserialize, Serialize};

use super::Calibrator;
use crate::atomic::write_atomic;
use crate::error::{Error, Result};
use crate::spec::TaskInfo;

/// Constants of the success-gated update (paper Eq. "delta"; defaults from its implementation details).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeltaParams {
    /// `delta'_init` (0.8).
    pub init: f32,
    /// Target success rate `s*` (0.95).
    pub target: f32,
    /// Step size `eta` (0.05); 0 freezes `delta'`.
    pub eta: f32,
    /// Lower clip bound `delta_min` (0.4).
    pub min: f32,
    /// Upper clip bound `delta_max` (1.0).
    pub max: f32,
    /// EMA coefficient `beta` of the success estimate `s_hat` (0.9).
    pub beta: f32,
}

impl Default for DeltaParams {
    fn default() -> Self {
        DeltaParams { init: 0.8, target: 0.95, eta: 0.05, min: 0.4, max: 1.0, beta: 0.9 }
    }
}

impl DeltaParams {
    /// Checks every constant; `prefix` is the config path of this table (`tempo.delta`).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let f = |name: &str| format!("{prefix}.{name}");
        let check = |name: &str, v: f32, ok: bool, what: &str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(Error::config(f(name), format!("= {v}: must be {what}")))
            }
        };
        check("target", self.target, self.target > 0.0 && self.target <= 1.0, "in (0, 1]")?;
        check("eta", self.eta, self.eta >= 0.0, "finite and >= 0")?;
        check("beta", self.beta, (0.0..=1.0).contains(&self.beta), "in [0, 1]")?;
        check("min", self.min, self.min > 0.0, "positive")?;
        check("max", self.max, self.max >= self.min, &format!("finite and >= min ({})", self.min))?;
        let init_ok = self.init >= self.min && self.init <= self.max;
        check("init", self.init, init_ok, &format!("in [min, max] = [{}, {}]", self.min, self.max))
    }

    /// One episode's update: `s_hat <- beta s_hat + (1 - beta) success`, then
    /// `delta' <- clip(delta' - eta (s_hat - s*) / s*, min, max)`.
    pub fn update(&self, entry: &mut DeltaEntry, success: bool) {
        let s = if success { 1.0 } else { 0.0 };
        entry.s_hat = self.beta * entry.s_hat + (1.0 - self.beta) * s;
        entry.delta =
            (entry.delta - self.eta * (entry.s_hat - self.target) / self.target).clamp(self.min, self.max);
        entry.episodes += 1;
    }

    /// The state of a task seen for the first time: `delta'_init`, `s_hat = s*`.
    pub fn fresh(&self) -> DeltaEntry {
        DeltaEntry { delta: self.init, s_hat: self.target, episodes: 0 }
    }
}

/// The persisted state of one task.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeltaEntry {
    /// Current `delta'`.
    pub delta: f32,
    /// EMA of recent success `s_hat`.
    pub s_hat: f32,
    /// Episodes folded in so far.
    pub episodes: u64,
}

/// `delta'` per task, as a JSON file: `{"tasks": {"<task id>": {"delta": .., "s_hat": .., "episodes": ..}}}`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeltaBook {
    /// State per task id.
    pub tasks: BTreeMap<String, DeltaEntry>,
}

impl DeltaBook {
    /// Reads a book. A missing file is an empty book (first run); an unreadable or corrupt file is
    /// [`Error::CalibrationFile`] and is left untouched.
    pub fn load(path: &Path) -> Result<Self> {
        let bad = |source: crate::error::BoxError| Error::CalibrationFile { path: path.to_owned(), source };
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(DeltaBook::default()),
            Err(e) => return Err(bad(e.into())),
        };
        let book: DeltaBook = serde_json::from_str(&text).map_err(|e| bad(e.into()))?;
        for (task, e) in &book.tasks {
            let ok = e.delta.is_finite() && e.delta > 0.0 && (0.0..=1.0).contains(&e.s_hat);
            if !ok {
                return Err(bad(format!("task `{task}` has delta {} and s_hat {}", e.delta, e.s_hat).into()));
            }
        }
        Ok(book)
    }

    /// The book that folding `outcomes` (task id, success), in order, into an empty book gives:
    /// what a run's results say its book must hold.
    pub fn replay<'a>(params: &DeltaParams, outcomes: impl IntoIterator<Item = (&'a str, bool)>) -> Self {
        let mut book = DeltaBook::default();
        for (task, success) in outcomes {
            let entry = book.tasks.entry(task.to_string()).or_insert_with(|| params.fresh());
            params.update(entry, success);
        }
        book
    }

    /// Writes the book atomically (temp file + rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("a map of floats serialises");
        write_atomic(path, text.as_bytes())
    }
}

/// A [`DeltaBook`] shared by the schemes of one run, optionally backed by a file that is rewritten
/// (atomically) after every episode.
#[derive(Debug, Clone, Default)]
pub struct SharedDeltaBook {
    book: Arc<Mutex<DeltaBook>>,
    path: Option<PathBuf>,
}

impl SharedDeltaBook {
    /// A book that lives in memory only.
    pub fn in_memory() -> Self {
        Self::default()
    }

    /// Opens (or starts) the book at `path`; see [`DeltaBook::load`].
    pub fn open(path: impl Into<PathBuf>) -> Result<Self> {
        let path = path.into();
        let book = DeltaBook::load(&path)?;
        Ok(SharedDeltaBook { book: Arc::new(Mutex::new(book)), path: Some(path) })
    }

    /// A copy of the current state.
    pub fn snapshot(&self) -> DeltaBook {
        self.lock().clone()
    }

    /// The backing file, if any.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    fn lock(&self) -> MutexGuard<'_, DeltaBook> {
        // The book holds plain numbers, so a panic elsewhere cannot leave it half-updated.
        self.book.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The cross-episode factor `delta'` of the current task.
#[derive(Debug, Clone)]
pub struct DeltaCalibrator {
    params: DeltaParams,
    book: SharedDeltaBook,
    task: String,
    current: f32,
}

impl DeltaCalibrator {
    /// Reads and updates `book` with `params`.
    pub fn new(params: DeltaParams, book: SharedDeltaBook) -> Self {
        DeltaCalibrator { current: params.init, params, book, task: String::new() }
    }
}

impl Calibrator for DeltaCalibrator {
    fn on_episode_start(&mut self, task: &TaskInfo) -> Result<()> {
        self.task.clone_from(&task.task);
        let mut book = self.book.lock();
        self.current = match book.tasks.get(&task.task) {
            Some(e) => e.delta,
            None => {
                book.tasks.insert(task.task.clone(), self.params.fresh());
                self.params.init
            }
        };
        Ok(())
    }

    fn factor(&self) -> f32 {
        self.current
    }

    fn on_episode_end(&mut self, success: bool) -> Result<()> {
        let mut book = self.book.lock();
        // `get_mut` first: `entry` would need an owned key, an allocation per episode.
        if !book.tasks.contains_key(&self.task) {
            book.tasks.insert(self.task.clone(), self.params.fresh());
        }
        if let Some(entry) = book.tasks.get_mut(&self.task) {
            self.params.update(entry, success);
            self.current = entry.delta;
        }
        match &self.book.path {
            Some(path) => book.save(path),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32) {
        assert!((a - b).abs() < 1e-6, "{a} != {b}");
    }

    #[test]
    fn update_over_success_then_failure_by_hand() {
        let p = DeltaParams::default();
        let mut e = p.fresh();
        assert_eq!((e.delta, e.s_hat), (0.8, 0.95));
        // success: s_hat = 0.9 * 0.95 + 0.1 = 0.955; delta = 0.8 - 0.05 * 0.005 / 0.95 = 0.79973684
        p.update(&mut e, true);
        close(e.s_hat, 0.955);
        close(e.delta, 0.799_736_84);
        // failure: s_hat = 0.9 * 0.955 = 0.8595; delta = 0.79973684 + 0.05 * 0.0905 / 0.95 = 0.8045
        p.update(&mut e, false);
        close(e.s_hat, 0.8595);
        close(e.delta, 0.8045);
        assert_eq!(e.episodes, 2);
    }

    #[test]
    fn both_clip_bounds() {
        // eta = 1: failure from s_hat = 0.95 -> 0.855, delta = 0.8 + 0.095 / 0.95 = 0.9;
        // failure again -> s_hat = 0.7695, delta = 0.9 + 0.1805 / 0.95 = 1.09 -> clipped to 1.0.
        let p = DeltaParams { eta: 1.0, ..DeltaParams::default() };
        let mut e = p.fresh();
        p.update(&mut e, false);
        close(e.delta, 0.9);
        p.update(&mut e, false);
        assert_eq!(e.delta, 1.0);
        // s* = 0.5, eta = 5: success -> s_hat = 0.55, delta = 0.8 - 5 * 0.05 / 0.5 = 0.3 -> clipped to 0.4.
        let p = DeltaParams { eta: 5.0, target: 0.5, ..DeltaParams::default() };
        let mut e = p.fresh();
        p.update(&mut e, true);
        close(e.s_hat, 0.55);
        assert_eq!(e.delta, 0.4);
    }

    #[test]
    fn validate_names_the_field() {
        assert!(DeltaParams::default().validate("tempo.delta").is_ok());
        let err = DeltaParams { min: 0.9, ..DeltaParams::default() }.validate("tempo.delta").unwrap_err();
        assert!(err.to_string().contains("tempo.delta.init"), "{err}");
        let err = DeltaParams { target: 0.0, ..DeltaParams::default() }.validate("tempo.delta").unwrap_err();
        assert!(err.to_string().contains("tempo.delta.target"), "{err}");
    }

    /// A scratch folder (removed when the guard drops) and the book's path in it.
    fn scratch() -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("delta.json");
        (dir, path)
    }

    #[test]
    fn persisted_per_task_and_reloaded() {
        let (_dir, path) = scratch();
        let task = TaskInfo::new("reach", "", "clean", 50.0);
        let mut c = DeltaCalibrator::new(DeltaParams::default(), SharedDeltaBook::open(&path).unwrap());
        c.on_episode_start(&task).unwrap();
        assert_eq!(c.factor(), 0.8);
        c.on_episode_end(false).unwrap();
        let after = c.factor();
        assert!(after > 0.8);
        let book = DeltaBook::load(&path).unwrap();
        assert_eq!(book.tasks["reach"].delta, after);
        // A new run starts from the persisted value.
        let mut c2 = DeltaCalibrator::new(DeltaParams::default(), SharedDeltaBook::open(&path).unwrap());
        c2.on_episode_start(&task).unwrap();
        assert_eq!(c2.factor(), after);
        c2.on_episode_start(&TaskInfo::new("other", "", "clean", 50.0)).unwrap();
        assert_eq!(c2.factor(), 0.8);
    }

    #[test]
    fn corrupt_file_is_reported_and_kept() {
        let (_dir, path) = scratch();
        std::fs::write(&path, "{\"tasks\": {\"reach\": {\"delta\": ").unwrap();
        let err = SharedDeltaBook::open(&path).unwrap_err();
        assert!(matches!(err, Error::CalibrationFile { .. }));
        assert!(err.to_string().contains("left as it is"), "{err}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "{\"tasks\": {\"reach\": {\"delta\": ");
        std::fs::write(&path, r#"{"tasks": {"reach": {"delta": -1, "s_hat": 0.5, "episodes": 1}}}"#).unwrap();
        assert!(SharedDeltaBook::open(&path).is_err());
        // A folder where the file should be is unreadable, not "missing".
        let dir_path = path.with_file_name("as-dir");
        std::fs::create_dir_all(&dir_path).unwrap();
        assert!(matches!(SharedDeltaBook::open(&dir_path), Err(Error::CalibrationFile { .. })));
    }

    #[test]
    fn a_failed_save_keeps_the_old_file() {
        let (_dir, path) = scratch();
        let book = SharedDeltaBook::open(&path).unwrap();
        let mut c = DeltaCalibrator::new(DeltaParams::default(), book.clone());
        let task = TaskInfo::new("reach", "", "clean", 50.0);
        c.on_episode_start(&task).unwrap();
        c.on_episode_end(true).unwrap();
        let before = std::fs::read_to_string(&path).unwrap();
        // Make the temp-file route impossible: replace the folder's write target by a directory.
        let blocker = path.with_file_name(format!("delta.json.{}.tmp.json", std::process::id()));
        std::fs::create_dir_all(&blocker).unwrap();
        c.on_episode_start(&task).unwrap();
        assert!(c.on_episode_end(false).is_err());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), before);
    }

    #[test]
    fn replaying_outcomes_gives_the_book_the_calibrator_folds() {
        let (_dir, path) = scratch();
        let params = DeltaParams::default();
        let book = SharedDeltaBook::open(&path).unwrap();
        let mut c = DeltaCalibrator::new(params, book.clone());
        let outcomes = [("reach", true), ("push", false), ("reach", false), ("reach", true)];
        for (task, success) in outcomes {
            c.on_episode_start(&TaskInfo::new(task, "", "clean", 50.0)).unwrap();
            c.on_episode_end(success).unwrap();
        }
        let replayed = DeltaBook::replay(&params, outcomes);
        assert_eq!(replayed, book.snapshot());
        assert_eq!(replayed, DeltaBook::load(&path).unwrap());
        assert_eq!(replayed.tasks["reach"].episodes, 3);
        assert_eq!(DeltaBook::replay(&params, []), DeltaBook::default());
    }
}
