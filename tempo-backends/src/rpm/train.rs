//! Training the RPM in burn (`docs/MONITOR.md`, "Training objective"), in memory.
//!
//! The loss of a batch is the mean over its episodes of
//! `BCE(v, y) + smooth * mean |(v_t - v_{t-1}) - (y_t - y_{t-1})| + hcr * mean (v_t^masked - v_t)^2`:
//! BCE is computed from the logits (`max(x, 0) - x y + log(1 + exp(-|x|))`), the smoothness term
//! runs over the consecutive decisions of each episode, and the HCR pass zeroes each decision's
//! features with probability `hcr_p` (same `v_prev` as the unmasked pass) and is compared with
//! the detached unmasked estimate. At each decision after the first, `v_prev` is the label
//! `y_{t-1}` with probability `teacher_forcing`, else the network's own previous estimate,
//! detached. Adam (`beta = (0.9, 0.999)`, `eps = 1e-8`, as `torch.optim.Adam`) at a constant `lr`.
//!
//! Every random choice comes from ChaCha8 streams of `seed`: stream 0 initialises the weights,
//! stream `1 + e` shuffles epoch `e` (0-based) and draws its teacher-forcing and masking choices,
//! so a run resumed from a checkpoint continues exactly as the uninterrupted run would have.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result, pearson};

use super::config::RpmConfig;
use super::network::{Rpm, SeqBatch, SeqControl, SeqOutput, check_episode};
use super::step::BurnRpmStep;
use super::{BURN_FILE, SAFETENSORS_FILE, burn_device, weights};
use crate::runtime::BurnDevice;

/// One decision of a demonstration episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// Observation features `[F]`.
    pub features: Vec<f32>,
    /// The candidate slice, `n_t * A` values in env units, row-major.
    pub slice: Vec<f32>,
    /// Actions in the slice, `1..=n_max`.
    pub n_t: usize,
    /// Decision index within the episode (`pos_emb` takes `min(t, t_max - 1)`).
    pub t: usize,
    /// `y = (u + n_t) / T_ep`, the progress after the slice.
    pub label: f32,
}

/// The decisions of one episode, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSeq {
    /// Task index, `0..T`.
    pub task: usize,
    /// The decisions.
    pub decisions: Vec<Decision>,
}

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

/// A monitor ready for inference: its config and its weights on a device (no autodiff).
#[derive(Debug, Clone)]
pub struct TrainedRpm {
    config: RpmConfig,
    model: Rpm,
    device: BurnDevice,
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

/// Trains a monitor on `train`, reporting each epoch's held-out loss and correlation on
/// `heldout`; calls `on_progress` after every batch.
///
/// With `opts.checkpoint_dir`, a checkpoint (weights, Adam state, reports) is written after each
/// epoch and a run resumes from the checkpoint it finds there (same config required). A NaN or
/// infinite loss stops training with [`Error::NonFinite`] naming the epoch and batch; the last
/// checkpoint is left as it was.
pub fn train(
    cfg: &RpmConfig,
    train: &[EpisodeSeq],
    heldout: &[EpisodeSeq],
    opts: &TrainOptions,
    on_progress: &mut dyn FnMut(Progress),
) -> Result<(TrainedRpm, Vec<EpochReport>)> {
    cfg.validate()?;
    opts.validate()?;
    if train.is_empty() {
        return Err(Error::config(
            "monitor.training.datasets",
            "hold no training episodes; pass at least one",
        ));
    }
    for (which, eps) in [("training", train), ("held-out", heldout)] {
        for (i, ep) in eps.iter().enumerate() {
            check_episode(cfg, ep, i).map_err(|e| match e {
                Error::Shape { what, expected, got, hint } => {
                    Error::Shape { what: format!("{which} {what}"), expected, got, hint }
                }
                other => other,
            })?;
        }
    }
    let inner = burn_device(opts.device)?;
    inner.seed(opts.seed);
    let device = inner.clone().autodiff();
    let mut model = Rpm::new(cfg, opts.seed, &device)?;
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let mut reports = Vec::new();
    if let Some(dir) = &opts.checkpoint_dir
        && let Some(ck) = Checkpoint::load(dir, cfg)?
    {
        (model, optim) = ck.restore(dir, model, optim)?;
        reports = ck.reports;
    }
    let batches = train.len().div_ceil(opts.batch_size);
    for epoch in reports.len()..opts.epochs {
        let start = Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        rng.set_stream(1 + epoch as u64);
        let mut order: Vec<usize> = (0..train.len()).collect();
        order.shuffle(&mut rng);
        let (mut sum, mut seen) = (0.0, 0);
        for (b, ids) in order.chunks(opts.batch_size).enumerate() {
            let eps: Vec<&EpisodeSeq> = ids.iter().map(|&i| &train[i]).collect();
            let batch = SeqBatch::new(cfg, &eps)?;
            let teacher: Vec<bool> = (0..batch.n).map(|_| rng.random_bool(opts.teacher_forcing)).collect();
            let keep: Vec<bool> = (0..batch.n).map(|_| !rng.random_bool(opts.hcr_p)).collect();
            let control = SeqControl { teacher: Some(teacher), keep: (opts.hcr > 0.0).then_some(keep) };
            let loss = objective(&model, &batch, &control, opts, &device);
            let value = loss.clone().into_scalar::<f32>() as f64;
            if !value.is_finite() {
                let kept = match (&opts.checkpoint_dir, epoch) {
                    (None, _) => "no checkpoint_dir was set, so nothing was saved".to_owned(),
                    (Some(dir), 0) => format!("no checkpoint had been written to {} yet", dir.display()),
                    (Some(dir), e) => {
                        format!("the last good checkpoint (epoch {e}) in {} was kept", dir.display())
                    }
                };
                return Err(Error::NonFinite {
                    what: format!(
                        "the training loss at epoch {} of {}, batch {} of {batches} ({kept})",
                        epoch + 1,
                        opts.epochs,
                        b + 1
                    ),
                    index: 0,
                    value: value as f32,
                });
            }
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(opts.lr, model, grads);
            sum += value * ids.len() as f64;
            seen += ids.len();
            on_progress(Progress {
                epoch: epoch + 1,
                epochs: opts.epochs,
                batch: b + 1,
                batches,
                loss: sum / seen as f64,
            });
        }
        let (heldout_loss, heldout_corr) = evaluate(&model.valid(), cfg, heldout, opts)?;
        reports.push(EpochReport {
            epoch: epoch + 1,
            train_loss: sum / seen as f64,
            heldout_loss,
            heldout_corr,
            seconds: start.elapsed().as_secs_f64(),
        });
        if let Some(dir) = &opts.checkpoint_dir {
            Checkpoint::save(dir, cfg, opts.seed, &model, &optim, &reports)?;
        }
    }
    Ok((TrainedRpm { config: *cfg, model: model.valid(), device: opts.device }, reports))
}

/// The batch's loss (mean over its episodes), `[1]`.
fn objective(
    model: &Rpm,
    batch: &SeqBatch,
    control: &SeqControl,
    opts: &TrainOptions,
    device: &Device,
) -> Tensor<1> {
    batch_loss(model.forward_sequence(batch, control), batch, opts, device)
}

/// The loss of a batch's logits (`docs/MONITOR.md`), `[1]`.
fn batch_loss(out: SeqOutput, batch: &SeqBatch, opts: &TrainOptions, device: &Device) -> Tensor<1> {
    let n = batch.n;
    let episodes = batch.lens.len() as f32;
    let host = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v.clone(), [v.len()]), device);
    // Row r of sorted episode j weighs 1 / (len_j * B): a mean per episode, then over episodes.
    let mut w = vec![0.0; n];
    for (&k, &off) in batch.ks.iter().zip(&batch.offsets) {
        for j in 0..k {
            w[off + j] = 1.0 / (batch.lens[j] as f32 * episodes);
        }
    }
    let w = host(w);
    let x = out.logits;
    let y = host(batch.labels.clone());
    let bce = relu(x.clone()) - x.clone() * y + x.clone().abs().neg().exp().log1p();
    let mut loss = (bce * w.clone()).sum();
    let v = sigmoid(x);
    if opts.smooth > 0.0 && batch.ks.len() > 1 {
        let (mut cur, mut prev, mut dy, mut wp) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for l in 1..batch.ks.len() {
            for j in 0..batch.ks[l] {
                let (c, p) = (batch.offsets[l] + j, batch.offsets[l - 1] + j);
                cur.push(c as i64);
                prev.push(p as i64);
                dy.push(batch.labels[c] - batch.labels[p]);
                wp.push(1.0 / ((batch.lens[j] - 1) as f32 * episodes));
            }
        }
        let int = |v: Vec<i64>| Tensor::<1, Int>::from_data(TensorData::new(v.clone(), [v.len()]), device);
        let dv = v.clone().select(0, int(cur)) - v.clone().select(0, int(prev));
        let smooth = ((dv - host(dy)).abs() * host(wp)).sum();
        loss = loss + smooth.mul_scalar(opts.smooth);
    }
    if let Some(masked) = out.masked_logits {
        let gap = sigmoid(masked) - v.detach();
        loss = loss + (gap.clone() * gap * w).sum().mul_scalar(opts.hcr);
    }
    loss
}

/// Held-out loss per episode and Pearson correlation over decisions, autoregressively.
fn evaluate(model: &Rpm, cfg: &RpmConfig, heldout: &[EpisodeSeq], opts: &TrainOptions) -> Result<(f64, f64)> {
    if heldout.is_empty() {
        return Ok((f64::NAN, f64::NAN));
    }
    let (mut loss, mut preds, mut labels) = (0.0, Vec::new(), Vec::new());
    for chunk in heldout.chunks(opts.batch_size) {
        let refs: Vec<&EpisodeSeq> = chunk.iter().collect();
        let batch = SeqBatch::new(cfg, &refs)?;
        let logits = model.forward_sequence(&batch, &SeqControl::default()).logits;
        let logits = logits.try_into_vec_as::<f32>().map_err(|e| Error::backend("burn", e))?;
        for (ep, x) in chunk.iter().zip(batch.per_episode(&logits)) {
            let y: Vec<f64> = ep.decisions.iter().map(|d| d.label as f64).collect();
            let x: Vec<f64> = x.into_iter().map(f64::from).collect();
            loss += episode_loss(&x, &y, opts.smooth);
            preds.extend(x.iter().map(|&x| 1.0 / (1.0 + (-x).exp())));
            labels.extend(y);
        }
    }
    Ok((loss / heldout.len() as f64, pearson(&preds, &labels)))
}

/// `BCE + smooth * smooth_term` of one episode from its logits `x` and labels `y`.
fn episode_loss(x: &[f64], y: &[f64], smooth: f64) -> f64 {
    let n = x.len() as f64;
    let bce: f64 =
        x.iter().zip(y).map(|(&x, &y)| x.max(0.0) - x * y + (-x.abs()).exp().ln_1p()).sum::<f64>() / n;
    if x.len() < 2 {
        return bce;
    }
    let v: Vec<f64> = x.iter().map(|&x| 1.0 / (1.0 + (-x).exp())).collect();
    let pairs = (1..v.len()).map(|t| ((v[t] - v[t - 1]) - (y[t] - y[t - 1])).abs()).sum::<f64>() / (n - 1.0);
    bce + smooth * pairs
}

/// The checkpoint file of a checkpoint directory.
const CHECKPOINT_FILE: &str = "checkpoint.json";
/// Its `format`.
const CHECKPOINT_FORMAT: &str = "tempowam-rpm-checkpoint/1";

/// `checkpoint.json`: which epoch files hold the latest good state.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Checkpoint {
    format: String,
    config: RpmConfig,
    /// Epochs done.
    epoch: usize,
    seed: u64,
    /// The model's burn record (with its parameter ids, which key the Adam state).
    model: String,
    /// The Adam state (moments and step counts).
    optimizer: String,
    reports: Vec<EpochReport>,
}

impl Checkpoint {
    /// The checkpoint in `dir`, if any; fails unless it is one of `cfg`.
    fn load(dir: &Path, cfg: &RpmConfig) -> Result<Option<Checkpoint>> {
        let path = dir.join(CHECKPOINT_FILE);
        let bytes = match std::fs::read(&path) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Error::io("cannot read", path, e)),
        };
        let ck: Checkpoint = serde_json::from_slice(&bytes).map_err(|e| {
            Error::model_file(
                &path,
                format!("is not an RPM checkpoint ({e}); delete the directory to start afresh"),
            )
        })?;
        if ck.format != CHECKPOINT_FORMAT || ck.reports.len() != ck.epoch {
            return Err(Error::model_file(
                &path,
                format!("is not a {CHECKPOINT_FORMAT} checkpoint; delete the directory to start afresh"),
            ));
        }
        if ck.config != *cfg {
            let json = |c: &RpmConfig| serde_json::to_string(c).unwrap_or_default();
            return Err(Error::config(
                "monitor.training.checkpoint_dir",
                format!(
                    "{} holds a checkpoint of another monitor config ({}), not of this one ({}); \
                     use another directory or delete it to start afresh",
                    dir.display(),
                    json(&ck.config),
                    json(cfg)
                ),
            ));
        }
        Ok(Some(ck))
    }

    /// Loads the checkpoint's weights and Adam state.
    fn restore(&self, dir: &Path, model: Rpm, optim: ModuleOptimizer) -> Result<(Rpm, ModuleOptimizer)> {
        let (mp, op) = (dir.join(&self.model), dir.join(&self.optimizer));
        let model = model.try_load_file(&mp).map_err(|e| {
            Error::model_file(
                &mp,
                format!(
                    "cannot be loaded as this monitor's weights ({e}); delete the directory to start afresh"
                ),
            )
        })?;
        let optim = optim.load(&op).map_err(|e| {
            Error::model_file(
                &op,
                format!("cannot be loaded as Adam state ({e}); delete the directory to start afresh"),
            )
        })?;
        Ok((model, optim))
    }

    /// Writes the state after `reports.len()` epochs: epoch-numbered weight and Adam files, then
    /// `checkpoint.json` through a temporary file and a rename, then removes older epoch files.
    /// A crash at any point leaves a consistent checkpoint.
    fn save(
        dir: &Path,
        cfg: &RpmConfig,
        seed: u64,
        model: &Rpm,
        optim: &ModuleOptimizer,
        reports: &[EpochReport],
    ) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
        let epoch = reports.len();
        let (model_file, optim_file) =
            (format!("epoch-{epoch:04}.bpk"), format!("epoch-{epoch:04}.adam.bpk"));
        let mp = dir.join(&model_file);
        model
            .clone()
            .save_file(&mp)
            .map_err(|e| Error::model_file(&mp, format!("cannot be written ({e})")))?;
        let op = dir.join(&optim_file);
        optim.save(&op).map_err(|e| Error::model_file(&op, format!("cannot be written ({e})")))?;
        let ck = Checkpoint {
            format: CHECKPOINT_FORMAT.into(),
            config: *cfg,
            epoch,
            seed,
            model: model_file.clone(),
            optimizer: optim_file.clone(),
            reports: reports.to_vec(),
        };
        let json = serde_json::to_vec_pretty(&ck).map_err(|e| Error::backend("burn", e))?;
        weights::write_atomically(&dir.join(CHECKPOINT_FILE), &json)?;
        if let Ok(entries) = std::fs::read_dir(dir) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                if name.starts_with("epoch-")
                    && name.ends_with(".bpk")
                    && name != model_file
                    && name != optim_file
                {
                    let _ = std::fs::remove_file(entry.path());
                }
            }
        }
        Ok(())
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rpm::Core;
    use crate::rpm::network::tests::episodes;

    /// Episodes whose label is the fraction of the episode done after the slice, and whose
    /// features carry the fraction done before it and the slice's share, plus noise.
    fn synthetic(cfg: &RpmConfig, count: usize, seed: u64) -> Vec<EpisodeSeq> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|e| {
                let n_ts: Vec<usize> =
                    (0..rng.random_range(3..9)).map(|_| rng.random_range(1..=cfg.n_max)).collect();
                let total: usize = n_ts.iter().sum();
                let mut u = 0;
                let decisions = n_ts
                    .iter()
                    .enumerate()
                    .map(|(t, &n_t)| {
                        let mut features: Vec<f32> =
                            (0..cfg.feature_dim).map(|_| rng.random::<f32>() - 0.5).collect();
                        features[0] = u as f32 / total as f32;
                        features[1] = n_t as f32 / total as f32;
                        let slice =
                            (0..n_t * cfg.action_dim).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
                        u += n_t;
                        Decision { features, slice, n_t, t, label: u as f32 / total as f32 }
                    })
                    .collect();
                EpisodeSeq { task: e % cfg.tasks, decisions }
            })
            .collect()
    }

    fn cfg() -> RpmConfig {
        RpmConfig::small(4, 2, 2).with_n_max(4).with_t_max(16)
    }

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tempowam-rpm-train-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn the_loss_by_hand() {
        // Logits 0 give v = 0.5 and BCE = ln 2 whatever the label.
        // Episode A, labels [0.5, 1]: BCE ln 2, smooth |(0.5 - 0.5) - (1 - 0.5)| = 0.5.
        // Episode B, label [0.25]: BCE ln 2, no pair.
        // HCR with masked logits ln 3 (v = 0.75): 0.25^2 at every decision.
        let cfg = RpmConfig::small(1, 1, 1).with_n_max(2);
        let dec = |label: f32| Decision { features: vec![0.0], slice: vec![0.0], n_t: 1, t: 0, label };
        let a = EpisodeSeq { task: 0, decisions: vec![dec(0.5), dec(1.0)] };
        let b = EpisodeSeq { task: 0, decisions: vec![dec(0.25)] };
        let batch = SeqBatch::new(&cfg, &[&a, &b]).unwrap();
        let device = Device::flex();
        let out = |masked: Option<f32>| SeqOutput {
            logits: Tensor::zeros([3], &device),
            masked_logits: masked.map(|x| Tensor::full([3], x, &device)),
        };
        let opts = TrainOptions::default();
        let ln2 = std::f64::consts::LN_2;
        let want = ln2 + 0.5 * 0.1 * 0.5;
        let got = batch_loss(out(None), &batch, &opts, &device).into_scalar::<f32>() as f64;
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        let got = batch_loss(out(Some(3f32.ln())), &batch, &opts, &device).into_scalar::<f32>() as f64;
        assert!((got - (want + 0.05 * 0.0625)).abs() < 1e-6, "{got}");
        // The held-out loss is the same formula, per episode on the host.
        let host = (episode_loss(&[0.0, 0.0], &[0.5, 1.0], 0.1) + episode_loss(&[0.0], &[0.25], 0.1)) / 2.0;
        assert!((host - want).abs() < 1e-12);
        // Stable for large logits: BCE(x = 100, y = 1) = 0 and BCE(x = -100, y = 1) = 100.
        assert!(episode_loss(&[100.0], &[1.0], 0.0).abs() < 1e-12);
        assert!((episode_loss(&[-100.0], &[1.0], 0.0) - 100.0).abs() < 1e-9);
    }

    #[test]
    fn training_lowers_the_loss_and_tracks_progress() {
        let cfg = cfg();
        let (train_set, heldout) = (synthetic(&cfg, 40, 1), synthetic(&cfg, 16, 2));
        let opts = TrainOptions { epochs: 8, batch_size: 8, lr: 1e-2, ..TrainOptions::default() };
        let mut calls = Vec::new();
        let start = Instant::now();
        let (model, reports) = train(&cfg, &train_set, &heldout, &opts, &mut |p| calls.push(p)).unwrap();
        let secs = start.elapsed().as_secs_f64();
        let decisions: usize = train_set.iter().map(|e| e.decisions.len()).sum();
        for r in &reports {
            eprintln!("{r:?}");
        }
        eprintln!("{:.0} decisions/s (debug build)", (decisions * opts.epochs) as f64 / secs);
        let batches = train_set.len().div_ceil(opts.batch_size);
        assert_eq!(reports.len(), opts.epochs);
        assert_eq!(calls.len(), opts.epochs * batches);
        let p = calls[batches + 1];
        assert_eq!(p, Progress { epoch: 2, epochs: opts.epochs, batch: 2, batches, loss: p.loss });
        let (first, last) = (&reports[0], reports.last().unwrap());
        assert!(last.train_loss < first.train_loss - 0.02, "{first:?} -> {last:?}");
        assert!(last.heldout_loss < first.heldout_loss, "{first:?} -> {last:?}");
        assert!(last.heldout_corr > 0.9, "{last:?}");
        // The returned model's autoregressive estimates give the reported correlation.
        let (mut v, mut y) = (Vec::new(), Vec::new());
        for ep in &heldout {
            v.extend(predict(&model, ep).unwrap().into_iter().map(f64::from));
            y.extend(ep.decisions.iter().map(|d| d.label as f64));
        }
        assert!((pearson(&v, &y) - last.heldout_corr).abs() < 1e-5);
        // Every parameter group learned, e0 (broadcast over rows) and the embeddings included.
        let (init, trained) = (
            Rpm::new(&cfg, opts.seed, &Device::flex()).unwrap().to_torch().unwrap(),
            model.model().to_torch().unwrap(),
        );
        for (key, t) in &init {
            assert_ne!(t.data, trained[key].data, "{key} did not change");
        }
    }

    #[test]
    fn every_compiled_device_trains_like_flex() {
        // The same seeded run on each CPU backend and, with `burn-wgpu`, on wgpu (lavapipe when no
        // GPU is present): same per-epoch losses within float tolerance.
        let cfg = cfg();
        let (train_set, heldout) = (synthetic(&cfg, 12, 4), synthetic(&cfg, 4, 5));
        let mut devices = vec![BurnDevice::Flex, BurnDevice::Ndarray];
        if cfg!(feature = "burn-wgpu") {
            devices.push(BurnDevice::Wgpu);
        }
        let run = |device: BurnDevice| {
            let opts = TrainOptions { epochs: 2, batch_size: 4, lr: 1e-3, device, ..TrainOptions::default() };
            train(&cfg, &train_set, &heldout, &opts, &mut |_| {}).unwrap().1
        };
        let want = run(BurnDevice::Flex);
        for device in &devices[1..] {
            let got = run(*device);
            for (a, b) in want.iter().zip(&got) {
                for (x, y) in [(a.train_loss, b.train_loss), (a.heldout_loss, b.heldout_loss)] {
                    assert!((x - y).abs() < 1e-4, "{device:?}: {a:?} vs {b:?}");
                }
            }
        }
    }

    #[test]
    fn ablations_train_and_the_seed_fixes_the_result() {
        let cfg = cfg();
        let data = synthetic(&cfg, 8, 3);
        let run =
            |cfg: &RpmConfig, opts: &TrainOptions| train(cfg, &data, &data[..4], opts, &mut |_| {}).unwrap();
        let base = TrainOptions { epochs: 1, batch_size: 4, ..TrainOptions::default() };
        let a = run(&cfg, &base);
        let b = run(&cfg, &base);
        assert_eq!(a.0.model().to_torch().unwrap(), b.0.model().to_torch().unwrap());
        assert_eq!(
            a.1.iter().map(|r| r.train_loss).collect::<Vec<_>>(),
            b.1.iter().map(|r| r.train_loss).collect::<Vec<_>>()
        );
        let other = run(&cfg, &TrainOptions { seed: 1, ..base.clone() });
        assert_ne!(other.0.model().to_torch().unwrap(), a.0.model().to_torch().unwrap());
        for opts in [
            TrainOptions { teacher_forcing: 0.0, ..base.clone() },
            TrainOptions { teacher_forcing: 1.0, ..base.clone() },
            TrainOptions { hcr: 0.0, ..base.clone() },
            TrainOptions { smooth: 0.0, ..base.clone() },
        ] {
            let (_, reports) = run(&cfg, &opts);
            assert!(
                reports.iter().all(|r| r.train_loss.is_finite() && r.heldout_corr.is_finite()),
                "{opts:?}"
            );
        }
        let (lstm, reports) = run(&cfg.with_core(Core::Lstm), &base);
        assert_eq!(lstm.config().state_dim(), 64);
        assert!(reports[0].train_loss.is_finite());
    }

    #[test]
    fn a_nan_feature_stops_training_and_keeps_the_checkpoint() {
        let cfg = cfg();
        let mut data = synthetic(&cfg, 8, 4);
        let dir = tmp("nan");
        let opts = TrainOptions {
            epochs: 1,
            batch_size: 4,
            checkpoint_dir: Some(dir.clone()),
            ..TrainOptions::default()
        };
        let (_, reports) = train(&cfg, &data, &[], &opts, &mut |_| {}).unwrap();
        assert!(reports[0].heldout_loss.is_nan() && reports[0].heldout_corr.is_nan());
        let before = std::fs::read(dir.join(CHECKPOINT_FILE)).unwrap();
        data[5].decisions[1].features[2] = f32::NAN;
        let opts = TrainOptions { epochs: 2, ..opts };
        let e = train(&cfg, &data, &[], &opts, &mut |_| {}).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, Error::NonFinite { .. }), "{msg}");
        assert!(msg.contains("the training loss at epoch 2 of 2, batch"), "{msg}");
        assert!(msg.contains("the last good checkpoint (epoch 1)"), "{msg}");
        assert_eq!(std::fs::read(dir.join(CHECKPOINT_FILE)).unwrap(), before);
        let opts = TrainOptions { checkpoint_dir: None, ..opts };
        let msg = train(&cfg, &data, &[], &opts, &mut |_| {}).unwrap_err().to_string();
        assert!(msg.contains("at epoch 1 of 2") && msg.contains("no checkpoint_dir was set"), "{msg}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_resumed_run_continues_at_the_next_epoch_as_if_uninterrupted() {
        let cfg = cfg();
        let (data, heldout) = (synthetic(&cfg, 10, 5), synthetic(&cfg, 3, 6));
        let dir = tmp("resume");
        let opts = TrainOptions {
            epochs: 2,
            batch_size: 4,
            checkpoint_dir: Some(dir.clone()),
            ..TrainOptions::default()
        };
        let (_, first) = train(&cfg, &data, &heldout, &opts, &mut |_| {}).unwrap();
        let mut epochs_run = Vec::new();
        let opts3 = TrainOptions { epochs: 3, ..opts.clone() };
        let (resumed, reports) =
            train(&cfg, &data, &heldout, &opts3, &mut |p| epochs_run.push(p.epoch)).unwrap();
        assert_eq!(epochs_run, [3, 3, 3]);
        assert_eq!(reports.len(), 3);
        assert_eq!(&reports[..2], &first[..]);
        let names: Vec<String> =
            std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        let mut names = names;
        names.sort();
        assert_eq!(names, ["checkpoint.json", "epoch-0003.adam.bpk", "epoch-0003.bpk"]);
        // The same three epochs without a break: the same weights (Adam state and RNG restored).
        let straight = train(
            &cfg,
            &data,
            &heldout,
            &TrainOptions { checkpoint_dir: None, ..opts3.clone() },
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(
            straight.1.iter().map(|r| r.train_loss).collect::<Vec<_>>(),
            reports.iter().map(|r| r.train_loss).collect::<Vec<_>>()
        );
        let (a, b) = (straight.0.model().to_torch().unwrap(), resumed.model().to_torch().unwrap());
        let diff = a
            .iter()
            .map(|(k, t)| t.data.iter().zip(&b[k].data).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max))
            .fold(0.0, f32::max);
        assert!(diff <= 1e-6, "{diff:e}");
        // A finished run returns at once; another config is refused.
        let mut calls = 0;
        let (_, again) = train(&cfg, &data, &heldout, &opts3, &mut |_| calls += 1).unwrap();
        assert_eq!((calls, again.len()), (0, 3));
        let e = train(&cfg.with_hh(16), &data, &heldout, &opts3, &mut |_| {}).unwrap_err().to_string();
        assert!(e.contains("holds a checkpoint of another monitor config"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_options_and_data_are_refused() {
        let cfg = cfg();
        let data = synthetic(&cfg, 2, 7);
        let run = |opts: TrainOptions, data: &[EpisodeSeq]| {
            train(&cfg, data, &[], &opts, &mut |_| {}).unwrap_err().to_string()
        };
        let e = run(TrainOptions { teacher_forcing: 1.5, ..TrainOptions::default() }, &data);
        assert!(e.contains("`monitor.training.teacher_forcing` is 1.5"), "{e}");
        let e = run(TrainOptions { batch_size: 0, ..TrainOptions::default() }, &data);
        assert!(e.contains("`monitor.training.batch_size` is 0"), "{e}");
        let e = run(TrainOptions::default(), &[]);
        assert!(e.contains("no training episodes"), "{e}");
        let mut bad = data.clone();
        bad[1].decisions[0].features.pop();
        let e = run(TrainOptions::default(), &bad);
        assert!(e.contains("training features of episode 1, decision 0"), "{e}");
        let eps = episodes(&cfg, &[1]);
        let e = train(
            &cfg,
            &data,
            &[EpisodeSeq { task: 5, ..eps[0].clone() }],
            &TrainOptions::default(),
            &mut |_| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("held-out task index of episode 0"), "{e}");
    }
}
