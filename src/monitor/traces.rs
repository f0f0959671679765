//! `tempo monitor diagnose traces`: the monitor's progress estimates on the demonstrations it was
//! held out from, against their labels `u / T_ep` (JSON per task and a PNG with the first held-out
//! demonstration of every task). The held-out episodes are those training set aside: every
//! [`HELDOUT_EVERY`]-th episode over the card's training datasets, in their order.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, ensure};
use serde::Serialize;
use tempo_adapters::dataset;
use tempo_core::pearson;

use super::calibrate::task_id;
use super::replay::Replay;
use super::train::HELDOUT_EVERY;
use crate::output::write_json;
use crate::plot::{Series, progress_chart};

/// One held-out demonstration's trace.
#[derive(Debug, Clone, Serialize)]
pub struct Trace {
    /// Dataset folder.
    pub dataset: PathBuf,
    /// Episode index in it.
    pub episode: usize,
    /// Its length `T_ep`.
    pub len: usize,
    /// `(u / T_ep, v_t)` per decision.
    pub points: Vec<(f64, f64)>,
}

/// One task's traces and how closely they follow the labels.
#[derive(Debug, Clone, Serialize)]
pub struct TaskTraces {
    /// Pearson correlation of `v_t` with `u / T_ep` over every decision of the task.
    pub corr: f64,
    /// Mean `|v_t - u / T_ep|`.
    pub mean_abs_error: f64,
    /// Per held-out demonstration.
    pub traces: Vec<Trace>,
}

/// What `traces.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct TracesReport {
    /// Monitor name.
    pub monitor: String,
    /// The datasets, in the training order.
    pub datasets: Vec<PathBuf>,
    /// Over every task.
    pub corr: f64,
    /// Per task id.
    pub tasks: BTreeMap<String, TaskTraces>,
}

/// The training datasets the card records (`training.datasets`).
fn training_datasets(card: &tempo_backends::MonitorCard) -> Vec<PathBuf> {
    card.training["datasets"]
        .as_array()
        .map(|a| a.iter().filter_map(|d| d.as_str().map(PathBuf::from)).collect())
        .unwrap_or_default()
}

/// Replays the held-out demonstrations of `datasets` (default: the card's training datasets) and
/// writes `out/traces.json` and `out/traces.png`.
pub fn run(
    monitor: &Path,
    datasets: &[PathBuf],
    encoder_runtime: &str,
    out: &Path,
    cache: &Path,
    progress: bool,
) -> anyhow::Result<TracesReport> {
    let mut replay = Replay::open(monitor, None, None, encoder_runtime)?;
    let datasets = if datasets.is_empty() { training_datasets(&replay.card) } else { datasets.to_vec() };
    ensure!(
        !datasets.is_empty(),
        "the monitor card names no training datasets: give them with --dataset, in the order training used"
    );
    let mut per_task: BTreeMap<String, Vec<Trace>> = BTreeMap::new();
    let mut counter = 0;
    for dir in &datasets {
        let data = dataset::read(dir).with_context(|| {
            format!("cannot read dataset {} (record it with `tempo demos` first)", dir.display())
        })?;
        let features = replay.features(&data, dir, cache, progress)?;
        for (e, ep) in data.episodes.iter().enumerate() {
            let held = counter % HELDOUT_EVERY == HELDOUT_EVERY - 1;
            counter += 1;
            if !held {
                continue;
            }
            let len = ep.actions.len() / data.meta.action_dim();
            let points: Vec<(f64, f64)> = replay
                .episode(&data, &features, e)?
                .into_iter()
                .map(|(u, v)| (u as f64 / len as f64, v as f64))
                .collect();
            if !points.is_empty() {
                let (id, _) = task_id(&data.meta.tasks[ep.task_index]);
                per_task.entry(id).or_default().push(Trace { dataset: dir.clone(), episode: e, len, points });
            }
        }
    }
    ensure!(!per_task.is_empty(), "no held-out demonstration gave a decision");
    let stats = |traces: &[&Trace]| {
        let (y, v): (Vec<f64>, Vec<f64>) = traces.iter().flat_map(|t| t.points.iter().copied()).unzip();
        let mae = y.iter().zip(&v).map(|(y, v)| (v - y).abs()).sum::<f64>() / y.len() as f64;
        (pearson(&v, &y), mae)
    };
    let all: Vec<&Trace> = per_task.values().flatten().collect();
    let (corr, _) = stats(&all);
    let tasks = per_task
        .into_iter()
        .map(|(id, traces)| {
            let (corr, mean_abs_error) = stats(&traces.iter().collect::<Vec<_>>());
            (id, TaskTraces { corr, mean_abs_error, traces })
        })
        .collect();
    let report = TracesReport { monitor: replay.card.name.clone(), datasets, corr, tasks };
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    write_json(&out.join("traces.json"), &report)?;
    let series = report
        .tasks
        .iter()
        .map(|(id, t)| Series {
            label: format!("{id} (episode {})", t.traces[0].episode),
            points: t.traces[0].points.clone(),
            dashed: false,
        })
        .collect();
    progress_chart(
        &out.join("traces.png"),
        &format!("{}: held-out demonstrations (corr {:.3})", report.monitor, report.corr),
        series,
    )?;
    Ok(report)
}
