//! The World Action Model trait: observation + instruction -> chunk of future actions.

use crate::chunk::ChunkOutput;
use crate::error::Result;
use crate::observation::Observation;
use crate::spec::{ModelSpec, TaskInfo};

/// One request to a WAM.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub struct InferRequest<'a> {
    /// The current observation.
    pub obs: &'a Observation,
    /// The task (instruction, id).
    pub task: &'a TaskInfo,
    /// How many independent samples to return (1 = just `actions`).
    pub num_samples: usize,
    /// Whether to return the action self-attention map.
    pub attention: bool,
    /// Seed for this call's noise (derived from the episode seed and the call index).
    pub seed: u64,
}

impl<'a> InferRequest<'a> {
    /// A request for one sample and no attention.
    pub fn new(obs: &'a Observation, task: &'a TaskInfo, seed: u64) -> Self {
        InferRequest { obs, task, num_samples: 1, attention: false, seed }
    }

    /// Asks for `n` samples.
    pub fn with_samples(mut self, n: usize) -> Self {
        self.num_samples = n;
        self
    }

    /// Asks for the attention map.
    pub fn with_attention(mut self, attention: bool) -> Self {
        self.attention = attention;
        self
    }
}

/// A WAM: given an observation and an instruction, a chunk of `H` future actions.
///
/// Synchronous on purpose: model runtimes block. For remote or async models see
/// [`crate::AsyncWorldActionModel`] and its adapters.
///
/// A toy model in a few lines:
/// ```
/// use tempo_core::{ActionChunk, ChunkOutput, InferRequest, ModelSpec, Result, WorldActionModel};
/// struct Hold(ModelSpec);
/// impl WorldActionModel for Hold {
///     fn spec(&self) -> &ModelSpec { &self.0 }
///     fn infer(&mut self, _req: &InferRequest<'_>) -> Result<ChunkOutput> {
///         let (h, d) = (self.0.horizon, self.0.action_dim);
///         Ok(ChunkOutput::new(ActionChunk::new(vec![0.0; h * d], h, d)?))
///     }
/// }
/// let mut model: tempo_core::BoxModel = Box::new(Hold(ModelSpec::new("hold", 2, 32, 24)));
/// # let obs = tempo_core::Observation::new(vec![0.0; 2], "t", "hold still");
/// # let task = tempo_core::TaskInfo::new("t", "hold still", "clean", 50.0);
/// let out = model.infer(&InferRequest::new(&obs, &task, 7))?;
/// assert_eq!(out.actions.horizon(), 32);
/// # Ok::<(), tempo_core::Error>(())
/// ```
pub trait WorldActionModel: Send {
    /// What the model produces.
    fn spec(&self) -> &ModelSpec;
    /// One call: a chunk for `req.obs`.
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput>;
    /// Called at the start of every episode (clear caches, history).
    fn reset(&mut self) {}
}

impl<M: WorldActionModel + ?Sized> WorldActionModel for Box<M> {
    fn spec(&self) -> &ModelSpec {
        (**self).spec()
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        (**self).infer(req)
    }
    fn reset(&mut self) {
        (**self).reset()
    }
}

/// A model chosen at run time.
pub type BoxModel = Box<dyn WorldActionModel>;
