//! Training the RPM in burn (`docs/MONITOR.md`, "Training objective"), in memory.
//!
//! Each batch minimises the loss of `loss.rs`. At each decision after the first, `v_prev`
//! is the label `y_{t-1}` with probability `teacher_forcing`, else the network's own previous
//! estimate, detached; the HCR pass zeroes each decision's features with probability `hcr_p`
//! (same `v_prev` as the unmasked pass). Adam (`beta = (0.9, 0.999)`, `eps = 1e-8`, as
//! `torch.optim.Adam`) at a constant `lr`.
//!
//! Every random choice comes from ChaCha8 streams of `seed`: stream 0 initialises the weights,
//! stream `1 + e` shuffles epoch `e` (0-based) and draws its teacher-forcing and masking choices,
//! so a run resumed from a checkpoint continues exactly as the uninterrupted run would have.

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tempo_core::{Error, Result, pearson};

use super::burn_device;
use super::checkpoint::Checkpoint;
use super::config::RpmConfig;
use super::data::{EpisodeSeq, SeqBatch, check_episode};
use super::loss::{episode_loss, objective};
use super::model::{Rpm, SeqControl};
use super::options::{EpochReport, Progress, TrainOptions};
use super::trained::TrainedRpm;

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

#[cfg(test)]
mod tests {

    use burn::prelude::*;

    use super::super::checkpoint::CHECKPOINT_FILE;
    use super::*;
    use crate::rpm::Core;
    use crate::rpm::data::tests::episodes;
    use crate::rpm::{Decision, predict};
    use crate::runtime::BurnDevice;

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
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("x");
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
    }

    #[test]
    fn a_resumed_run_continues_at_the_next_epoch_as_if_uninterrupted() {
        let cfg = cfg();
        let (data, heldout) = (synthetic(&cfg, 10, 5), synthetic(&cfg, 3, 6));
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("x");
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
        // A flipped byte in the saved weights is refused on resume.
        let weights = dir.join("epoch-0003.bpk");
        let mut bytes = std::fs::read(&weights).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x01;
        std::fs::write(&weights, bytes).unwrap();
        let opts4 = TrainOptions { epochs: 4, ..opts3 };
        let e = train(&cfg, &data, &heldout, &opts4, &mut |_| {}).unwrap_err().to_string();
        assert!(e.contains("epoch-0003.bpk") && e.contains("damaged or replaced"), "{e}");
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
