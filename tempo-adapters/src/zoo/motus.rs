//! The Motus-style adapter: a deterministic latent-action model with chunks of 16.

use tempo_backends::{Graph, ModelCard, Part, Runtime, RuntimeOptions, open_graph};
use tempo_core::{ActionChunk, ChunkOutput, Error, InferRequest, ModelSpec, Result, WorldActionModel};

use super::io;

/// A Motus-style model on any runtime: one deterministic chunk per call (no samples, no attention),
/// with its own features (a different space and size from the FastWAM-style model's).
pub struct Motus {
    card: ModelCard,
    graph: Box<dyn Graph>,
    spec: ModelSpec,
    shapes: Vec<Vec<usize>>,
}

impl Motus {
    /// Loads the model of `card` on `runtime`.
    pub fn new(card: ModelCard, runtime: Runtime, opts: RuntimeOptions) -> Result<Self> {
        let graph = open_graph(&card, Part::Model, runtime, opts)?;
        Self::with_graph(card, graph)
    }

    /// Wraps an already loaded graph of `card`.
    pub fn with_graph(card: ModelCard, graph: Box<dyn Graph>) -> Result<Self> {
        let arch = card.motus_arch()?;
        let spec = ModelSpec::new(card.name.clone(), card.action_dim, card.horizon, card.default_execution)
            .with_feature_dim(card.feature_dim);
        let shapes =
            vec![vec![1, card.horizon, card.action_dim], vec![1, card.feature_dim], vec![1, arch.latent]];
        Ok(Motus { card, graph, spec, shapes })
    }

    /// The model card.
    pub fn card(&self) -> &ModelCard {
        &self.card
    }
}

impl WorldActionModel for Motus {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        if req.num_samples > 1 || req.attention {
            return Err(Error::Capability {
                scheme: "(request)".into(),
                model: self.card.name.clone(),
                need:
                    "extra samples or an attention map (a Motus-style model is deterministic and has neither)"
                        .into(),
            });
        }
        let task = self.card.task_index(&req.obs.instruction)?;
        let inputs = io::observation_inputs(&self.card, task, req.obs, 1)?;
        let mut out = io::run(self.graph.as_mut(), &self.card, &inputs, &self.card.outputs, &self.shapes)?;
        let features = std::mem::take(&mut out[1].data);
        let mut actions = std::mem::take(&mut out[0].data);
        self.card.normalization.denormalize_actions(&mut actions);
        let chunk = ActionChunk::new(actions, self.card.horizon, self.card.action_dim)?;
        Ok(ChunkOutput::new(chunk).with_features(features))
    }
}
