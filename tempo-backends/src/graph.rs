//! An exported network on a runtime: `f32` tensors in, `f32` tensors out.

use tempo_core::{Error, Result};

use crate::card::ModelCard;
use crate::runtime::{self, Exported, Runtime, RuntimeOptions};

/// A row-major `f32` tensor.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Tensor {
    /// Size of each dimension.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values.
    pub data: Vec<f32>,
}

impl Tensor {
    /// A tensor; fails when `data` does not fill `shape`.
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Result<Self> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(Error::Shape {
                what: format!("tensor of shape {shape:?}"),
                expected: n,
                got: data.len(),
                hint: "the data must hold one value per element of the shape",
            });
        }
        Ok(Tensor { shape, data })
    }

    /// Fails unless the shape is `want`, naming the tensor.
    pub fn expect_shape(&self, name: &str, want: &[usize]) -> Result<()> {
        if self.shape != want {
            return Err(Error::Shape {
                what: format!("output `{name}` of shape {:?} (want {want:?})", self.shape),
                expected: want.iter().product(),
                got: self.data.len(),
                hint: "the exported graph does not match its model card: re-export the model",
            });
        }
        Ok(())
    }
}

/// Which exported network of a model card.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Part {
    /// The full model.
    Model,
    /// The observation encoder alone (`state`, `task` -> `features`).
    Encoder,
}

/// A loaded network: runs the card's inputs (in order) and returns its outputs (in order).
pub trait Graph: Send {
    /// The runtime it runs on.
    fn runtime(&self) -> Runtime;
    /// One forward pass.
    fn run(&mut self, inputs: &[Tensor]) -> Result<Vec<Tensor>>;
}

/// Loads `part` of `card` on `runtime`.
///
/// Fails with [`Error::FeatureDisabled`] when the runtime is not compiled in, and with
/// [`Error::ModelFile`] when the weight file is missing, truncated or does not fit the card.
pub fn open_graph(
    card: &ModelCard,
    part: Part,
    runtime: Runtime,
    opts: RuntimeOptions,
) -> Result<Box<dyn Graph>> {
    runtime::open(&ModelPart(card, part), runtime, opts)
}

/// A part of a model card, as [`runtime::open`] opens it.
struct ModelPart<'a>(&'a ModelCard, Part);

impl Exported for ModelPart<'_> {
    fn weights(&self, runtime: Runtime) -> Result<std::path::PathBuf> {
        self.0.weights(self.1, runtime)
    }

    #[cfg(feature = "tch")]
    fn open_tch(&self, path: &std::path::Path, opts: RuntimeOptions) -> Result<Box<dyn Graph>> {
        Ok(Box::new(crate::tch::TchGraph::open(self.0, self.1, path, opts)?))
    }

    #[cfg(feature = "ort")]
    fn open_ort(&self, path: &std::path::Path, opts: RuntimeOptions) -> Result<Box<dyn Graph>> {
        Ok(Box::new(crate::ort::OrtGraph::open(self.0, self.1, path, opts)?))
    }

    #[cfg(feature = "burn")]
    fn open_burn(
        &self,
        device: crate::BurnDevice,
        path: &std::path::Path,
        opts: RuntimeOptions,
    ) -> Result<Box<dyn Graph>> {
        crate::burn::open(self.0, self.1, device, path, opts)
    }
}
