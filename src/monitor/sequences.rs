//! Training and calibration sequences from demonstrations: the decisions a deployment would ask
//! about, with their features, candidate slices and labels.

use rand::Rng;
use tempo_adapters::dataset::Dataset;
use tempo_backends::FeatureSource;
use tempo_backends::rpm::{Decision, EpisodeSeq};

use super::features::FrameFeatures;
use super::schedule::schedule;

/// How to lay decisions over demonstrations.
#[derive(Debug, Clone, Copy)]
pub struct Spacing {
    /// Chunk size of the backbone the monitor will run beside.
    pub horizon: usize,
    /// Unconditional prefix `n_p`.
    pub n_p: usize,
    /// Probability that a decision replans (0: every slice accepted, as in calibration).
    pub p_replan: f64,
    /// Feature source: `shared` features are those of the chunk's observation, `own` those of the
    /// observation at the decision.
    pub source: FeatureSource,
}

/// The decision sequence of episode `e` of `dataset` under `spacing` (`task` is the monitor's
/// task index of the episode), and for each decision the step its estimate refers to
/// (`min(u + n_t, len)`, what the offline kappa fit regresses on).
pub fn episode_sequence(
    dataset: &Dataset,
    features: &FrameFeatures,
    e: usize,
    task: usize,
    spacing: &Spacing,
    rng: &mut impl Rng,
) -> (EpisodeSeq, Vec<usize>) {
    let ep = &dataset.episodes[e];
    let a_dim = dataset.meta.action_dim();
    let len = ep.actions.len() / a_dim;
    let f = features.dim;
    let feats = &features.episodes[e];
    let points = schedule(len, spacing.horizon, spacing.n_p, spacing.p_replan, rng);
    let after = points.iter().map(|p| (p.u + p.n_t).min(len)).collect();
    let decisions = points
        .into_iter()
        .map(|p| {
            let frame = match spacing.source {
                FeatureSource::Shared => p.chunk_start,
                FeatureSource::Own => p.u,
            };
            // The slice's demonstrated actions; past the episode's end the last action repeats.
            let mut slice = Vec::with_capacity(p.n_t * a_dim);
            for i in 0..p.n_t {
                let j = (p.u + i).min(len - 1);
                slice.extend_from_slice(&ep.actions[j * a_dim..(j + 1) * a_dim]);
            }
            Decision {
                features: feats[frame * f..(frame + 1) * f].to_vec(),
                slice,
                n_t: p.n_t,
                t: p.t,
                label: p.label(len),
            }
        })
        .collect();
    (EpisodeSeq { task, decisions }, after)
}
