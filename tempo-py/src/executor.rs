//! The executor: a model under a scheme, episode by episode, on a TempoBench task (driven by Rust,
//! also when it comes wrapped by gymnasium) or on a Python environment. The GIL is released while
//! the episode runs; Python models and environments take it back for their own calls.

use std::sync::Mutex;

use pyo3::exceptions::PyImportError;
use pyo3::prelude::*;
use tempo_core::{BoxModel, BoxScheme, ExecutionScheme, Executor as CoreExecutor, WorldActionModel};

use crate::env::{EnvOptions, Environment, PyEnvironment};
use crate::error::IntoPy;
use crate::model::{executor_model, lock};
use crate::report::EpisodeReport;
use crate::scheme::{Config, Scheme};

/// Runs episodes of `model` (a `Model`, or any Python object with `infer(obs)` and a `spec`) under
/// `scheme`. `max_steps` overrides the environment's step limit (default: the config's
/// `[executor] max_steps`, else the environment's); with `stop_on_model_error` a failed model call
/// ends the episode (`stop == "model_error"`, `error` says why) instead of raising.
#[pyclass(module = "tempowam", frozen)]
pub struct Executor {
    exec: Mutex<CoreExecutor<BoxModel, BoxScheme>>,
}

/// Where an episode runs.
enum Target {
    #[cfg(feature = "mujoco")]
    Native(Py<crate::env::TempoBench>),
    Python(Box<PyEnvironment>),
}

#[pymethods]
impl Executor {
    #[new]
    #[pyo3(signature = (model, scheme, *, max_steps=None, stop_on_model_error=false, config=None))]
    fn new(
        model: &Bound<'_, PyAny>,
        scheme: &Scheme,
        max_steps: Option<usize>,
        stop_on_model_error: bool,
        config: Option<&Config>,
    ) -> PyResult<Self> {
        let model = executor_model(model)?;
        let scheme = scheme.build(model.spec()).py()?;
        let mut builder =
            CoreExecutor::builder(model).scheme(scheme).stop_on_model_error(stop_on_model_error);
        if let Some(m) = max_steps.or(config.and_then(|c| c.cfg.executor.max_steps)) {
            builder = builder.max_steps(m);
        }
        Ok(Executor { exec: Mutex::new(builder.build().py()?) })
    }

    /// Runs one episode of `env` seeded `seed`. `env` is a `TempoBench`, a gymnasium
    /// `tempowam/<task>-v0` environment (run natively when only gymnasium's passive wrappers are
    /// around it), an `Environment`, or any object with gymnasium's `reset(seed=...)` / `step(action)`.
    fn run_episode(&self, py: Python<'_>, env: &Bound<'_, PyAny>, seed: u64) -> PyResult<EpisodeReport> {
        let target = target(env)?;
        self.run(py, target, seed)
    }

    /// Runs one episode per seed, in order, on the same environment (TempoWAM's `delta'` carries
    /// from one to the next).
    fn run_episodes(
        &self,
        py: Python<'_>,
        env: &Bound<'_, PyAny>,
        seeds: Vec<u64>,
    ) -> PyResult<Vec<EpisodeReport>> {
        seeds.into_iter().map(|seed| self.run(py, target(env)?, seed)).collect()
    }

    /// The model's name.
    #[getter]
    fn model(&self, py: Python<'_>) -> String {
        py.detach(|| lock(&self.exec).model().spec().name.clone())
    }

    /// The scheme's name in reports (`fixed-24`, `tempowam`, ...).
    #[getter]
    fn scheme(&self, py: Python<'_>) -> String {
        py.detach(|| lock(&self.exec).scheme().name().to_owned())
    }
}

impl Executor {
    fn run(&self, py: Python<'_>, target: Target, seed: u64) -> PyResult<EpisodeReport> {
        let report = match target {
            #[cfg(feature = "mujoco")]
            Target::Native(bench) => {
                let bench = bench.get();
                py.detach(|| lock(&self.exec).run_episode(&mut *lock(&bench.env), seed))
            }
            Target::Python(mut env) => py.detach(|| lock(&self.exec).run_episode(&mut *env, seed)),
        };
        Ok(EpisodeReport { report: report.py()? })
    }
}

/// What `env` runs on.
fn target(env: &Bound<'_, PyAny>) -> PyResult<Target> {
    let py = env.py();
    #[cfg(feature = "mujoco")]
    {
        if let Ok(bench) = env.cast::<crate::env::TempoBench>() {
            return Ok(Target::Native(bench.clone().unbind()));
        }
        if let Some(bench) = native_of(env)? {
            return Ok(Target::Native(bench.unbind()));
        }
    }
    let adapter = match env.cast::<Environment>() {
        Ok(e) => e.get().adapter(py),
        Err(_) => PyEnvironment::new(env.clone().unbind(), EnvOptions::default()),
    };
    Ok(Target::Python(Box::new(adapter)))
}

/// The `TempoBench` inside a gymnasium environment made by `tempowam.gym`, when nothing but
/// gymnasium's passive wrappers stand between (`tempowam.gym.native_of`).
#[cfg(feature = "mujoco")]
fn native_of<'py>(env: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, crate::env::TempoBench>>> {
    let py = env.py();
    let gym = match py.import("tempowam.gym") {
        Ok(m) => m,
        Err(e) if e.is_instance_of::<PyImportError>(py) => return Ok(None),
        Err(e) => return Err(e),
    };
    let native = gym.getattr("native_of")?.call1((env,))?;
    Ok(native.cast_into::<crate::env::TempoBench>().ok())
}
