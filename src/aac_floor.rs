//! `tempo diagnose aac-floor`: AAC's motion threshold `move_th` in TempoBench's action units,
//! chosen once on expert demonstrations (BASELINES.md: the threshold depends on the action units
//! and does not carry over between robots).
//!
//! The rule: `move_th` is the median, over every full chunk window of the demonstrations, of the
//! motion magnitude `m_k*` the expert's own actions reach in the first `k* = round(fraction * H)`
//! steps (the floor's formula, [`motion_magnitudes`]). With the default quarter of a chunk the
//! floor lets AAC stop early only once a sample has moved about as much as the expert moves in a
//! quarter of a chunk; slower chunks (fine, contact-rich motion) are executed further. The report
//! also gives the floor `xi` the chosen value and any `--compare` values put on the same windows.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, ensure};
use serde::Serialize;
use tempo_adapters::dataset;
use tempo_core::quantile::nearest_rank;
use tempo_core::scheme::{motion_floor, motion_magnitudes};
use tempo_core::{AacParams, ActionChunk};

use crate::output::{Table, write_json};

/// What the command takes.
#[derive(Debug, Clone, Serialize)]
pub struct FloorArgs {
    /// Demonstration datasets.
    pub datasets: Vec<PathBuf>,
    /// Chunk size `H` of the backbone AAC runs on.
    pub horizon: usize,
    /// `k* / H`.
    pub fraction: f64,
    /// A window starts every `stride` frames.
    pub stride: usize,
    /// Other thresholds to report the floor for (for example the code's default 3.0).
    pub compare: Vec<f32>,
    /// Action groups and weights (`move_th` is ignored).
    pub params: AacParams,
}

/// Quantiles 10 / 50 / 90 %.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quantiles {
    /// 10 %.
    pub p10: f64,
    /// Median.
    pub p50: f64,
    /// 90 %.
    pub p90: f64,
}

impl Quantiles {
    /// Of `v` (sorted in place; empty gives NaN), nearest rank.
    pub fn of(v: &mut [f64]) -> Self {
        v.sort_by(f64::total_cmp);
        Quantiles { p10: nearest_rank(v, 0.1), p50: nearest_rank(v, 0.5), p90: nearest_rank(v, 0.9) }
    }
}

/// The floor at one threshold.
#[derive(Debug, Clone, Serialize)]
pub struct FloorAt {
    /// `move_th`.
    pub move_th: f32,
    /// `xi` over every window.
    pub xi: Quantiles,
    /// Median `xi` per task.
    pub xi_median_per_task: BTreeMap<String, f64>,
}

/// `aac_floor.json`.
#[derive(Debug, Clone, Serialize)]
pub struct FloorReport {
    /// The arguments.
    pub args: FloorArgs,
    /// `k*`.
    pub k: usize,
    /// Windows measured.
    pub windows: usize,
    /// `m_k*` over the windows.
    pub magnitude: Quantiles,
    /// The chosen threshold (the median of `m_k*`).
    pub move_th: f32,
    /// The floor at the chosen value, then at each `--compare` value.
    pub floors: Vec<FloorAt>,
}

/// Measures every window and writes `out` (JSON).
pub fn run(a: &FloorArgs, out: &std::path::Path) -> anyhow::Result<FloorReport> {
    ensure!(!a.datasets.is_empty(), "give at least one --dataset");
    ensure!(a.horizon >= 2, "--horizon {} must be at least 2", a.horizon);
    ensure!(a.fraction > 0.0 && a.fraction <= 1.0, "--fraction {} must be in (0, 1]", a.fraction);
    ensure!(a.stride >= 1, "--stride must be at least 1");
    a.params.validate("aac")?;
    let k = ((a.fraction * a.horizon as f64).round() as usize).clamp(1, a.horizon);
    // Per window: its task and its chunk.
    let mut windows: Vec<(String, ActionChunk)> = Vec::new();
    for dir in &a.datasets {
        let data = dataset::read(dir).with_context(|| {
            format!("cannot read dataset {} (record it with `tempo demos` first)", dir.display())
        })?;
        let dim = data.meta.action_dim();
        let largest = a.params.translation.iter().chain(&a.params.rotation).chain(&a.params.gripper).max();
        if let Some(&d) = largest {
            ensure!(d < dim, "{}: actions have {dim} values, the AAC groups name dim {d}", dir.display());
        }
        for ep in &data.episodes {
            let len = ep.actions.len() / dim;
            let task = crate::monitor::calibrate::task_id(&data.meta.tasks[ep.task_index]).0;
            for u in (0..len.saturating_sub(a.horizon - 1)).step_by(a.stride) {
                let rows = ep.actions[u * dim..(u + a.horizon) * dim].to_vec();
                windows.push((task.clone(), ActionChunk::new(rows, a.horizon, dim)?));
            }
        }
    }
    ensure!(!windows.is_empty(), "no demonstration is {} steps long: lower --horizon", a.horizon);
    let mut m: Vec<f64> = windows.iter().map(|(_, c)| motion_magnitudes(c, &a.params)[k - 1]).collect();
    let magnitude = Quantiles::of(&mut m);
    let move_th = magnitude.p50 as f32;
    let floors = std::iter::once(move_th)
        .chain(a.compare.iter().copied())
        .map(|th| {
            let p = AacParams { move_th: th, ..a.params.clone() };
            let mut per_task: BTreeMap<String, Vec<f64>> = BTreeMap::new();
            let mut all = Vec::with_capacity(windows.len());
            for (task, c) in &windows {
                let xi = motion_floor(c, &p) as f64;
                per_task.entry(task.clone()).or_default().push(xi);
                all.push(xi);
            }
            FloorAt {
                move_th: th,
                xi: Quantiles::of(&mut all),
                xi_median_per_task: per_task
                    .into_iter()
                    .map(|(t, mut v)| (t, Quantiles::of(&mut v).p50))
                    .collect(),
            }
        })
        .collect();
    let report = FloorReport { args: a.clone(), k, windows: windows.len(), magnitude, move_th, floors };
    write_json(out, &report)?;
    Ok(report)
}

impl FloorReport {
    /// Markdown: the chosen value and the floor per task at each threshold.
    pub fn to_markdown(&self) -> String {
        let mut s = format!(
            "move_th = {:.3} (median m_{} over {} windows of {} steps; m_{} quantiles 10/50/90 %: {:.3} / {:.3} / {:.3})\n\n",
            self.move_th,
            self.k,
            self.windows,
            self.args.horizon,
            self.k,
            self.magnitude.p10,
            self.magnitude.p50,
            self.magnitude.p90
        );
        let thresholds: Vec<String> =
            self.floors.iter().map(|f| format!("median xi at {:.3}", f.move_th)).collect();
        let mut t = Table::left_right(&["task"], &thresholds);
        for task in self.floors[0].xi_median_per_task.keys() {
            t.row(
                std::iter::once(task.clone())
                    .chain(self.floors.iter().map(|f| f.xi_median_per_task[task].to_string())),
            );
        }
        t.row(
            std::iter::once("all (10 / 50 / 90 %)".to_string())
                .chain(self.floors.iter().map(|f| format!("{} / {} / {}", f.xi.p10, f.xi.p50, f.xi.p90))),
        );
        s.push_str(&t.finish());
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        // 11 values 0..=10: ranks 1, 5 and 9.
        let mut v: Vec<f64> = (0..=10).rev().map(f64::from).collect();
        assert_eq!(Quantiles::of(&mut v), Quantiles { p10: 1.0, p50: 5.0, p90: 9.0 });
        assert!(Quantiles::of(&mut []).p50.is_nan());
    }
}
