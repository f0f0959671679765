//! TorchScript graphs on libtorch through `tch` (feature `tch`).
//!
//! libtorch 2.13.0 is installed by `./scripts/setup.sh` into `.deps/libtorch` (tch 0.26 binds exactly
//! that version); `.cargo/config.toml` points `LIBTORCH` at it and the build scripts give every
//! binary, test and example an rpath to its libraries, so nothing needs `LD_LIBRARY_PATH`.
//!
//! Latency: libtorch's intra-op thread count is process-wide; [`TchGraph::open`] sets it to
//! [`RuntimeOptions::threads`] (1 by default, the fastest at batch 1 on a small machine). With more
//! than one thread, also run with `OMP_WAIT_POLICY=PASSIVE` in the environment: by default OpenMP
//! threads busy-wait between calls and the tail latency on 2 cores goes to 100-200 ms. libgomp reads
//! the variable once, when it is loaded at process start, so it cannot be set from Rust here; `cargo
//! run` / `cargo test` set it through `.cargo/config.toml` (an existing value is kept).

use std::path::{Path, PathBuf};

use tch::{CModule, Device, IValue, Kind};
use tempo_core::{Error, Result};

use crate::card::ModelCard;
use crate::graph::{Graph, Part, Tensor};
use crate::runtime::{Runtime, RuntimeOptions};

/// A TorchScript module (`model.pt` / `encoder.pt`) on libtorch's CPU backend.
///
/// `CModule` is `Send` (tch implements it), so a graph can move to a worker thread.
#[derive(Debug)]
pub struct TchGraph {
    module: CModule,
    path: PathBuf,
    /// The card's input names, when opened from a card.
    inputs: Option<Vec<String>>,
    outputs: Vec<String>,
}

impl TchGraph {
    /// Loads the TorchScript file at `path` (already hash-checked by [`ModelCard::weights`]) as
    /// `part` of `card`, in eval mode, and sets libtorch's thread count to `opts.threads`.
    pub fn open(card: &ModelCard, part: Part, path: &Path, opts: RuntimeOptions) -> Result<Self> {
        let (inputs, outputs, _) = card.part(part)?;
        let mut graph = Self::open_file(path, outputs, opts)?;
        graph.inputs = Some(inputs.to_vec());
        Ok(graph)
    }

    /// Loads the TorchScript file at `path` whose forward returns `outputs` (a tuple of that many
    /// tensors, or one tensor), in eval mode, and sets libtorch's thread count to `opts.threads`.
    /// Its inputs are not checked here: libtorch checks their count on every call.
    pub fn open_file(path: &Path, outputs: &[String], opts: RuntimeOptions) -> Result<Self> {
        let threads = i32::try_from(opts.threads.max(1)).unwrap_or(i32::MAX);
        tch::set_num_threads(threads);
        // libtorch's own message carries a C++ stack trace: the source is its first lines.
        let mut module = CModule::load_on_device(path, Device::Cpu).map_err(|e| {
            Error::model_file_caused_by(
                path,
                "cannot be loaded by libtorch; re-export with python/train_wam.py",
                short(&e),
            )
        })?;
        module.set_eval();
        Ok(TchGraph { module, path: path.to_path_buf(), inputs: None, outputs: outputs.to_vec() })
    }
}

impl Graph for TchGraph {
    fn runtime(&self) -> Runtime {
        Runtime::Tch
    }

    fn run(&mut self, inputs: &[Tensor]) -> Result<Vec<Tensor>> {
        if let Some(names) = &self.inputs
            && inputs.len() != names.len()
        {
            return Err(Error::Shape {
                what: format!("inputs of {} (the card lists {names:?})", self.path.display()),
                expected: names.len(),
                got: inputs.len(),
                hint: "pass one tensor per input the model card lists, in its order",
            });
        }
        let args = inputs.iter().map(to_ivalue).collect::<Result<Vec<_>>>()?;
        let out = tch::no_grad(|| self.module.forward_is(&args)).map_err(|e| tch_error(&e))?;
        let values = match out {
            IValue::Tuple(values) | IValue::GenericList(values) => values,
            IValue::TensorList(ts) => ts.into_iter().map(IValue::Tensor).collect(),
            single @ IValue::Tensor(_) => vec![single],
            other => {
                return Err(Error::model_file(
                    &self.path,
                    format!(
                        "returned {} instead of a tuple of tensors {:?}; re-export with python/train_wam.py",
                        ivalue_kind(&other),
                        self.outputs
                    ),
                ));
            }
        };
        if values.len() != self.outputs.len() {
            return Err(Error::model_file(
                &self.path,
                format!(
                    "returned {} outputs but the card lists {} ({:?}); re-export the model or fix card.json",
                    values.len(),
                    self.outputs.len(),
                    self.outputs
                ),
            ));
        }
        values
            .into_iter()
            .zip(&self.outputs)
            .map(|(value, name)| match value {
                IValue::Tensor(t) => from_tch(&t),
                other => Err(Error::model_file(
                    &self.path,
                    format!(
                        "returned {} for output `{name}` instead of a tensor; re-export with python/train_wam.py",
                        ivalue_kind(&other)
                    ),
                )),
            })
            .collect()
    }
}

fn to_ivalue(t: &Tensor) -> Result<IValue> {
    let n: usize = t.shape.iter().product();
    if n != t.data.len() {
        return Err(Error::Shape {
            what: format!("input tensor of shape {:?}", t.shape),
            expected: n,
            got: t.data.len(),
            hint: "the data must hold one value per element of the shape",
        });
    }
    let shape: Vec<i64> = t.shape.iter().map(|&d| d as i64).collect();
    let tensor = tch::Tensor::f_from_slice(&t.data)
        .and_then(|x| x.f_reshape(shape.as_slice()))
        .map_err(|e| tch_error(&e))?;
    Ok(IValue::Tensor(tensor))
}

fn from_tch(t: &tch::Tensor) -> Result<Tensor> {
    let t = t
        .f_to(Device::Cpu)
        .and_then(|x| x.f_to_kind(Kind::Float))
        .and_then(|x| x.f_contiguous())
        .map_err(|e| tch_error(&e))?;
    let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
    let n: usize = shape.iter().product();
    let mut data = vec![0f32; n];
    t.f_copy_data(&mut data, n).map_err(|e| tch_error(&e))?;
    Ok(Tensor { shape, data })
}

/// libtorch's message without the C++ stack trace (`Exception raised from ...`) or TorchScript
/// traceback it carries: for a TorchScript error, its last line (`RuntimeError: ...`).
fn short(e: &tch::TchError) -> String {
    let text = e.to_string();
    let text = &text[..text.find("\nException raised from").unwrap_or(text.len())];
    if text.contains("Traceback of TorchScript")
        && let Some(last) = text.lines().rev().map(str::trim).find(|l| !l.is_empty())
    {
        return format!("TorchScript: {last}");
    }
    text.trim().to_owned()
}

fn tch_error(e: &tch::TchError) -> Error {
    Error::backend("tch", short(e))
}

fn ivalue_kind(v: &IValue) -> &'static str {
    match v {
        IValue::None => "None",
        IValue::Tensor(_) => "a tensor",
        IValue::Double(_) => "a float",
        IValue::Int(_) => "an int",
        IValue::Bool(_) => "a bool",
        IValue::Tuple(_) => "a tuple",
        IValue::IntList(_) | IValue::DoubleList(_) | IValue::BoolList(_) => "a list of numbers",
        IValue::String(_) | IValue::StringList(_) => "a string",
        IValue::TensorList(_) | IValue::GenericList(_) => "a list",
        IValue::GenericDict(_) => "a dict",
        IValue::Object(_) => "an object",
        IValue::Device(_) => "a device",
        _ => "an unsupported value",
    }
}
