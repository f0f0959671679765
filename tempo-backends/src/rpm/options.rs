//! What a training run takes ([`TrainOptions`]) and what it reports ([`EpochReport`] per epoch,
//! [`Progress`] per batch).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result};

use crate::runtime::BurnDevice;

/// Training settings (`docs/MONITOR.md` defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Epochs to reach (a resumed run counts the checkpoint's epochs). Default 20.
    pub epochs: usize,
    /// Adam learning rate. Default 1e-3.
    pub lr: f64,
    /// Episodes per batch. Default 32.
    pub batch_size: usize,
    /// Probability that `v_prev` is the previous label. Default 0.5.
    pub teacher_forcing: f64,
    /// Weight of the smoothness term (0 = the no-smooth ablation). Default 0.1.
    pub smooth: f64,
    /// Weight of the HCR term (0 = the no-hcr ablation, which skips the masked pass). Default 0.05.
    pub hcr: f64,
    /// Probability that a decision's features are zeroed in the HCR pass. Default 0.3.
    pub hcr_p: f64,
    /// Seed of the weights and of every random choice. Default 0.
    pub seed: u64,
    /// Where to train (and where the returned model lives). Default flex.
    pub device: BurnDevice,
    /// Write a checkpoint there after each epoch, and resume from the one found there.
    pub checkpoint_dir: Option<PathBuf>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            epochs: 20,
            lr: 1e-3,
            batch_size: 32,
            teacher_forcing: 0.5,
            smooth: 0.1,
            hcr: 0.05,
            hcr_p: 0.3,
            seed: 0,
            device: BurnDevice::Flex,
            checkpoint_dir: None,
        }
    }
}

impl TrainOptions {
    /// Fails with [`Error::Config`] naming the first value out of range.
    pub fn validate(&self) -> Result<()> {
        let field = |name: &str| format!("monitor.training.{name}");
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(Error::config(field("lr"), format!("is {}; it must be a positive number", self.lr)));
        }
        if self.batch_size == 0 {
            return Err(Error::config(field("batch_size"), "is 0; it must be at least 1"));
        }
        for (name, p) in [("teacher_forcing", self.teacher_forcing), ("hcr_p", self.hcr_p)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(Error::config(
                    field(name),
                    format!("is {p}; it must be a probability in [0, 1]"),
                ));
            }
        }
        for (name, w) in [("smooth", self.smooth), ("hcr", self.hcr)] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(Error::config(field(name), format!("is {w}; it must be a weight >= 0")));
            }
        }
        Ok(())
    }
}

/// What one epoch did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochReport {
    /// Epoch number, from 1.
    pub epoch: usize,
    /// Mean training loss over the epoch's episodes.
    pub train_loss: f64,
    /// Mean held-out loss per episode, `BCE + smooth * smooth_term` on autoregressive estimates
    /// (no teacher forcing, no HCR); NaN without held-out episodes.
    #[serde(with = "nan_as_null")]
    pub heldout_loss: f64,
    /// Pearson correlation of autoregressive estimates and labels over all held-out decisions;
    /// NaN without held-out episodes (or when either side is constant).
    #[serde(with = "nan_as_null")]
    pub heldout_corr: f64,
    /// Wall time of the epoch (training and evaluation).
    pub seconds: f64,
}

/// Progress within training, reported after every batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Epoch number, from 1.
    pub epoch: usize,
    /// Epochs to reach.
    pub epochs: usize,
    /// Batches done in this epoch, from 1.
    pub batch: usize,
    /// Batches per epoch.
    pub batches: usize,
    /// Mean loss per episode over this epoch's batches so far.
    pub loss: f64,
}

/// Serialises a non-finite `f64` as `null` (JSON has no NaN) and reads `null` back as NaN.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() { s.serialize_f64(*v) } else { s.serialize_none() }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}
