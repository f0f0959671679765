//! The FastWAM-style adapter: flow-matching chunks of 32, features, attention, batched samples.

use tempo_backends::{Graph, ModelCard, Part, Runtime, RuntimeOptions, Tensor, open_graph};
use tempo_core::{
    ActionChunk, AttentionMap, ChunkOutput, Error, InferRequest, ModelSpec, Result, WorldActionModel,
};

use super::{io, noise};

/// The most samples one call draws (one batched forward).
pub const MAX_SAMPLES: usize = 16;

/// A FastWAM-style model on any runtime.
///
/// Each call draws the flow-matching noise from the request's seed (times the card's
/// `noise_scale`), so a seed fixes the chunk;
/// `num_samples = N` runs N noise draws in one batched forward, and sample 0 is the same chunk a
/// one-sample call returns. Outputs: actions (denormalised), the observation features, and the
/// action self-attention averaged over layers and heads at the card's `attention_step`. On a
/// runtime whose graph runs the flow steps here (burn), a request's committed prefix
/// ([`InferRequest::prefix`]) is inpainted: every sample starts with those actions.
pub struct FastWam {
    card: ModelCard,
    graph: Box<dyn Graph>,
    spec: ModelSpec,
    shapes: Vec<Vec<usize>>,
}

impl FastWam {
    /// Loads the model of `card` on `runtime`.
    pub fn new(card: ModelCard, runtime: Runtime, opts: RuntimeOptions) -> Result<Self> {
        let graph = open_graph(&card, Part::Model, runtime, opts)?;
        Self::with_graph(card, graph)
    }

    /// Wraps an already loaded graph of `card`.
    pub fn with_graph(card: ModelCard, graph: Box<dyn Graph>) -> Result<Self> {
        let arch = card.fastwam_arch()?;
        let mut spec =
            ModelSpec::new(card.name.clone(), card.action_dim, card.horizon, card.default_execution)
                .with_max_samples(MAX_SAMPLES)
                .with_attention()
                .with_feature_dim(card.feature_dim);
        if graph.inpaints() {
            spec = spec.with_inpainting();
        }
        let (h, a, s) = (card.horizon, card.action_dim, card.state_dim);
        let shapes = vec![vec![h, a], vec![card.feature_dim], vec![h, h], vec![arch.future, s]];
        Ok(FastWam { card, graph, spec, shapes })
    }

    /// The model card.
    pub fn card(&self) -> &ModelCard {
        &self.card
    }
}

impl WorldActionModel for FastWam {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let n = req.num_samples.max(1);
        if n > MAX_SAMPLES {
            return Err(Error::config(
                "samples",
                format!("is {n}: model `{}` draws at most {MAX_SAMPLES} per call", self.card.name),
            ));
        }
        let (h, a) = (self.card.horizon, self.card.action_dim);
        let task = self.card.task_index(&req.obs.instruction)?;
        let mut inputs = io::observation_inputs(&self.card, task, req.obs, n)?;
        let mut noise = vec![0.0; n * h * a];
        noise::standard_normal(req.seed, &mut noise);
        if self.card.noise_scale != 1.0 {
            noise.iter_mut().for_each(|x| *x *= self.card.noise_scale);
        }
        inputs.push(Tensor { shape: vec![n, h, a], data: noise });
        let d = req.check_prefix(&self.spec)?;
        if d > 0 {
            if !self.graph.inpaints() {
                return Err(Error::Refused(format!(
                    "model `{}` on {} cannot start its chunk with committed actions (its exported graph runs every flow step inside): run it on burn, or send no prefix",
                    self.card.name,
                    self.graph.runtime()
                )));
            }
            let mut prefix = req.prefix.to_vec();
            self.card.normalization.normalize_actions(&mut prefix);
            inputs.push(Tensor { shape: vec![n, d, a], data: prefix.repeat(n) });
        }
        let shapes: Vec<Vec<usize>> = self.shapes.iter().map(|s| [&[n][..], s].concat()).collect();
        let mut out = io::run(self.graph.as_mut(), &self.card, &inputs, &self.card.outputs, &shapes)?;
        let attention = std::mem::take(&mut out[2].data);
        let features = std::mem::take(&mut out[1].data);
        let mut actions = std::mem::take(&mut out[0].data);
        self.card.normalization.denormalize_actions(&mut actions);
        let mut chunks = actions.chunks_exact(h * a).map(|c| ActionChunk::new(c.to_vec(), h, a));
        let first = chunks.next().expect("n >= 1")?;
        let mut output = ChunkOutput::new(first).with_features(features[..self.card.feature_dim].to_vec());
        if req.attention {
            output = output.with_attention(AttentionMap::new(attention[..h * h].to_vec(), h)?);
        }
        if n > 1 {
            output = output.with_samples(chunks.collect::<Result<_>>()?);
        }
        Ok(output)
    }
}
