//! The held-out half of `tempo monitor diagnose precision`: on the demonstrations training held out
//! (every [`HELDOUT_EVERY`]-th episode of the card's training datasets, at the decision points
//! calibration uses, every slice accepted), the fp32 step graph and the reduced one are asked the
//! same decisions (the same features, slice and `v_prev`: fp32's previous estimate; each carries
//! its own state), and each estimate is turned into TempoWAM's decision with the calibration file's
//! `kappa_task` and `T_bar`, `delta' = 1`, the default rate span, floor and threshold.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tempo_adapters::dataset;
use tempo_backends::{Graph, MonitorCard, Precision, Runtime, RuntimeOptions, open_monitor_step};
use tempo_core::{AepRate, RateContext, RateRule, TempoConfig};

use super::calibrate::task_id;
use super::precision::Agreement;
use super::replay::Replay;
use super::schedule::schedule;
use super::sequences::episode_sequence;
use super::train::HELDOUT_EVERY;

/// The held-out agreement, over every decision and per task.
#[derive(Debug, Clone, Serialize)]
pub struct HeldoutAgreement {
    /// The datasets, in the training order.
    pub datasets: Vec<PathBuf>,
    /// Held-out demonstrations replayed.
    pub episodes: usize,
    /// Over every decision.
    pub agreement: Agreement,
    /// Max |v_reduced - v_fp32| over every decision.
    pub max_abs_diff: f32,
    /// Decisions whose fp32 calibrated ratio lies within [`NEAR`] of the threshold.
    pub near_threshold: usize,
    /// |fp32's calibrated ratio - threshold| of the decisions the two precisions make differently:
    /// median and max (0 when none differ). A flip needs fp32's ratio that close to the threshold.
    pub flipped_margin_p50: f32,
    /// See `flipped_margin_p50`.
    pub flipped_margin_max: f32,
    /// Per task id.
    pub tasks: BTreeMap<String, Agreement>,
}

/// The band around the threshold that [`HeldoutAgreement::near_threshold`] counts.
pub const NEAR: f32 = 0.05;

/// The runtime that runs `p` unless the command names one (fp32 and int8 on ort, bf16 on tch).
fn default_runtime(p: Precision) -> Runtime {
    if p == Precision::Bf16 { Runtime::Tch } else { Runtime::Ort }
}

/// Replays the held-out demonstrations of the card's training datasets with both precisions.
pub fn run(
    monitor: &Path,
    calibration: &Path,
    precision: Precision,
    runtime: Option<Runtime>,
    cache: &Path,
) -> anyhow::Result<HeldoutAgreement> {
    let mut replay = Replay::open(monitor, None, None, "burn")?;
    let card = MonitorCard::load(monitor)?;
    let cal = super::Calibration::load(calibration, &card)?;
    let open = |p: Precision, r: Runtime| -> anyhow::Result<Box<dyn Graph>> {
        Ok(open_monitor_step(&card.clone().with_precision(p), r, RuntimeOptions::default())?)
    };
    let mut fp32 = open(Precision::Fp32, default_runtime(Precision::Fp32))?;
    let mut reduced = open(precision, runtime.unwrap_or_else(|| default_runtime(precision)))?;
    let tempo = TempoConfig::default();
    let rule = AepRate { floor: tempo.rho_floor, span: tempo.rate_span };
    let datasets: Vec<PathBuf> = card.training["datasets"]
        .as_array()
        .map(|a| a.iter().filter_map(|d| d.as_str().map(PathBuf::from)).collect())
        .unwrap_or_default();
    anyhow::ensure!(!datasets.is_empty(), "the monitor card names no training datasets");
    let mut out = HeldoutAgreement {
        datasets: datasets.clone(),
        episodes: 0,
        agreement: Agreement::default(),
        max_abs_diff: 0.0,
        near_threshold: 0,
        flipped_margin_p50: 0.0,
        flipped_margin_max: 0.0,
        tasks: BTreeMap::new(),
    };
    let mut flipped_margins = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut counter = 0;
    for dir in &datasets {
        let data = dataset::read(dir).with_context(|| {
            format!(
                "cannot read dataset {} (record it with `tempo demos` first, docs/MONITOR.md)",
                dir.display()
            )
        })?;
        let features = replay.features(&data, dir, cache, false)?;
        let a_dim = data.meta.action_dim();
        for (e, ep) in data.episodes.iter().enumerate() {
            let held = counter % HELDOUT_EVERY == HELDOUT_EVERY - 1;
            counter += 1;
            if !held {
                continue;
            }
            let instruction = &data.meta.tasks[ep.task_index];
            let (id, _) = task_id(instruction);
            let (kappa, t_bar) = cal.tasks.get(&id).map_or((1.0, f32::NAN), |c| (c.kappa, c.t_bar));
            let len = ep.actions.len() / a_dim;
            let t_bar = if t_bar.is_finite() { t_bar } else { len as f32 };
            let task = card.task_index(instruction)?;
            let s = &replay.spacing;
            let points = schedule(len, s.horizon, s.n_p, 0.0, &mut rng);
            let (seq, _) = episode_sequence(&data, &features, e, task, s, &mut rng);
            out.episodes += 1;
            let per_task = out.tasks.entry(id).or_default();
            let (mut state_a, mut state_b) = (vec![0.0; card.state_dim()], vec![0.0; card.state_dim()]);
            let (mut v_prev, mut u_ref) = (None, 0);
            for (d, p) in seq.decisions.iter().zip(&points) {
                let a = fp32.run(&d.step_input(task, v_prev, state_a.clone()).tensors(&card.config))?;
                let b = reduced.run(&d.step_input(task, v_prev, state_b.clone()).tensors(&card.config))?;
                let (va, vb) = (a[0].data[0], b[0].data[0]);
                out.max_abs_diff = out.max_abs_diff.max((va - vb).abs());
                let ratio = |v_t: f32| {
                    let cx =
                        RateContext { v_prev: v_prev.unwrap_or(0.0), v_t, n_t: d.n_t, u: p.u, u_ref, t_bar };
                    rule.rates(&cx).raw_ratio / kappa
                };
                let ra = ratio(va);
                let margin = (ra - tempo.threshold).abs();
                let (ca, cb) = (ra >= tempo.threshold, ratio(vb) >= tempo.threshold);
                out.near_threshold += (margin < NEAR) as usize;
                if ca != cb {
                    flipped_margins.push(margin);
                }
                let one = Agreement {
                    decisions: 1,
                    same: (ca == cb) as usize,
                    continue_to_replan: (ca && !cb) as usize,
                    replan_to_continue: (!ca && cb) as usize,
                    recompute_mismatch: 0,
                };
                per_task.add(&one);
                out.agreement.add(&one);
                state_a.clone_from(&a[1].data);
                state_b.clone_from(&b[1].data);
                v_prev = Some(va);
                u_ref = p.u + p.n_t;
            }
        }
    }
    anyhow::ensure!(out.episodes > 0, "no held-out demonstration in {datasets:?}");
    flipped_margins.sort_by(f32::total_cmp);
    if let Some(&max) = flipped_margins.last() {
        out.flipped_margin_max = max;
        out.flipped_margin_p50 = flipped_margins[(flipped_margins.len() - 1) / 2];
    }
    Ok(out)
}
