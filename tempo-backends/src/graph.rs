//! An exported network on a runtime: `f32` tensors in, `f32` tensors out.

use tempo_core::{Error, Result};

use crate::runtime::Runtime;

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
    /// Whether [`run`](Self::run) takes one more input after the card's: `prefix [B, d,
    /// action_dim]` (normalised, `1 <= d < horizon`), the actions the chunk must start with, which
    /// the flow holds fixed while it generates the rest (real-time chunking's inpainting). Only a
    /// graph that runs the flow's steps itself can: a FastWAM-style model on burn.
    fn inpaints(&self) -> bool {
        false
    }
}
