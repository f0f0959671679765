//! Models: zoo models by folder and remote models by URL (`Model`), and any Python object with
//! `infer(obs)` and a `spec` as a [`WorldActionModel`] (`PyModel`).

use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use tempo_backends::{Runtime, RuntimeOptions};
use tempo_core::{
    ActionChunk, AttentionMap, BoxModel, ChunkOutput, Error, InferRequest, ModelSpec as CoreSpec, Result,
    TaskInfo, WorldActionModel,
};

use crate::convert::{f32_array, f32_ndarray, u8_image, u8_ndarray, with_overrides};
use crate::error::{IntoPy, from_python};

/// Locks `m`, also after a panic in another holder (the data stays usable: every holder leaves it
/// consistent between calls).
pub fn lock<T: ?Sized>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// What a model produces: `ModelSpec(name, action_dim, horizon, execution_horizon, max_samples=1,
/// attention=False, feature_dim=None)`. A Python model's `spec` is one of these or a dict with the
/// same keys.
#[pyclass(module = "tempowam", frozen, from_py_object)]
#[derive(Clone)]
pub struct ModelSpec {
    pub(crate) spec: CoreSpec,
}

#[pymethods]
impl ModelSpec {
    #[new]
    #[pyo3(signature = (name, action_dim, horizon, execution_horizon=None, max_samples=1, attention=false, feature_dim=None))]
    fn new(
        name: String,
        action_dim: usize,
        horizon: usize,
        execution_horizon: Option<usize>,
        max_samples: usize,
        attention: bool,
        feature_dim: Option<usize>,
    ) -> PyResult<Self> {
        let mut spec = CoreSpec::new(name, action_dim, horizon, execution_horizon.unwrap_or(horizon))
            .with_max_samples(max_samples);
        if attention {
            spec = spec.with_attention();
        }
        if let Some(dim) = feature_dim {
            spec = spec.with_feature_dim(dim);
        }
        spec.validate().py()?;
        Ok(ModelSpec { spec })
    }

    /// Name used in reports.
    #[getter]
    fn name(&self) -> &str {
        &self.spec.name
    }

    /// Values per action `D`.
    #[getter]
    fn action_dim(&self) -> usize {
        self.spec.action_dim
    }

    /// Actions per chunk `H`.
    #[getter]
    fn horizon(&self) -> usize {
        self.spec.horizon
    }

    /// The family's default execution horizon (fixed-k with this k is its native scheme).
    #[getter]
    fn execution_horizon(&self) -> usize {
        self.spec.default_execution
    }

    /// How many independent samples one call can return.
    #[getter]
    fn max_samples(&self) -> usize {
        self.spec.max_samples
    }

    /// Whether outputs carry the action self-attention map.
    #[getter]
    fn attention(&self) -> bool {
        self.spec.attention
    }

    /// Dimension of the observation features outputs carry, if any.
    #[getter]
    fn feature_dim(&self) -> Option<usize> {
        self.spec.feature_dim
    }

    fn __repr__(&self) -> String {
        let s = &self.spec;
        format!(
            "ModelSpec(name={:?}, action_dim={}, horizon={}, execution_horizon={}, max_samples={}, attention={}, feature_dim={:?})",
            s.name, s.action_dim, s.horizon, s.default_execution, s.max_samples, s.attention, s.feature_dim
        )
    }
}

impl ModelSpec {
    /// The spec of a Python model: its `spec` attribute, a `ModelSpec` or a dict.
    fn of_python(obj: &Bound<'_, PyAny>) -> PyResult<CoreSpec> {
        let missing = || {
            PyTypeError::new_err(
                "a Python model needs `infer(obs)` and a `spec`: a tempowam.ModelSpec or a dict with name, action_dim, horizon and execution_horizon",
            )
        };
        if !obj.hasattr("infer")? {
            return Err(missing());
        }
        let spec = obj.getattr("spec").map_err(|_| missing())?;
        if let Ok(s) = spec.extract::<ModelSpec>() {
            return Ok(s.spec);
        }
        let d = spec.cast::<PyDict>().map_err(|_| missing())?;
        let get = |key: &str| d.get_item(key);
        let required = |key: &str| -> PyResult<Bound<'_, PyAny>> {
            get(key)?.ok_or_else(|| PyTypeError::new_err(format!("the model's spec has no `{key}`")))
        };
        let opt =
            |key: &str| -> PyResult<Option<Bound<'_, PyAny>>> { Ok(get(key)?.filter(|v| !v.is_none())) };
        let s = ModelSpec::new(
            required("name")?.extract()?,
            required("action_dim")?.extract()?,
            required("horizon")?.extract()?,
            opt("execution_horizon")?.map(|v| v.extract()).transpose()?,
            opt("max_samples")?.map(|v| v.extract()).transpose()?.unwrap_or(1),
            opt("attention")?.map(|v| v.extract()).transpose()?.unwrap_or(false),
            opt("feature_dim")?.map(|v| v.extract()).transpose()?,
        )?;
        Ok(s.spec)
    }
}

/// A model shared by its Python object and the executors built from it.
#[derive(Clone)]
pub struct SharedModel {
    spec: CoreSpec,
    model: Arc<Mutex<BoxModel>>,
}

impl WorldActionModel for SharedModel {
    fn spec(&self) -> &CoreSpec {
        &self.spec
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        lock(&self.model).infer(req)
    }
    fn reset(&mut self) {
        lock(&self.model).reset()
    }
}

/// A model run by Rust: a zoo model (`Model.open`) or a remote one (`Model.remote`). Pass it to an
/// `Executor`, or call `infer` yourself.
#[pyclass(module = "tempowam", frozen)]
pub struct Model {
    pub(crate) shared: SharedModel,
}

#[pymethods]
impl Model {
    /// The zoo model in folder `dir` (its `card.json`) on `runtime` (`ort`, `burn`, `burn-ndarray`,
    /// `tch`, ... as compiled in) with `threads` intra-op threads.
    #[staticmethod]
    #[pyo3(signature = (dir, runtime="ort", threads=1))]
    fn open(py: Python<'_>, dir: PathBuf, runtime: &str, threads: usize) -> PyResult<Self> {
        let runtime: Runtime = runtime.parse().py()?;
        let model =
            py.detach(|| tempo_adapters::zoo::load(&dir, runtime, RuntimeOptions { threads })).py()?;
        Ok(Model::from_box(model))
    }

    /// A model served over the openpi websocket protocol at `url` (`ws://host:port` or `wss://`).
    /// Keyword arguments are the fields of a `[remotes.NAME]` table (docs/REMOTE.md): `horizon`,
    /// `action_dim`, `execution_horizon`, `keys={"state": ...}`, `call_timeout_ms`, ...
    #[cfg(feature = "remote")]
    #[staticmethod]
    #[pyo3(signature = (url, **options))]
    fn remote(py: Python<'_>, url: String, options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        use tempo_adapters::remote::{RemoteConfig, RemoteWam};
        let cfg = RemoteConfig { url, ..RemoteConfig::default() };
        let cfg = with_overrides(&cfg, "remote", options)?;
        let model = py.detach(|| RemoteWam::connect(&cfg)).py()?;
        Ok(Model::from_box(Box::new(model)))
    }

    /// What the model produces.
    #[getter]
    fn spec(&self) -> ModelSpec {
        ModelSpec { spec: self.shared.spec.clone() }
    }

    /// One call on `obs` (an `Observation` or a state vector): a dict with `actions` (float32
    /// [H, D]) and, where the model gives them, `features` [F], `samples` [N, H, D] (further samples)
    /// and `attention` [H, H]. `seed` is the call's noise seed (`call_seed(episode_seed, call)` in an
    /// episode); `instruction` picks the task of a multi-task model. The GIL is released meanwhile.
    #[pyo3(signature = (obs, *, seed=0, instruction=None, task=None, num_samples=1, attention=false))]
    #[allow(clippy::too_many_arguments)]
    fn infer<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        seed: u64,
        instruction: Option<String>,
        task: Option<String>,
        num_samples: usize,
        attention: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let mut obs = match obs.cast::<Observation>() {
            Ok(o) => o.get().to_core(py)?,
            Err(_) => tempo_core::Observation::new(f32_array(obs)?.0, "", ""),
        };
        if let Some(i) = instruction {
            obs.instruction = i;
        }
        if let Some(t) = task {
            obs.task = t;
        }
        let info = TaskInfo::new(obs.task.clone(), obs.instruction.clone(), "", 1.0);
        let req = InferRequest::new(&obs, &info, seed).with_samples(num_samples).with_attention(attention);
        let model = self.shared.model.clone();
        let out = py.detach(move || lock(&model).infer(&req)).py()?;
        output_to_dict(py, &out)
    }

    /// Clears the model's per-episode state.
    fn reset(&self, py: Python<'_>) {
        py.detach(|| lock(&self.shared.model).reset())
    }

    fn __repr__(&self) -> String {
        let s = &self.shared.spec;
        format!("Model(name={:?}, action_dim={}, horizon={})", s.name, s.action_dim, s.horizon)
    }
}

impl Model {
    fn from_box(model: BoxModel) -> Self {
        let spec = model.spec().clone();
        Model { shared: SharedModel { spec, model: Arc::new(Mutex::new(model)) } }
    }
}

/// A chunk output as the dict `Model.infer` returns.
fn output_to_dict<'py>(py: Python<'py>, out: &ChunkOutput) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let a = &out.actions;
    d.set_item("actions", f32_ndarray(py, a.as_slice(), &[a.horizon(), a.action_dim()])?)?;
    if let Some(f) = &out.features {
        d.set_item("features", f32_ndarray(py, f, &[f.len()])?)?;
    }
    if !out.samples.is_empty() {
        let flat: Vec<f32> = out.samples.iter().flat_map(|s| s.as_slice().iter().copied()).collect();
        d.set_item("samples", f32_ndarray(py, &flat, &[out.samples.len(), a.horizon(), a.action_dim()])?)?;
    }
    if let Some(att) = &out.attention {
        d.set_item("attention", f32_ndarray(py, att.as_slice(), &[att.size(), att.size()])?)?;
    }
    Ok(d)
}

/// What a Python model's `infer` receives: the observation and what the call asks for.
/// `numpy.asarray(obs)` is the state vector.
#[pyclass(module = "tempowam", frozen)]
pub struct Observation {
    /// The low-dimensional state, float32 [S].
    #[pyo3(get)]
    state: Py<PyAny>,
    /// The camera frame, uint8 [H, W, C], or None.
    #[pyo3(get)]
    image: Option<Py<PyAny>>,
    /// The task's instruction.
    #[pyo3(get)]
    instruction: String,
    /// The task id.
    #[pyo3(get)]
    task: String,
    /// Actions executed so far in the episode.
    #[pyo3(get)]
    step: usize,
    /// This call's noise seed (derived from the episode seed and the call index).
    #[pyo3(get)]
    seed: u64,
    /// How many independent samples the scheme needs (AAC: 5): return `num_samples - 1` of them
    /// under `samples`.
    #[pyo3(get)]
    num_samples: usize,
    /// Whether the scheme needs the action self-attention map (Auto-Horizon).
    #[pyo3(get)]
    attention: bool,
}

#[pymethods]
impl Observation {
    /// An observation, as `Model.infer` accepts it.
    #[new]
    #[pyo3(signature = (state, *, image=None, instruction=String::new(), task=String::new(), step=0, seed=0, num_samples=1, attention=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        state: &Bound<'_, PyAny>,
        image: Option<&Bound<'_, PyAny>>,
        instruction: String,
        task: String,
        step: usize,
        seed: u64,
        num_samples: usize,
        attention: bool,
    ) -> PyResult<Self> {
        let (values, _) = f32_array(state)?;
        let state = f32_ndarray(py, &values, &[values.len()])?.unbind();
        let image = match image {
            Some(img) => {
                let (bytes, shape) = u8_image(img)?;
                Some(u8_ndarray(py, &bytes, &shape)?.unbind())
            }
            None => None,
        };
        Ok(Observation { state, image, instruction, task, step, seed, num_samples, attention })
    }

    #[pyo3(signature = (dtype=None, copy=None))]
    fn __array__<'py>(
        &self,
        py: Python<'py>,
        dtype: Option<&Bound<'py, PyAny>>,
        copy: Option<bool>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let kw = PyDict::new(py);
        kw.set_item("dtype", dtype)?;
        kw.set_item("copy", copy)?;
        crate::convert::numpy(py)?.getattr("array")?.call((self.state.bind(py),), Some(&kw))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!(
            "Observation(state={}, image={}, task={:?}, step={}, seed={})",
            self.state.bind(py).repr()?,
            if self.image.is_some() { "<frame>" } else { "None" },
            self.task,
            self.step,
            self.seed
        ))
    }
}

impl Observation {
    /// The observation a Python model receives for `req`.
    fn of_request(py: Python<'_>, req: &InferRequest<'_>) -> PyResult<Self> {
        let o = req.obs;
        let state = f32_ndarray(py, &o.state, &[o.state.len()])?.unbind();
        let image = match &o.image {
            Some(img) => Some(u8_ndarray(py, &img.data, &[img.height, img.width, img.channels])?.unbind()),
            None => None,
        };
        Ok(Observation {
            state,
            image,
            instruction: o.instruction.clone(),
            task: o.task.clone(),
            step: o.step,
            seed: req.seed,
            num_samples: req.num_samples,
            attention: req.attention,
        })
    }

    fn to_core(&self, py: Python<'_>) -> PyResult<tempo_core::Observation> {
        let mut obs =
            tempo_core::Observation::new(f32_array(self.state.bind(py))?.0, &self.task, &self.instruction);
        obs.step = self.step;
        if let Some(img) = &self.image {
            obs.image = Some(image(u8_image(img.bind(py))?)?);
        }
        Ok(obs)
    }
}

/// A camera frame from its bytes and shape `[H, W, C]` (or `[H, W]`).
pub fn image((data, shape): (Vec<u8>, Vec<usize>)) -> PyResult<tempo_core::Image> {
    let (height, width, channels) = match shape[..] {
        [h, w] => (h, w, 1),
        [h, w, c] => (h, w, c),
        _ => {
            return Err(PyTypeError::new_err(format!(
                "an image must be uint8 [H, W, C] or [H, W], not of shape {shape:?}"
            )));
        }
    };
    Ok(tempo_core::Image { width, height, channels, data })
}

/// A Python object with `infer(obs)` and a `spec` as a [`WorldActionModel`]. Its `reset()` is
/// called at every episode start when it has one; an exception there ends the episode at its first
/// call.
pub struct PyModel {
    obj: Py<PyAny>,
    spec: CoreSpec,
    pending: Option<Error>,
}

impl PyModel {
    /// Wraps `obj`; fails with a `TypeError` when it has no `infer` or no usable `spec`.
    pub fn new(obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyModel { spec: ModelSpec::of_python(obj)?, obj: obj.clone().unbind(), pending: None })
    }

    fn call(&self, py: Python<'_>, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let name = &self.spec.name;
        let python = |e| from_python(py, &format!("model `{name}`: infer"), e);
        let obs = Observation::of_request(py, req).map_err(python)?;
        let out = self.obj.bind(py).call_method1("infer", (obs,)).map_err(python)?;
        parse_output(&out, &self.spec).map_err(|e| match e {
            Output::Tempo(e) => e,
            Output::Python(e) => from_python(py, &format!("model `{name}`: reading what infer returned"), e),
        })
    }
}

impl WorldActionModel for PyModel {
    fn spec(&self) -> &CoreSpec {
        &self.spec
    }

    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        if let Some(e) = self.pending.take() {
            return Err(e);
        }
        Python::attach(|py| self.call(py, req))
    }

    fn reset(&mut self) {
        self.pending = Python::attach(|py| {
            let obj = self.obj.bind(py);
            match obj.hasattr("reset") {
                Ok(true) => obj.call_method0("reset").err(),
                Ok(false) => None,
                Err(e) => Some(e),
            }
            .map(|e| from_python(py, &format!("model `{}`: reset", self.spec.name), e))
        });
    }
}

/// Why a model output could not be read.
enum Output {
    Tempo(Error),
    Python(PyErr),
}

impl From<PyErr> for Output {
    fn from(e: PyErr) -> Self {
        Output::Python(e)
    }
}

impl From<Error> for Output {
    fn from(e: Error) -> Self {
        Output::Tempo(e)
    }
}

/// A Python model's output: an array [H, D], or a dict with `actions` and optionally `features`,
/// `samples` and `attention`.
fn parse_output(out: &Bound<'_, PyAny>, spec: &CoreSpec) -> std::result::Result<ChunkOutput, Output> {
    let (actions, extra) = match out.cast::<PyDict>() {
        Ok(d) => {
            let actions = d.get_item("actions")?.ok_or_else(|| {
                Error::refused(format!(
                    "model `{}` returned a dict without `actions`: return an array [H, D] or a dict with `actions`",
                    spec.name
                ))
            })?;
            (actions, Some(d))
        }
        Err(_) => (out.clone(), None),
    };
    let chunk = |obj: &Bound<'_, PyAny>, what: &str| -> std::result::Result<ActionChunk, Output> {
        let (data, shape) = f32_array(obj)?;
        match shape[..] {
            [h, d] => Ok(ActionChunk::new(data, h, d)?),
            _ => Err(Error::Shape {
                what: format!("dimensions of the {what} model `{}` returned (shape {shape:?})", spec.name),
                expected: 2,
                got: shape.len(),
                hint: "return an array of shape [horizon, action_dim]",
            }
            .into()),
        }
    };
    let mut output = ChunkOutput::new(chunk(&actions, "actions")?);
    let Some(d) = extra else { return Ok(output) };
    if let Some(f) = d.get_item("features")?.filter(|v| !v.is_none()) {
        output = output.with_features(f32_array(&f)?.0);
    }
    if let Some(s) = d.get_item("samples")?.filter(|v| !v.is_none()) {
        let samples: std::result::Result<Vec<ActionChunk>, Output> =
            s.try_iter()?.map(|item| chunk(&item?, "samples")).collect();
        output = output.with_samples(samples?);
    }
    if let Some(a) = d.get_item("attention")?.filter(|v| !v.is_none()) {
        let (data, shape) = f32_array(&a)?;
        let size = shape.first().copied().unwrap_or(0);
        output = output.with_attention(AttentionMap::new(data, size)?);
    }
    Ok(output)
}

/// The model an executor runs: a `Model` (shared with its Python object) or a Python model.
pub fn executor_model(obj: &Bound<'_, PyAny>) -> PyResult<BoxModel> {
    match obj.cast::<Model>() {
        Ok(m) => Ok(Box::new(m.get().shared.clone())),
        Err(_) => Ok(Box::new(PyModel::new(obj)?)),
    }
}
