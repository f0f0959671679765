//! Observation features of every demonstration frame, computed once with a model's encoder and
//! cached on disk, keyed by the model card's hash and the content the encoder reads (every
//! frame's instruction, state and image), so a dataset re-recorded in place is encoded again.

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

/// The cache file of `dataset`'s features under the encoder of `card_hash`: named by a hash of
/// what the encoder reads, episode by episode.
fn cache_path(cache: &Path, dataset: &Dataset, card_hash: &str) -> PathBuf {
    let mut h = Sha256::new();
    for ep in &dataset.episodes {
        h.update(dataset.meta.tasks[ep.task_index].as_bytes());
        h.update((ep.states.len() as u64).to_le_bytes());
        for v in &ep.states {
            h.update(v.to_le_bytes());
        }
        for image in ep.images.iter().flatten() {
            h.update(
                [image.width as u64, image.height as u64, image.channels as u64]
                    .map(u64::to_le_bytes)
                    .concat(),
            );
            h.update(&image.data);
        }
    }
    let key: String = h.finalize().iter().take(8).map(|b| format!("{b:02x}")).collect();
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
    let path = cache_path(cache, dataset, encoder.card().hash());
    let sum_path = path.with_extension("f32.sha256");
    let sum = tempo_backends::hex_sha256;
    let cached = std::fs::read(&path).ok().filter(|bytes| match std::fs::read_to_string(&sum_path) {
        Ok(want) if want.trim() != sum(bytes) => {
            eprintln!(
                "warning: feature cache {} does not match its checksum: encoding again",
                path.display()
            );
            false
        }
        // Caches written before checksums are taken as they are.
        _ => true,
    });
    if let Some(bytes) = cached {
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
    write_atomic(&sum_path, sum(&bytes).as_bytes())?;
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

#[cfg(test)]
mod tests {
    use tempo_adapters::dataset::{self, DatasetMeta, DatasetWriter, Episode};

    use super::*;

    fn dataset(dir: &Path, first_state: f32) -> Dataset {
        let meta = DatasetMeta {
            fps: 10,
            robot_type: String::new(),
            state_names: vec!["x".into(), "y".into()],
            action_names: vec!["a".into()],
            tasks: vec!["reach".into()],
        };
        let mut w = DatasetWriter::create(dir, meta, true).unwrap();
        w.add_episode(&Episode::new(0, vec![first_state, 0.5, 0.25, 0.75], vec![0.1, 0.2])).unwrap();
        w.finish().unwrap();
        dataset::read(dir).unwrap()
    }

    #[test]
    fn the_cache_is_keyed_by_the_frames_not_the_folder() {
        let tmp = tempfile::tempdir().unwrap();
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        let cache = tmp.path().join("cache");
        let hash = "0".repeat(64);
        let key = |d: &Dataset| cache_path(&cache, d, &hash);
        let first = key(&dataset(&a, 0.0));
        // The same frames in another folder share the cache file.
        assert_eq!(key(&dataset(&b, 0.0)), first);
        // Re-recorded in place with as many frames but another state: another file.
        assert_ne!(key(&dataset(&a, 1.0)), first);
    }
}
