//! A trained monitor run autoregressively over demonstrations at the decision points a deployment
//! visits with every slice accepted: what calibration fits `kappa` on and what the trace diagnostic
//! plots.

use std::path::Path;

use anyhow::Context;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tempo_adapters::dataset::Dataset;
use tempo_adapters::zoo::FeatureEncoder;
use tempo_backends::rpm::{TrainedRpm, predict};
use tempo_backends::{BurnDevice, FeatureSource, ModelCard, MonitorCard, Runtime, RuntimeOptions};

use super::features::{FrameFeatures, load_or_compute};
use super::sequences::{Spacing, episode_sequence};

/// A monitor, its feature model's encoder and the deployment's spacing.
pub struct Replay {
    /// The monitor's card.
    pub card: MonitorCard,
    /// The decision spacing (`p_replan = 0`).
    pub spacing: Spacing,
    model: TrainedRpm,
    encoder: FeatureEncoder,
    rng: ChaCha8Rng,
}

impl Replay {
    /// Opens the monitor folder `monitor`; `horizon` and `source` default to the feature model's
    /// chunk size and the card's feature source.
    pub fn open(
        monitor: &Path,
        horizon: Option<usize>,
        source: Option<FeatureSource>,
        encoder_runtime: &str,
    ) -> anyhow::Result<Self> {
        let card = MonitorCard::load(monitor)?;
        let wam = ModelCard::load(&card.features.encoder)
            .with_context(|| format!("the monitor's feature model {}", card.features.encoder.display()))?;
        let horizon = horizon.unwrap_or(wam.horizon);
        anyhow::ensure!(card.n_p < horizon, "n_p {} must be below the chunk size {horizon}", card.n_p);
        let source = source.unwrap_or(card.features.source);
        let weights = card.weights(Runtime::Burn(BurnDevice::Flex))?;
        let model = TrainedRpm::load(&card.config, &weights, BurnDevice::Flex)?;
        let runtime: Runtime = encoder_runtime.parse()?;
        let encoder = FeatureEncoder::open(&card.features.encoder, runtime, RuntimeOptions::default())?;
        let spacing = Spacing { horizon, n_p: card.n_p, p_replan: 0.0, source };
        Ok(Replay { card, spacing, model, encoder, rng: ChaCha8Rng::seed_from_u64(0) })
    }

    /// The encoder's features of every frame of `data` (read from the cache when there).
    pub fn features(
        &mut self,
        data: &Dataset,
        dir: &Path,
        cache: &Path,
        progress: bool,
    ) -> anyhow::Result<FrameFeatures> {
        load_or_compute(data, dir, &mut self.encoder, cache, progress)
    }

    /// `(step after the candidate slice, v_t)` at every decision of episode `e` (empty when the
    /// episode is shorter than `n_p`); an error when the monitor does not know its task.
    pub fn episode(
        &mut self,
        data: &Dataset,
        features: &FrameFeatures,
        e: usize,
    ) -> anyhow::Result<Vec<(usize, f32)>> {
        let task = self.card.task_index(&data.meta.tasks[data.episodes[e].task_index])?;
        let (seq, after) = episode_sequence(data, features, e, task, &self.spacing, &mut self.rng);
        if seq.decisions.is_empty() {
            return Ok(Vec::new());
        }
        Ok(after.into_iter().zip(predict(&self.model, &seq)?).collect())
    }
}
