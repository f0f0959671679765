//! An exported network on a runtime: `f32` tensors in, `f32` tensors out.

use tempo_core::{Error, Result};

use crate::card::ModelCard;
use crate::runtime::{Runtime, RuntimeOptions};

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
    runtime.ensure_compiled_in()?;
    let path = card.weights(part, runtime)?;
    let _ = (&path, opts);
    match runtime {
        #[cfg(feature = "tch")]
        Runtime::Tch => Ok(Box::new(crate::tch::TchGraph::open(card, part, &path, opts)?)),
        #[cfg(feature = "ort")]
        Runtime::Ort => Ok(Box::new(crate::ort::OrtGraph::open(card, part, &path, opts)?)),
        #[cfg(feature = "burn")]
        Runtime::Burn(device) => crate::burn::open(card, part, device, &path, opts),
        #[allow(unreachable_patterns)]
        other => Err(Error::FeatureDisabled { backend: other.name(), feature: other.feature() }),
    }
}
