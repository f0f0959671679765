//! The TOML `Config`, the progress monitor (`RpmMonitor`) and the execution schemes built from them
//! or from keyword arguments: `fixed`, `tempowam`, `aac`, `auto_horizon`.
//!
//! A `Scheme` is a recipe: each `Executor` built from it gets its own scheme, sized for its model
//! (a calibration file is checked against the model's horizon and `n_p` then). The monitor and the
//! cross-episode `delta'` book are shared by every executor of one `Scheme`.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use pyo3::prelude::*;
use pyo3::types::PyDict;
use tempo_adapters::monitor::RpmMonitor as CoreRpm;
use tempo_backends::{Calibration, FeatureSource, MonitorCard, Runtime, RuntimeOptions};
use tempo_core::{
    AacParams, AacScheme, AutoHorizonParams, AutoHorizonScheme, BoxScheme, Config as CoreConfig, Error,
    FixedConfig, KappaTable, ModelSpec, MonitorQuery, ProgressMonitor, Result, SharedDeltaBook, TempoConfig,
};

use crate::convert::{to_py, with_overrides};
use crate::error::IntoPy;
use crate::model::lock;

/// The scheme constants of `tempo_core::Config` (the `[executor]`, `[fixed]`, `[tempo]`, `[aac]`
/// and `[auto_horizon]` tables; docs/CONFIG.md). `Config()` holds the paper's defaults.
#[pyclass(module = "tempowam", frozen, from_py_object)]
#[derive(Clone)]
pub struct Config {
    pub(crate) cfg: CoreConfig,
}

#[pymethods]
impl Config {
    /// Parses and validates TOML `text` (unknown keys are errors); `Config()` is the defaults.
    #[new]
    #[pyo3(signature = (text=""))]
    fn new(text: &str) -> PyResult<Self> {
        Self::from_toml(text, "<string>")
    }

    /// Parses and validates TOML `text`; `origin` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (text, origin="<string>"))]
    fn from_toml(text: &str, origin: &str) -> PyResult<Self> {
        Ok(Config { cfg: CoreConfig::from_toml(text, origin).py()? })
    }

    /// Reads and validates the TOML file at `path`.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Config { cfg: CoreConfig::load(&path).py()? })
    }

    /// The resolved configuration as TOML.
    fn to_toml(&self) -> String {
        self.cfg.to_toml()
    }

    /// The resolved configuration as nested dicts.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.cfg, "config")
    }

    /// The `[executor] max_steps` override of the environment's step limit, if set.
    #[getter]
    fn max_steps(&self) -> Option<usize> {
        self.cfg.executor.max_steps
    }

    fn __repr__(&self) -> String {
        format!("Config({:?})", self.cfg.to_toml())
    }
}

/// The trained recurrent progress monitor in folder `dir` (its `monitor.json`) on `runtime`, with
/// the feature source its card names (`source="own"` runs the encoder of the model it was trained
/// with, so it works beside any backbone, a Python one included; `"shared"` reads the backbone's
/// features). Executors made from schemes over one monitor share it, and its recurrent state: run
/// them one at a time, and open another `RpmMonitor` for an executor that runs in another thread.
#[pyclass(module = "tempowam", frozen)]
pub struct RpmMonitor {
    monitor: Arc<Mutex<CoreRpm>>,
    card: MonitorCard,
    own_encoding: bool,
}

#[pymethods]
impl RpmMonitor {
    #[new]
    #[pyo3(signature = (dir, runtime="ort", source=None, threads=1, precision=None))]
    fn new(
        py: Python<'_>,
        dir: PathBuf,
        runtime: &str,
        source: Option<&str>,
        threads: usize,
        precision: Option<&str>,
    ) -> PyResult<Self> {
        let runtime: Runtime = runtime.parse().py()?;
        let precision: Option<tempo_backends::Precision> = precision.map(str::parse).transpose().py()?;
        let source = match source {
            None => None,
            Some("own") => Some(FeatureSource::Own),
            Some("shared") => Some(FeatureSource::Shared),
            Some(other) => {
                return Err(Error::config(
                    "source",
                    format!("is {other:?}: pick \"own\" or \"shared\" (or None for the card's)"),
                ))
                .py();
            }
        };
        let opts = RuntimeOptions { threads };
        let monitor = py.detach(|| CoreRpm::open_at(&dir, runtime, opts, source, precision)).py()?;
        let (card, own_encoding) = (monitor.card().clone(), monitor.own_encoding());
        Ok(RpmMonitor { monitor: Arc::new(Mutex::new(monitor)), card, own_encoding })
    }

    /// The monitor's name (from its card).
    #[getter]
    fn name(&self) -> &str {
        &self.card.name
    }

    /// Its folder.
    #[getter]
    fn dir(&self) -> PathBuf {
        self.card.dir().to_path_buf()
    }

    /// Whether it runs its own encoder on each observation (`source="own"`).
    #[getter]
    fn own_encoding(&self) -> bool {
        self.own_encoding
    }

    fn __repr__(&self) -> String {
        format!("RpmMonitor({:?}, name={:?})", self.card.dir().display(), self.card.name)
    }
}

/// The monitor of an `RpmMonitor`, shared with the executors built from it (the executor resets
/// it at every episode start).
struct SharedMonitor(Arc<Mutex<CoreRpm>>);

impl ProgressMonitor for SharedMonitor {
    fn reset(&mut self) {
        lock(&self.0).reset()
    }
    fn estimate(&mut self, q: &MonitorQuery<'_>) -> Result<f32> {
        lock(&self.0).estimate(q)
    }
}

/// What a `Scheme` builds.
enum Recipe {
    /// `None`: the model's execution horizon.
    Fixed(Option<FixedConfig>),
    Tempo {
        cfg: TempoConfig,
        monitor: Arc<Mutex<CoreRpm>>,
        calibration: Option<(PathBuf, Calibration)>,
        book: SharedDeltaBook,
    },
    Aac(AacParams),
    AutoHorizon(AutoHorizonParams),
}

/// An execution scheme: how much of each chunk runs before the next model call. Made by
/// `fixed`, `tempowam`, `aac` or `auto_horizon`; pass it to an `Executor`.
#[pyclass(module = "tempowam", frozen)]
pub struct Scheme {
    recipe: Recipe,
}

impl Scheme {
    /// The scheme for a model of `spec`.
    pub fn build(&self, spec: &ModelSpec) -> Result<BoxScheme> {
        Ok(match &self.recipe {
            Recipe::Fixed(Some(cfg)) => Box::new(cfg.build()?),
            Recipe::Fixed(None) => Box::new(FixedConfig { k: spec.default_execution }.build()?),
            Recipe::Aac(p) => Box::new(AacScheme::new(p.clone())),
            Recipe::AutoHorizon(p) => Box::new(AutoHorizonScheme::new(*p)),
            Recipe::Tempo { cfg, monitor, calibration, book } => {
                let kappa = match calibration {
                    Some((path, cal)) => {
                        cal.check_deployment(path, spec.horizon, cfg.n_p)?;
                        cal.kappa_table()?
                    }
                    None => KappaTable::default(),
                };
                Box::new(cfg.build(SharedMonitor(monitor.clone()), kappa, book.clone())?)
            }
        })
    }
}

#[pymethods]
impl Scheme {
    /// `fixed`, `tempowam`, `aac` or `auto_horizon`.
    #[getter]
    fn kind(&self) -> &'static str {
        match self.recipe {
            Recipe::Fixed(_) => "fixed",
            Recipe::Tempo { .. } => "tempowam",
            Recipe::Aac(_) => "aac",
            Recipe::AutoHorizon(_) => "auto_horizon",
        }
    }

    /// The scheme's constants (its config table) as a dict.
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        match &self.recipe {
            Recipe::Fixed(Some(c)) => to_py(py, c, "fixed"),
            Recipe::Fixed(None) => {
                let d = PyDict::new(py);
                d.set_item("k", py.None())?;
                Ok(d.into_any())
            }
            Recipe::Tempo { cfg, .. } => to_py(py, cfg, "tempo"),
            Recipe::Aac(p) => to_py(py, p, "aac"),
            Recipe::AutoHorizon(p) => to_py(py, p, "auto_horizon"),
        }
    }

    /// TempoWAM's cross-episode `delta'` per task id so far (`{task: {"delta", "s_hat",
    /// "episodes"}}`); empty for the other schemes.
    fn delta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let book = match &self.recipe {
            Recipe::Tempo { book, .. } => book.snapshot(),
            _ => Default::default(),
        };
        to_py(py, &book.tasks, "delta")
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!("Scheme({}, {})", self.kind(), self.params(py)?.repr()?))
    }
}

fn config_or_default(config: Option<&Config>) -> CoreConfig {
    config.map(|c| c.cfg.clone()).unwrap_or_default()
}

/// Fixed-k: run `k` actions of every chunk, then call the model again. Without `k`, the config's
/// `[fixed] k` when a config is given, else the model's own execution horizon (its native scheme;
/// `params()` shows `k` as None).
#[pyfunction]
#[pyo3(signature = (k=None, *, config=None))]
pub fn fixed(k: Option<usize>, config: Option<&Config>) -> PyResult<Scheme> {
    let cfg = match (k, config) {
        (Some(k), _) => Some(FixedConfig { k }),
        (None, Some(c)) => Some(c.cfg.fixed.clone()),
        (None, None) => None,
    };
    if let Some(c) = &cfg {
        c.validate().py()?;
    }
    Ok(Scheme { recipe: Recipe::Fixed(cfg) })
}

/// TempoWAM: run `n_p` actions, then let `monitor` (an `RpmMonitor`) decide every further slice.
/// `calibration` is the monitor's calibration file (`kappa_task` per task; checked against the
/// monitor now and against the model's horizon and `n_p` when an executor is built); `delta_book`
/// a JSON file that keeps `delta'` across runs (in memory when None). Keyword arguments override
/// the config's `[tempo]` table: `n_p`, `threshold`, `rho_floor`, `rate_span`, `ema_lambda`,
/// `kappa_floor`, `on_monitor_error`, `delta={...}`.
#[pyfunction]
#[pyo3(signature = (monitor, calibration=None, *, config=None, delta_book=None, **overrides))]
pub fn tempowam(
    monitor: &RpmMonitor,
    calibration: Option<PathBuf>,
    config: Option<&Config>,
    delta_book: Option<PathBuf>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<Scheme> {
    let cfg = with_overrides(&config_or_default(config).tempo, "tempo", overrides)?;
    cfg.validate().py()?;
    let calibration = match calibration {
        Some(path) => {
            let cal = Calibration::load(&path, &monitor.card).py()?;
            Some((path, cal))
        }
        None => None,
    };
    let book = match delta_book {
        Some(path) => SharedDeltaBook::open(path).py()?,
        None => SharedDeltaBook::in_memory(),
    };
    Ok(Scheme { recipe: Recipe::Tempo { cfg, monitor: monitor.monitor.clone(), calibration, book } })
}

/// AAC: the execution length from the spread of several samples per call (the model must give
/// `samples` of them). Keyword arguments override the config's `[aac]` table.
#[pyfunction]
#[pyo3(signature = (*, config=None, **overrides))]
pub fn aac(config: Option<&Config>, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Scheme> {
    let params = with_overrides(&config_or_default(config).aac, "aac", overrides)?;
    params.validate("aac").py()?;
    Ok(Scheme { recipe: Recipe::Aac(params) })
}

/// Auto-Horizon: the execution length from the action self-attention map (the model must give
/// it). Keyword arguments override the config's `[auto_horizon]` table.
#[pyfunction]
#[pyo3(signature = (*, config=None, **overrides))]
pub fn auto_horizon(config: Option<&Config>, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Scheme> {
    let params = with_overrides(&config_or_default(config).auto_horizon, "auto_horizon", overrides)?;
    params.validate("auto_horizon").py()?;
    Ok(Scheme { recipe: Recipe::AutoHorizon(params) })
}
