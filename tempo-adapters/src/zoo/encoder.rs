//! A model's observation encoder on its own: features for a monitor attached to another backbone.

use std::path::Path;

use tempo_backends::{Graph, ModelCard, Part, Runtime, RuntimeOptions, open_graph};
use tempo_core::{Observation, Result};

use super::io;

/// The separately exported observation encoder of a model card (FastWAM-style), so that a monitor
/// trained on that model's features can compute them itself next to any backbone.
pub struct FeatureEncoder {
    card: ModelCard,
    graph: Box<dyn Graph>,
    outputs: Vec<String>,
    shapes: Vec<Vec<usize>>,
}

impl FeatureEncoder {
    /// Loads the encoder of the card at `dir` on `runtime`.
    pub fn open(dir: impl AsRef<Path>, runtime: Runtime, opts: RuntimeOptions) -> Result<Self> {
        let card = ModelCard::load(dir)?;
        let graph = open_graph(&card, Part::Encoder, runtime, opts)?;
        let outputs = card.part(Part::Encoder)?.1.to_vec();
        let shapes = vec![vec![1, card.feature_dim]];
        Ok(FeatureEncoder { card, graph, outputs, shapes })
    }

    /// The card the encoder belongs to (its hash keys feature caches and monitor cards).
    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// Feature dimension.
    pub fn dim(&self) -> usize {
        self.card.feature_dim
    }

    /// The features of `obs`.
    pub fn encode(&mut self, obs: &Observation) -> Result<Vec<f32>> {
        let task = self.card.task_index(&obs.instruction)?;
        let inputs = io::observation_inputs(&self.card, task, obs, 1)?;
        let mut out = io::run(self.graph.as_mut(), &self.card, &inputs, &self.outputs, &self.shapes)?;
        Ok(std::mem::take(&mut out[0].data))
    }
}
