//! A trained monitor ready for inference ([`TrainedRpm`]): saved to and loaded from a monitor
//! folder, and run autoregressively over whole episodes ([`predict`], [`predict_batch`]).

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::tensor::activation::sigmoid;
use tempo_core::{Error, Result};

use super::config::RpmConfig;
use super::data::{EpisodeSeq, SeqBatch};
use super::model::{Rpm, SeqControl};
use super::step::BurnRpmStep;
use super::{BURN_FILE, SAFETENSORS_FILE, burn_device, weights};
use crate::runtime::BurnDevice;

/// A monitor ready for inference: its config and its weights on a device (no autodiff).
#[derive(Debug, Clone)]
pub struct TrainedRpm {
    pub(super) config: RpmConfig,
    pub(super) model: Rpm,
    pub(super) device: BurnDevice,
}

impl TrainedRpm {
    /// An untrained monitor, initialised from `seed` (as [`train`] starts).
    pub fn init(config: &RpmConfig, seed: u64, device: BurnDevice) -> Result<Self> {
        let dev = burn_device(device)?;
        Ok(TrainedRpm { config: *config, model: Rpm::new(config, seed, &dev)?, device })
    }

    /// Wraps a module (moved to `device`, without autodiff).
    pub fn from_model(config: &RpmConfig, model: &Rpm, device: BurnDevice) -> Result<Self> {
        let dev = burn_device(device)?;
        Ok(TrainedRpm { config: *config, model: Rpm::from_torch(config, &model.to_torch()?, &dev)?, device })
    }

    /// Loads a monitor: `path` is a monitor folder (its `rpm.safetensors`), a `.safetensors` file
    /// (PyTorch names and layout) or a `.bpk` file (the burn record).
    pub fn load(config: &RpmConfig, path: &Path, device: BurnDevice) -> Result<Self> {
        config.validate()?;
        let dev = burn_device(device)?;
        let file = if path.is_dir() { path.join(SAFETENSORS_FILE) } else { path.to_path_buf() };
        let model = match file.extension().and_then(|e| e.to_str()) {
            Some("bpk") => weights::load_burn(config, &file, &dev)?,
            _ => weights::load_safetensors(config, &file, &dev)?,
        };
        Ok(TrainedRpm { config: *config, model, device })
    }

    /// Writes `rpm.safetensors` (PyTorch names and layout) and `rpm.bpk` (the burn record) into
    /// `dir` (created if needed), each atomically; returns their paths.
    pub fn save(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
        let (st, bpk) = (dir.join(SAFETENSORS_FILE), dir.join(BURN_FILE));
        weights::save_safetensors(&self.model, &self.config, &st)?;
        weights::save_burn(&self.model, &bpk)?;
        Ok(vec![st, bpk])
    }

    /// The monitor's sizes.
    pub fn config(&self) -> &RpmConfig {
        &self.config
    }

    /// The burn module.
    pub fn model(&self) -> &Rpm {
        &self.model
    }

    /// The device the module lives on.
    pub fn device(&self) -> BurnDevice {
        self.device
    }

    /// Number of parameters.
    pub fn num_params(&self) -> usize {
        self.model.num_params()
    }

    /// The one-decision step graph of this monitor on `device`.
    pub fn step(&self, device: BurnDevice) -> Result<BurnRpmStep> {
        BurnRpmStep::from_model(&self.config, &self.model, device)
    }
}

/// Autoregressive estimates `v_t` for every decision of `episode`: `v_prev` is the previous
/// estimate and the state is carried, as running [`BurnRpmStep`] decision by decision does.
pub fn predict(model: &TrainedRpm, episode: &EpisodeSeq) -> Result<Vec<f32>> {
    Ok(predict_batch(model, std::slice::from_ref(episode))?.remove(0))
}

/// [`predict`] for several episodes, run as one batch.
pub fn predict_batch(model: &TrainedRpm, episodes: &[EpisodeSeq]) -> Result<Vec<Vec<f32>>> {
    let refs: Vec<&EpisodeSeq> = episodes.iter().collect();
    let batch = SeqBatch::new(&model.config, &refs)?;
    let logits = model.model.forward_sequence(&batch, &SeqControl::default()).logits;
    let v = sigmoid(logits).try_into_vec_as::<f32>().map_err(|e| Error::backend("burn", e))?;
    Ok(batch.per_episode(&v))
}
