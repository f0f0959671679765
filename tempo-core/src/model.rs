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
    /// The actions the robot commits to after `obs` and before the chunk can take over, row-major
    /// `[d, action_dim]` in the model's action units (empty: none). A model whose spec declares
    /// [`ModelSpec::inpainting`] returns a chunk whose first `d` actions are these and whose rest
    /// is generated to continue them (real-time chunking's inpainting); others ignore it.
    pub prefix: &'a [f32],
}

impl<'a> InferRequest<'a> {
    /// A request for one sample and no attention.
    pub fn new(obs: &'a Observation, task: &'a TaskInfo, seed: u64) -> Self {
        InferRequest { obs, task, num_samples: 1, attention: false, seed, prefix: &[] }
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

    /// Commits the chunk's first actions to `prefix` (row-major `[d, action_dim]`, see
    /// [`InferRequest::prefix`]).
    pub fn with_prefix(mut self, prefix: &'a [f32]) -> Self {
        self.prefix = prefix;
        self
    }

    /// The committed actions in the prefix. Fails with [`Error::Shape`](crate::Error::Shape)
    /// unless it holds whole actions of `spec`, fewer than its horizon, and with
    /// [`Error::NonFinite`](crate::Error::NonFinite) unless they are finite. An empty prefix is 0.
    pub fn check_prefix(&self, spec: &ModelSpec) -> Result<usize> {
        let a = spec.action_dim.max(1);
        let d = self.prefix.len() / a;
        if !self.prefix.len().is_multiple_of(a) || d >= spec.horizon.max(1) {
            return Err(crate::Error::Shape {
                what: format!("committed prefix of {} values for model `{}`", self.prefix.len(), spec.name),
                expected: (spec.horizon.saturating_sub(1)) * a,
                got: self.prefix.len(),
                hint: "commit whole actions (a multiple of action_dim values), fewer than the horizon",
            });
        }
        crate::error::check_finite(&format!("committed prefix for model `{}`", spec.name), self.prefix)?;
        Ok(d)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    #[test]
    fn a_prefix_is_whole_finite_actions_fewer_than_the_horizon() {
        let obs = Observation::new(vec![0.0], "t", "i");
        let task = TaskInfo::new("t", "i", "clean", 10.0);
        let spec = ModelSpec::new("m", 2, 4, 3);
        let req = InferRequest::new(&obs, &task, 1);
        assert_eq!(req.check_prefix(&spec).unwrap(), 0, "no prefix");
        let three = [0.0; 6];
        assert_eq!(req.with_prefix(&three).check_prefix(&spec).unwrap(), 3);
        for bad in [&[0.0; 5][..], &[0.0; 8][..]] {
            let err = req.with_prefix(bad).check_prefix(&spec).unwrap_err();
            assert!(matches!(err, Error::Shape { expected: 6, .. }), "{err}");
            assert!(err.to_string().contains("fewer than the horizon"), "{err}");
        }
        let err = req.with_prefix(&[0.0, 1.0, f32::NAN, 0.0]).check_prefix(&spec).unwrap_err();
        assert!(matches!(err, Error::NonFinite { index: 2, .. }), "{err}");
        assert!(err.to_string().contains("committed prefix for model `m`"), "{err}");
    }
}
