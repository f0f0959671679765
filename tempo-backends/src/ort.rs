//! ONNX graphs on ONNX Runtime through `ort` (feature `ort`).
//!
//! `ort` is built with `load-dynamic`: the ONNX Runtime shared library is opened at run time, the
//! first time a graph is opened. It is looked for at [`ORT_DYLIB_PATH`]'s value when that
//! environment variable is set, else at [`DEFAULT_DYLIB`], where `./scripts/setup.sh` installs
//! ONNX Runtime 1.31.1 (the `api-31` feature needs 1.31 or newer).

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::environment::Environment;
use ort::session::Session;
use ort::value::TensorRef;
use tempo_core::{Error, Result};

use crate::card::ModelCard;
use crate::graph::{Graph, Part, Tensor};
use crate::runtime::{Runtime, RuntimeOptions};

/// The environment variable that overrides where the ONNX Runtime library is loaded from.
pub const ORT_DYLIB_PATH: &str = "ORT_DYLIB_PATH";

/// Where `./scripts/setup.sh` installs the ONNX Runtime library.
pub const DEFAULT_DYLIB: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/../.deps/onnxruntime/libonnxruntime.so.1.31.1");

static ENVIRONMENT: Mutex<Option<Environment>> = Mutex::new(None);

/// The ONNX Runtime library this process loads: `$ORT_DYLIB_PATH` if set and not empty, else
/// [`DEFAULT_DYLIB`].
pub fn dylib_path() -> PathBuf {
    match std::env::var_os(ORT_DYLIB_PATH) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => PathBuf::from(DEFAULT_DYLIB),
    }
}

/// The process's ONNX Runtime environment, created on first use from [`dylib_path`].
///
/// ONNX Runtime allows one environment per process: anything else in this process that needs `ort`
/// must take its sessions from this one.
pub fn environment() -> Result<Environment> {
    let mut slot = ENVIRONMENT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(env) = slot.as_ref() {
        return Ok(env.clone());
    }
    let path = dylib_path();
    let origin = if std::env::var_os(ORT_DYLIB_PATH).is_some_and(|p| !p.is_empty()) {
        format!("${ORT_DYLIB_PATH}")
    } else {
        "the default location".to_owned()
    };
    if !path.is_file() {
        return Err(Error::backend(
            "ort",
            format!(
                "the ONNX Runtime library {} ({origin}) does not exist: run ./scripts/setup.sh, or set {ORT_DYLIB_PATH} to a libonnxruntime.so of version 1.31 or newer",
                path.display()
            ),
        ));
    }
    let builder = ort::init_from(&path).map_err(|e| {
        Error::backend(
            "ort",
            format!(
                "cannot load the ONNX Runtime library {} ({origin}): {e}; run ./scripts/setup.sh, or set {ORT_DYLIB_PATH} to a libonnxruntime.so of version 1.31 or newer",
                path.display()
            ),
        )
    })?;
    let env =
        builder.with_name("tempowam").with_telemetry(false).build().map_err(|e| Error::backend("ort", e))?;
    *slot = Some(env.clone());
    Ok(env)
}

/// An ONNX graph (`model.onnx` / `encoder.onnx`) in an ONNX Runtime CPU session.
#[derive(Debug)]
pub struct OrtGraph {
    session: Session,
    path: PathBuf,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

impl OrtGraph {
    /// Opens the ONNX file at `path` (already hash-checked by [`ModelCard::weights`]) as `part` of
    /// `card`, with `opts.threads` intra-op threads, and checks that the graph's input and output
    /// names are the card's, in order.
    pub fn open(card: &ModelCard, part: Part, path: &Path, opts: RuntimeOptions) -> Result<Self> {
        let (inputs, outputs, _) = card.part(part)?;
        Self::open_file(path, inputs, outputs, opts)
    }

    /// Opens the ONNX file at `path` with `opts.threads` intra-op threads and checks that the
    /// graph's input and output names are `inputs` and `outputs` (as a card lists them), in order.
    pub fn open_file(
        path: &Path,
        inputs: &[String],
        outputs: &[String],
        opts: RuntimeOptions,
    ) -> Result<Self> {
        let env = environment()?;
        let session = Session::builder(&env)
            .and_then(|b| b.with_intra_threads(opts.threads.max(1)).map_err(ort::Error::from))
            .and_then(|mut b| b.commit_from_file(path))
            .map_err(|e| {
                Error::model_file_caused_by(
                    path,
                    "cannot be loaded by ONNX Runtime; re-export with python/train_wam.py",
                    e,
                )
            })?;
        let got_in: Vec<&str> = session.inputs().iter().map(|o| o.name()).collect();
        let got_out: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
        if got_in != *inputs || got_out != *outputs {
            return Err(Error::model_file(
                path,
                format!(
                    "has inputs {got_in:?} / outputs {got_out:?} but the card lists {inputs:?} / {outputs:?}; re-export the model or fix card.json"
                ),
            ));
        }
        Ok(OrtGraph { session, path: path.to_path_buf(), inputs: inputs.to_vec(), outputs: outputs.to_vec() })
    }
}

impl Graph for OrtGraph {
    fn runtime(&self) -> Runtime {
        Runtime::Ort
    }

    fn run(&mut self, inputs: &[Tensor]) -> Result<Vec<Tensor>> {
        if inputs.len() != self.inputs.len() {
            return Err(Error::Shape {
                what: format!("inputs of {} (the card lists {:?})", self.path.display(), self.inputs),
                expected: self.inputs.len(),
                got: inputs.len(),
                hint: "pass one tensor per input the model card lists, in its order",
            });
        }
        let mut feed = Vec::with_capacity(inputs.len());
        for (name, t) in self.inputs.iter().zip(inputs) {
            let value = TensorRef::from_array_view((t.shape.clone(), t.data.as_slice()))
                .map_err(|e| Error::backend("ort", format!("input `{name}` of shape {:?}: {e}", t.shape)))?;
            feed.push((name.as_str(), value));
        }
        let out = self.session.run(feed).map_err(|e| {
            let shapes: Vec<_> = self.inputs.iter().zip(inputs).map(|(n, t)| format!("{n} {:?}", t.shape)).collect();
            Error::model_file_caused_by(
                &self.path,
                format!(
                    "refused the inputs {}; when card.json's horizon or sizes disagree with the exported graph, fix card.json or re-export the model",
                    shapes.join(", ")
                ),
                e,
            )
        })?;
        self.outputs
            .iter()
            .map(|name| {
                let value = out.get(name.as_str()).ok_or_else(|| {
                    Error::model_file(
                        &self.path,
                        format!("returned no output `{name}`; re-export the model or fix card.json"),
                    )
                })?;
                let (shape, data) = value
                    .try_extract_tensor::<f32>()
                    .map_err(|e| Error::backend("ort", format!("output `{name}`: {e}")))?;
                let shape = shape.iter().map(|&d| usize::try_from(d).unwrap_or(0)).collect();
                Tensor::new(shape, data.to_vec())
            })
            .collect()
    }
}
