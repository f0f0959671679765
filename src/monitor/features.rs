//! Observation features of every demonstration frame, computed once with a model's encoder and
//! cached on disk, keyed by the model card's hash and the dataset.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail, ensure};
use sha2::{Digest, Sha256};
use tempo_adapters::dataset::Dataset;
use tempo_adapters::zoo::FeatureEncoder;
use tempo_core::{Observation, write_atomic};

use crate::bar::progress_bar;

/// Features of every frame of a dataset, one `Vec` per episode (`frames x dim`, row-major).
pub struct FrameFeatures {
    /// Values per frame.
    pub dim: usize,
    /// Per episode.
    pub episodes: Vec<Vec<f32>>,
}

/// The cache file of `dataset_dir`'s features under the encoder of `card_hash`.
fn cache_path(cache: &Path, dataset_dir: &Path, frames: usize, card_hash: &str) -> PathBuf {
    let dir = std::fs::canonicalize(dataset_dir).unwrap_or_else(|_| dataset_dir.to_path_buf());
    let key = Sha256::digest(format!("{}\n{frames}", dir.display()));
    let key: String = key.iter().take(8).map(|b| format!("{b:02x}")).collect();
    cache.join(format!("features-{}-{key}.f32", &card_hash[..16]))
}

/// Loads the cached features or computes them (with a progress bar) and caches them.
pub fn load_or_compute(
    dataset: &Dataset,
    dataset_dir: &Path,
    encoder: &mut FeatureEncoder,
    cache: &Path,
    progress: bool,
) -> anyhow::Result<FrameFeatures> {
    let dim = encoder.dim();
    let state_dim = dataset.meta.state_dim();
    if let Some(side) = encoder.card().image_side() {
        ensure!(
            dataset.episodes.iter().all(|e| e.images.is_some()),
            "{} has no camera images, but the encoder of model `{}` reads {side}x{side} frames: record the demonstrations with `tempo demos --images` (built with --features renderer)",
            dataset_dir.display(),
            encoder.card().name
        );
    }
    let frames: usize = dataset.episodes.iter().map(|e| e.states.len() / state_dim).sum();
    let path = cache_path(cache, dataset_dir, frames, encoder.card().hash());
    if let Ok(bytes) = std::fs::read(&path) {
        if bytes.len() != frames * dim * 4 {
            bail!(
                "feature cache {} holds {} bytes, expected {} ({frames} frames x {dim}): delete it to recompute",
                path.display(),
                bytes.len(),
                frames * dim * 4
            );
        }
        let all: Vec<f32> =
            bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        return Ok(split(dataset, state_dim, dim, &all));
    }
    let bar = progress_bar(frames, progress, "{pos}/{len} frames encoded  eta {eta}");
    let mut all = Vec::with_capacity(frames * dim);
    for ep in &dataset.episodes {
        let instruction = &dataset.meta.tasks[ep.task_index];
        let mut obs = Observation::new(vec![0.0; state_dim], "demo", instruction.clone());
        for (i, state) in ep.states.chunks_exact(state_dim).enumerate() {
            obs.state.copy_from_slice(state);
            // A model that reads images gets each frame's (an image-less dataset errors there).
            obs.image = ep.images.as_ref().map(|images| images[i].clone());
            all.extend_from_slice(&encoder.encode(&obs)?);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    std::fs::create_dir_all(cache).with_context(|| format!("cannot create {}", cache.display()))?;
    let bytes: Vec<u8> = all.iter().flat_map(|v| v.to_le_bytes()).collect();
    write_atomic(&path, &bytes)?;
    Ok(split(dataset, state_dim, dim, &all))
}

fn split(dataset: &Dataset, state_dim: usize, dim: usize, all: &[f32]) -> FrameFeatures {
    let mut episodes = Vec::with_capacity(dataset.episodes.len());
    let mut at = 0;
    for ep in &dataset.episodes {
        let n = ep.states.len() / state_dim * dim;
        episodes.push(all[at..at + n].to_vec());
        at += n;
    }
    FrameFeatures { dim, episodes }
}
