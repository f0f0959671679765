//! Environments: TempoBench tasks run by Rust (`TempoBench`, wrapped for gymnasium by
//! `tempowam.gym`), and any Python object with gymnasium's `reset(seed=...)` / `step(action)` as an
//! [`Environment`] (`PyEnvironment`, configured through `Environment(env, ...)`).

use std::borrow::Cow;
use std::collections::BTreeSet;
use std::sync::Mutex;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use tempo_core::{EnvSpec, Environment as CoreEnv, Error, Observation, Result, Stage, StepOutcome, TaskInfo};

use crate::convert::{f32_array, f32_ndarray, u8_image};
use crate::error::{IntoPy, from_python};
use crate::model::{image, lock};

/// A TempoBench task (`tasks()` lists them) in a setting (`clean` or `randomized`), simulated by
/// MuJoCo in Rust. `reset` and `step` follow gymnasium's API (the GIL is released during physics);
/// `gymnasium.make("tempowam/<task>-v0", setting=...)` wraps one, and an `Executor` given either
/// drives it directly, without Python in the loop.
#[cfg(feature = "mujoco")]
#[pyclass(module = "tempowam", frozen)]
pub struct TempoBench {
    pub(crate) env: Mutex<tempo_adapters::suite::BenchEnv>,
    spec: EnvSpec,
    long: bool,
}

#[cfg(feature = "mujoco")]
#[pymethods]
impl TempoBench {
    #[new]
    #[pyo3(signature = (task, setting="clean"))]
    fn new(py: Python<'_>, task: &str, setting: &str) -> PyResult<Self> {
        use tempo_adapters::suite::{BenchEnv, Setting, find};
        let long = find(task).py()?.long;
        let env = py.detach(|| Setting::named(setting).and_then(|s| BenchEnv::new(task, s))).py()?;
        let spec = env.spec().clone();
        Ok(TempoBench { env: Mutex::new(env), spec, long })
    }

    /// Every task id of the suite, short tasks first.
    #[staticmethod]
    fn tasks() -> Vec<&'static str> {
        tempo_adapters::suite::all().iter().map(|t| t.id).collect()
    }

    /// The task id.
    #[getter]
    fn task(&self) -> &str {
        &self.spec.task.task
    }

    /// The task's instruction.
    #[getter]
    fn instruction(&self) -> &str {
        &self.spec.task.instruction
    }

    /// The setting's name.
    #[getter]
    fn setting(&self) -> &str {
        &self.spec.task.setting
    }

    /// The mean demonstration length `T_bar` in env steps.
    #[getter]
    fn t_bar(&self) -> f32 {
        self.spec.task.t_bar
    }

    /// The episode step limit (an episode that reaches it is truncated).
    #[getter]
    fn max_steps(&self) -> usize {
        self.spec.max_steps
    }

    /// Values per observation state.
    #[getter]
    fn state_dim(&self) -> usize {
        self.spec.state_dim
    }

    /// Values per action (`dx, dy, dz, dyaw, gripper`, each clipped to [-1, 1]).
    #[getter]
    fn action_dim(&self) -> usize {
        self.spec.action_dim
    }

    /// Whether the task is a long, multi-stage one.
    #[getter]
    fn long(&self) -> bool {
        self.long
    }

    /// Starts the episode seeded `seed`: `(state, info)`.
    fn reset<'py>(&self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyTuple>> {
        let (state, stage, success) = py
            .detach(|| {
                let mut env = lock(&self.env);
                env.reset(seed).map(|()| (env.observation().state.clone(), env.stage(), env.success()))
            })
            .py()?;
        let info = self.info(py, &stage, success, 0)?;
        PyTuple::new(py, [f32_ndarray(py, &state, &[state.len()])?, info.into_any()])
    }

    /// Applies one action (float32 [5]): `(state, reward, terminated, truncated, info)`; `info`
    /// holds `stage`, `hard`, `success`, `step`, `task`, `setting`, `instruction`, `t_bar` and
    /// `max_steps`.
    fn step<'py>(&self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        let (action, _) = f32_array(action)?;
        let (state, step, o) = py
            .detach(|| {
                let mut env = lock(&self.env);
                env.step(&action).map(|o| (env.observation().state.clone(), env.observation().step, o))
            })
            .py()?;
        let info = self.info(py, &o.stage, o.success, step)?;
        let truncated = !o.done && step >= self.spec.max_steps;
        (f32_ndarray(py, &state, &[state.len()])?, o.reward, o.done, truncated, info).into_pyobject(py)
    }

    /// The scripted expert's action for the current state (float32 [5]).
    fn expert_action<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let a = py.detach(|| lock(&self.env).expert_action());
        f32_ndarray(py, &a, &[a.len()])
    }

    fn __repr__(&self) -> String {
        format!("TempoBench({:?}, setting={:?})", self.spec.task.task, self.spec.task.setting)
    }
}

#[cfg(feature = "mujoco")]
impl TempoBench {
    fn info<'py>(
        &self,
        py: Python<'py>,
        stage: &Stage,
        success: bool,
        step: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let t = &self.spec.task;
        d.set_item("stage", stage.name.as_ref())?;
        d.set_item("hard", stage.hard)?;
        d.set_item("success", success)?;
        d.set_item("step", step)?;
        d.set_item("task", &t.task)?;
        d.set_item("setting", &t.setting)?;
        d.set_item("instruction", &t.instruction)?;
        d.set_item("t_bar", t.t_bar)?;
        d.set_item("max_steps", self.spec.max_steps)?;
        Ok(d)
    }
}

/// What a Python environment does not say through its `info` dicts or its spaces.
#[derive(Clone, Default)]
pub struct EnvOptions {
    task: Option<String>,
    t_bar: Option<f32>,
    instruction: Option<String>,
    setting: Option<String>,
    max_steps: Option<usize>,
    action_dim: Option<usize>,
    hard_stages: BTreeSet<String>,
}

/// A Python environment with gymnasium's API for an `Executor`, and what it leaves unsaid: the
/// task id (`task`, else `info["task"]`, else `env.spec.id`, else the class name), `t_bar` (else
/// `info["t_bar"]`), `instruction`, `setting`, `max_steps` (else `info["max_steps"]`, else
/// `env.spec.max_episode_steps`), `action_dim` (else `env.action_space.shape[0]`) and the stages
/// that are hard (`info["stage"]` names the stage; `info["hard"]`, else membership in
/// `hard_stages`, says whether it is hard). Success is `info["success"]` (or `info["is_success"]`);
/// `terminated` without success is a failure; `truncated` at `max_steps` is the step limit, and
/// earlier it ends the episode as a failure.
/// An observation is a state array, or a dict with `state` and optionally `image` (uint8 [H, W, C]).
/// A plain Python environment given to `Executor.run_episode` is used with no options.
#[pyclass(module = "tempowam", frozen)]
pub struct Environment {
    env: Py<PyAny>,
    options: EnvOptions,
}

#[pymethods]
impl Environment {
    #[new]
    #[pyo3(signature = (env, *, task=None, t_bar=None, instruction=None, setting=None, max_steps=None, action_dim=None, hard_stages=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        env: Py<PyAny>,
        task: Option<String>,
        t_bar: Option<f32>,
        instruction: Option<String>,
        setting: Option<String>,
        max_steps: Option<usize>,
        action_dim: Option<usize>,
        hard_stages: Option<BTreeSet<String>>,
    ) -> Self {
        let hard_stages = hard_stages.unwrap_or_default();
        Environment {
            env,
            options: EnvOptions { task, t_bar, instruction, setting, max_steps, action_dim, hard_stages },
        }
    }

    /// The wrapped Python environment.
    #[getter]
    fn env(&self, py: Python<'_>) -> Py<PyAny> {
        self.env.clone_ref(py)
    }
}

impl Environment {
    /// The [`Environment`] adapter of this object.
    pub fn adapter(&self, py: Python<'_>) -> PyEnvironment {
        PyEnvironment::new(self.env.clone_ref(py), self.options.clone())
    }
}

/// A Python environment as a [`CoreEnv`]; see [`Environment`] for what it reads where.
pub struct PyEnvironment {
    env: Py<PyAny>,
    options: EnvOptions,
    spec: EnvSpec,
    obs: Observation,
}

impl PyEnvironment {
    /// Wraps `env`; its spec is known after the first `reset`.
    pub fn new(env: Py<PyAny>, options: EnvOptions) -> Self {
        let spec = EnvSpec::new(TaskInfo::new("", "", "", f32::NAN), 0, 0, 0);
        PyEnvironment { env, options, spec, obs: Observation::new(Vec::new(), "", "") }
    }

    /// Reads `obs` (a state array or a dict with `state` and `image`) into the observation.
    fn read_obs(&mut self, obs: &Bound<'_, PyAny>) -> PyResult<()> {
        let (state, image_obj) = match obs.cast::<PyDict>() {
            Ok(d) => {
                let state = d.get_item("state")?.ok_or_else(|| {
                    pyo3::exceptions::PyKeyError::new_err(
                        "a dict observation needs a `state` entry (float32 [S])",
                    )
                })?;
                (state, d.get_item("image")?.filter(|v| !v.is_none()))
            }
            Err(_) => (obs.clone(), None),
        };
        self.obs.state = f32_array(&state)?.0;
        self.obs.image = image_obj.map(|img| image(u8_image(&img)?)).transpose()?;
        Ok(())
    }

    fn python(&self, py: Python<'_>, call: &str, e: PyErr) -> Error {
        let task = &self.spec.task.task;
        from_python(py, &format!("environment `{task}`: {call}"), e)
    }

    /// Fills the spec from the reset's `info` and the options.
    fn read_spec(
        &mut self,
        env: &Bound<'_, PyAny>,
        info: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Result<()>> {
        let o = &self.options;
        let item = |key: &str| -> PyResult<Option<Bound<'_, PyAny>>> {
            Ok(match info {
                Some(d) => d.get_item(key)?.filter(|v| !v.is_none()),
                None => None,
            })
        };
        let gym_spec = env.getattr("spec").ok().filter(|s| !s.is_none());
        let task = match (&o.task, item("task")?) {
            (Some(t), _) => t.clone(),
            (None, Some(t)) => t.extract()?,
            (None, None) => match gym_spec.as_ref().map(|s| s.getattr("id")).transpose().ok().flatten() {
                Some(id) => id.extract()?,
                None => env.get_type().name()?.extract()?,
            },
        };
        let text = |given: &Option<String>, key: &str| -> PyResult<String> {
            Ok(match (given, item(key)?) {
                (Some(v), _) => v.clone(),
                (None, Some(v)) => v.extract()?,
                (None, None) => String::new(),
            })
        };
        let instruction = text(&o.instruction, "instruction")?;
        let setting = text(&o.setting, "setting")?;
        let t_bar = match (o.t_bar, item("t_bar")?) {
            (Some(t), _) => Some(t),
            (None, Some(t)) => Some(t.extract()?),
            (None, None) => None,
        };
        let Some(t_bar) = t_bar else {
            return Ok(Err(Error::config(
                "t_bar",
                format!(
                    "of environment `{task}` is neither in its reset info nor given: pass tempowam.Environment(env, t_bar=...), the mean demonstration length in env steps"
                ),
            )));
        };
        let max_steps = match (o.max_steps, item("max_steps")?) {
            (Some(m), _) => Some(m),
            (None, Some(m)) => Some(m.extract()?),
            (None, None) => match &gym_spec {
                Some(s) => s.getattr("max_episode_steps")?.extract::<Option<usize>>()?,
                None => None,
            },
        };
        let Some(max_steps) = max_steps else {
            return Ok(Err(Error::config(
                "max_steps",
                format!(
                    "of environment `{task}` is neither in its reset info nor its gymnasium spec: pass tempowam.Environment(env, max_steps=...)"
                ),
            )));
        };
        let action_dim = match o.action_dim {
            Some(d) => Some(d),
            None => match env.getattr("action_space").ok() {
                Some(space) => space
                    .getattr("shape")
                    .ok()
                    .and_then(|s| s.extract::<Vec<usize>>().ok())
                    .and_then(|s| s.first().copied()),
                None => None,
            },
        };
        let Some(action_dim) = action_dim else {
            return Ok(Err(Error::config(
                "action_dim",
                format!(
                    "of environment `{task}` is unknown (it has no action_space with a shape): pass tempowam.Environment(env, action_dim=...)"
                ),
            )));
        };
        self.obs.task.clone_from(&task);
        self.obs.instruction.clone_from(&instruction);
        self.spec = EnvSpec::new(
            TaskInfo::new(task, instruction, setting, t_bar),
            self.obs.state.len(),
            action_dim,
            max_steps,
        );
        Ok(Ok(()))
    }

    fn stage(&self, info: Option<&Bound<'_, PyDict>>) -> PyResult<(Stage, bool)> {
        let Some(d) = info else { return Ok((Stage::easy("none"), false)) };
        let name: String = match d.get_item("stage")?.filter(|v| !v.is_none()) {
            Some(s) => s.extract()?,
            None => "none".into(),
        };
        let hard = match d.get_item("hard")?.filter(|v| !v.is_none()) {
            Some(h) => h.extract()?,
            None => self.options.hard_stages.contains(&name),
        };
        let success = match d.get_item("success")?.or(d.get_item("is_success")?).filter(|v| !v.is_none()) {
            Some(s) => s.is_truthy()?,
            None => false,
        };
        Ok((Stage { name: Cow::Owned(name), hard }, success))
    }
}

impl CoreEnv for PyEnvironment {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<()> {
        Python::attach(|py| {
            let env = self.env.clone_ref(py).into_bound(py);
            let kw = PyDict::new(py);
            let result = kw.set_item("seed", seed).and_then(|()| env.call_method("reset", (), Some(&kw)));
            let result = result.map_err(|e| self.python(py, "reset", e))?;
            let parsed = (|| -> PyResult<Result<()>> {
                let (obs, info) = match result.cast::<PyTuple>() {
                    Ok(t) if t.len() == 2 => (t.get_item(0)?, Some(t.get_item(1)?)),
                    _ => (result.clone(), None),
                };
                self.read_obs(&obs)?;
                let info = info.as_ref().and_then(|i| i.cast::<PyDict>().ok());
                self.read_spec(&env, info)
            })();
            self.obs.step = 0;
            parsed.map_err(|e| self.python(py, "reading what reset returned", e))?
        })
    }

    fn observation(&self) -> &Observation {
        &self.obs
    }

    fn step(&mut self, action: &[f32]) -> Result<StepOutcome> {
        Python::attach(|py| {
            let array = f32_ndarray(py, action, &[action.len()]).map_err(|e| self.python(py, "step", e))?;
            let result =
                self.env.bind(py).call_method1("step", (array,)).map_err(|e| self.python(py, "step", e))?;
            let parsed = (|| -> PyResult<StepOutcome> {
                let t = result.cast::<PyTuple>()?;
                let (obs, reward, terminated, truncated, info) =
                    (t.get_item(0)?, t.get_item(1)?, t.get_item(2)?, t.get_item(3)?, t.get_item(4)?);
                self.read_obs(&obs)?;
                let (stage, success) = self.stage(info.cast::<PyDict>().ok())?;
                // Truncation at the step limit is the executor's own stop (`step_limit`), as on a
                // native environment; an environment that truncates earlier ends the episode.
                let early = self.obs.step + 1 < self.spec.max_steps;
                let done = terminated.is_truthy()? || (truncated.is_truthy()? && early);
                Ok(StepOutcome { reward: reward.extract()?, done, success, stage })
            })();
            let outcome = parsed.map_err(|e| {
                self.python(
                    py,
                    "reading what step returned (gymnasium's (obs, reward, terminated, truncated, info))",
                    e,
                )
            })?;
            if self.obs.state.len() != self.spec.state_dim {
                return Err(Error::Shape {
                    what: format!("state of environment `{}` after a step", self.spec.task.task),
                    expected: self.spec.state_dim,
                    got: self.obs.state.len(),
                    hint: "an environment's state keeps the length it had at reset",
                });
            }
            self.obs.step += 1;
            Ok(outcome)
        })
    }
}
