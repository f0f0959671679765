//! Errors across the language boundary: every [`tempo_core::Error`] becomes a Python exception of
//! the `TempoError` hierarchy (one class per kind, with the error's message and causes), and a Python
//! exception raised inside a Python model or environment becomes a [`tempo_core::Error`] that keeps
//! the exception, its traceback's text included, so that it is raised again as `PythonError` with the
//! original exception as `__cause__`.

use std::fmt;

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use tempo_core::Error;

create_exception!(
    tempowam,
    TempoError,
    PyException,
    "Base of every tempowam error; `kind` names the Rust error's kind (`config`, `shape`, ...)."
);
create_exception!(
    tempowam,
    ConfigError,
    TempoError,
    "A config value or a TOML file is wrong (kinds `config`, `config_parse`)."
);
create_exception!(
    tempowam,
    ShapeError,
    TempoError,
    "Two parts disagree on a size, or a chunk is empty (kinds `shape`, `empty_chunk`)."
);
create_exception!(
    tempowam,
    NonFiniteError,
    TempoError,
    "A chunk, state or model output holds NaN or infinity (kind `non_finite`)."
);
create_exception!(
    tempowam,
    MonitorOutputError,
    TempoError,
    "A progress monitor returned a value outside [0, 1] (kind `monitor_output`)."
);
create_exception!(
    tempowam,
    InvalidTBarError,
    TempoError,
    "A task's mean demonstration length T_bar is not positive (kind `invalid_t_bar`)."
);
create_exception!(
    tempowam,
    CapabilityError,
    TempoError,
    "The model cannot give what the scheme needs (kind `capability`)."
);
create_exception!(
    tempowam,
    CalibrationFileError,
    TempoError,
    "A calibration file cannot be used (kind `calibration_file`)."
);
create_exception!(tempowam, TempoIOError, TempoError, "A file could not be read or written (kind `io`).");
create_exception!(
    tempowam,
    BackendError,
    TempoError,
    "A model runtime or another backend failed (kind `backend`)."
);
create_exception!(
    tempowam,
    FeatureDisabledError,
    TempoError,
    "A runtime that this build does not contain was asked for (kind `feature_disabled`)."
);
create_exception!(
    tempowam,
    ModelFileError,
    TempoError,
    "A model or monitor file is missing, truncated or inconsistent (kind `model_file`)."
);
create_exception!(
    tempowam,
    DisconnectedError,
    TempoError,
    "A worker or remote peer that served a model went away (kind `disconnected`)."
);
create_exception!(
    tempowam,
    RemoteError,
    TempoError,
    "A remote model server refused, broke or answered wrongly (kind `remote`)."
);
create_exception!(
    tempowam,
    RefusedError,
    TempoError,
    "A request that cannot be carried out as asked (kind `refused`)."
);
create_exception!(
    tempowam,
    PythonError,
    TempoError,
    "A Python model or environment raised (kind `python`); the message holds its traceback and `__cause__` is the exception."
);

/// The backend name of errors raised by Python code inside an episode.
const PYTHON: &str = "python";

/// A Python exception raised inside a Python model or environment, with its traceback's text.
#[derive(Debug)]
pub struct PythonFailure {
    /// What was being called (`model.infer`, `env.step`).
    pub call: String,
    /// `traceback.format_exception` of the exception, joined.
    pub traceback: String,
    /// The exception itself, raised again as the `__cause__` of the `PythonError`.
    pub err: PyErr,
}

impl fmt::Display for PythonFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} raised:\n{}", self.call, self.traceback.trim_end())
    }
}

impl std::error::Error for PythonFailure {}

/// A [`tempo_core::Error`] for the Python exception `err` raised by `call`.
pub fn from_python(py: Python<'_>, call: &str, err: PyErr) -> Error {
    let traceback = format_traceback(py, &err).unwrap_or_else(|_| err.to_string());
    Error::backend(PYTHON, PythonFailure { call: call.to_owned(), traceback, err })
}

fn format_traceback(py: Python<'_>, err: &PyErr) -> PyResult<String> {
    let format = py.import("traceback")?.getattr("format_exception")?;
    let lines = format.call1((err.get_type(py), err.value(py), err.traceback(py)))?;
    Ok(lines.extract::<Vec<String>>()?.concat())
}

/// The kind name and exception class of `e` (of its innermost workspace error).
fn class_of<'py>(py: Python<'py>, e: &Error) -> (&'static str, Bound<'py, pyo3::types::PyType>) {
    use pyo3::PyTypeInfo;
    fn t<T: PyTypeInfo>(py: Python<'_>) -> Bound<'_, pyo3::types::PyType> {
        T::type_object(py)
    }
    match e.root() {
        Error::Config { .. } => ("config", t::<ConfigError>(py)),
        Error::ConfigParse { .. } => ("config_parse", t::<ConfigError>(py)),
        Error::Shape { .. } => ("shape", t::<ShapeError>(py)),
        Error::EmptyChunk => ("empty_chunk", t::<ShapeError>(py)),
        Error::NonFinite { .. } => ("non_finite", t::<NonFiniteError>(py)),
        Error::MonitorOutput { .. } => ("monitor_output", t::<MonitorOutputError>(py)),
        Error::InvalidTBar { .. } => ("invalid_t_bar", t::<InvalidTBarError>(py)),
        Error::Capability { .. } => ("capability", t::<CapabilityError>(py)),
        Error::CalibrationFile { .. } => ("calibration_file", t::<CalibrationFileError>(py)),
        Error::Io { .. } => ("io", t::<TempoIOError>(py)),
        Error::Backend { backend: PYTHON, .. } => ("python", t::<PythonError>(py)),
        Error::Backend { .. } => ("backend", t::<BackendError>(py)),
        Error::FeatureDisabled { .. } => ("feature_disabled", t::<FeatureDisabledError>(py)),
        Error::ModelFile { .. } => ("model_file", t::<ModelFileError>(py)),
        Error::Disconnected { .. } => ("disconnected", t::<DisconnectedError>(py)),
        Error::Remote { .. } => ("remote", t::<RemoteError>(py)),
        Error::Refused(_) => ("refused", t::<RefusedError>(py)),
        _ => ("other", t::<TempoError>(py)),
    }
}

/// The Python exception for `e`: its kind's class, the message with every cause (`e.chain()`),
/// `kind` set, and, for a Python failure, the original exception as `__cause__`.
pub fn to_py(e: Error) -> PyErr {
    Python::attach(|py| {
        let (kind, class) = class_of(py, &e);
        let err = PyErr::from_type(class, e.chain());
        let value = err.value(py);
        // Setting an attribute on a fresh exception instance cannot fail.
        let _ = value.setattr("kind", kind);
        if let Some(failure) = python_failure(&e) {
            err.set_cause(py, Some(failure.err.clone_ref(py)));
        }
        err
    })
}

/// The Python failure somewhere in `e`'s causes, if any.
fn python_failure(e: &Error) -> Option<&PythonFailure> {
    let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(err) = cur {
        if let Some(f) = err.downcast_ref::<PythonFailure>() {
            return Some(f);
        }
        cur = err.source();
    }
    None
}

/// `Result<T, tempo_core::Error>` into `PyResult<T>`.
pub trait IntoPy<T> {
    /// The error as its `TempoError` subclass.
    fn py(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for tempo_core::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// Adds the exception classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("TempoError", py.get_type::<TempoError>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("ShapeError", py.get_type::<ShapeError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add("MonitorOutputError", py.get_type::<MonitorOutputError>())?;
    m.add("InvalidTBarError", py.get_type::<InvalidTBarError>())?;
    m.add("CapabilityError", py.get_type::<CapabilityError>())?;
    m.add("CalibrationFileError", py.get_type::<CalibrationFileError>())?;
    m.add("TempoIOError", py.get_type::<TempoIOError>())?;
    m.add("BackendError", py.get_type::<BackendError>())?;
    m.add("FeatureDisabledError", py.get_type::<FeatureDisabledError>())?;
    m.add("ModelFileError", py.get_type::<ModelFileError>())?;
    m.add("DisconnectedError", py.get_type::<DisconnectedError>())?;
    m.add("RemoteError", py.get_type::<RemoteError>())?;
    m.add("RefusedError", py.get_type::<RefusedError>())?;
    m.add("PythonError", py.get_type::<PythonError>())?;
    Ok(())
}
