//! How closely the monitor tracks progress on WAM rollouts: `v_t` against its label
//! `min(u + n_t, T_ep) / T_ep` over the successful episodes of every TempoWAM scheme (a failed episode has no
//! `T_ep`). A table per (backbone, runtime) and one PNG per (scheme, setting) with the lowest-seed
//! successful episode of each task.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;
use tempo_core::{EpisodeReport, Result, pearson};

use crate::plot::{Series, progress_chart};

/// One (scheme, setting, task).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Tracking {
    /// Scheme.
    pub scheme: String,
    /// Setting.
    pub setting: String,
    /// Task.
    pub task: String,
    /// Successful episodes.
    pub episodes: usize,
    /// Their monitor decisions.
    pub decisions: usize,
    /// Pearson correlation of `v_t` with the label.
    pub corr: f64,
    /// Mean `|v_t - label|`.
    pub mean_abs_error: f64,
}

/// `(label, v_t)` of every monitor decision of a successful episode; the label is
/// `min(u + n_t, T_ep) / T_ep`, as in training (a slice may reach past the episode's end).
pub fn points(ep: &EpisodeReport) -> Vec<(f64, f64)> {
    if !ep.success || ep.steps == 0 {
        return Vec::new();
    }
    ep.decisions
        .iter()
        .filter(|d| d.signals.v_t.is_finite() && !d.fallback)
        .map(|d| ((d.u + d.n_t).min(ep.steps) as f64 / ep.steps as f64, d.signals.v_t as f64))
        .collect()
}

/// The tracking rows of `reports` (one backbone and runtime), sorted by scheme, setting and task.
pub fn tracking(reports: &[EpisodeReport]) -> Vec<Tracking> {
    // (scheme, setting, task) -> (successful episodes, their points)
    type Points = (usize, Vec<(f64, f64)>);
    let mut by: BTreeMap<(&str, &str, &str), Points> = BTreeMap::new();
    for r in reports {
        let p = points(r);
        if !p.is_empty() {
            let e = by.entry((&r.scheme, &r.setting, &r.task)).or_default();
            e.0 += 1;
            e.1.extend(p);
        }
    }
    by.into_iter()
        .map(|((scheme, setting, task), (episodes, p))| {
            let (y, v): (Vec<f64>, Vec<f64>) = p.iter().copied().unzip();
            Tracking {
                scheme: scheme.into(),
                setting: setting.into(),
                task: task.into(),
                episodes,
                decisions: p.len(),
                corr: pearson(&v, &y),
                mean_abs_error: p.iter().map(|(y, v)| (v - y).abs()).sum::<f64>() / p.len() as f64,
            }
        })
        .collect()
}

/// Writes `progress_<slug>_<scheme>_<setting>.png` into `dir` and returns the markdown table
/// (empty when no TempoWAM episode succeeded).
pub fn write(dir: &Path, slug: &str, reports: &[EpisodeReport]) -> Result<String> {
    let rows = tracking(reports);
    if rows.is_empty() {
        return Ok(String::new());
    }
    let mut md = String::from(
        "\nMonitor tracking on these rollouts (successful episodes; label `min(u + n_t, T_ep) / T_ep`):\n\n| scheme | setting | task | episodes | decisions | corr(v_t, label) | mean abs error |\n|---|---|---|---:|---:|---:|---:|\n",
    );
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.3} | {:.3} |\n",
            r.scheme, r.setting, r.task, r.episodes, r.decisions, r.corr, r.mean_abs_error
        ));
    }
    let mut keys: Vec<(&str, &str)> = rows.iter().map(|r| (r.scheme.as_str(), r.setting.as_str())).collect();
    keys.dedup();
    for (scheme, setting) in keys {
        let mut traces = Vec::new();
        for row in rows.iter().filter(|r| r.scheme == scheme && r.setting == setting) {
            let first = reports
                .iter()
                .filter(|r| r.scheme == scheme && r.setting == setting && r.task == row.task && r.success)
                .min_by_key(|r| r.seed)
                .expect("a row has a successful episode");
            traces.push(Series {
                label: format!("{} (seed {})", row.task, first.seed),
                points: points(first),
                dashed: false,
            });
        }
        let name = format!("progress_{slug}_{scheme}_{setting}.png").replace([':', '/'], "_");
        progress_chart(
            &dir.join(name),
            &format!("{scheme} ({setting}): monitor progress on successful rollouts"),
            traces,
        )?;
    }
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tempo_core::{Decision, DecisionRecord, Signals, Stage};

    fn ep(task: &str, seed: u64, success: bool, steps: usize, v: &[(usize, usize, f32)]) -> EpisodeReport {
        let decisions = v
            .iter()
            .enumerate()
            .map(|(t, &(u, n_t, v_t))| DecisionRecord {
                call: 0,
                t,
                u,
                n_t,
                decision: Decision::Continue,
                stage: Stage::easy("move"),
                fallback: false,
                signals: Signals { v_t, ..Signals::NONE },
            })
            .collect();
        EpisodeReport {
            scheme: "tempowam".into(),
            task: task.into(),
            setting: "clean".into(),
            seed,
            success,
            steps,
            decisions,
            ..EpisodeReport::default()
        }
    }

    #[test]
    fn labels_are_progress_after_the_slice_and_failures_are_left_out() {
        // T_ep = 40: decisions at u = 10 and 20 with slices of 10 -> labels 0.5 and 0.75.
        let good = ep("reach", 3, true, 40, &[(10, 10, 0.4), (20, 10, 0.8)]);
        assert_eq!(points(&good), vec![(0.5, 0.4000000059604645), (0.75, 0.800000011920929)]);
        assert!(points(&ep("reach", 4, false, 40, &[(10, 10, 0.4)])).is_empty());
        // A slice past the end (u = 35, n_t = 10 of T_ep = 40) has label 1.
        assert_eq!(points(&ep("reach", 5, true, 40, &[(35, 10, 0.9)]))[0].0, 1.0);
        let rows = tracking(&[good.clone(), ep("reach", 4, false, 40, &[(10, 10, 0.4)])]);
        assert_eq!(rows.len(), 1);
        assert_eq!((rows[0].episodes, rows[0].decisions), (1, 2));
        // Two points on a rising line: corr 1; errors |0.4 - 0.5| and |0.8 - 0.75|, mean 0.075.
        assert!((rows[0].corr - 1.0).abs() < 1e-9);
        assert!((rows[0].mean_abs_error - 0.075).abs() < 1e-7);
    }

    #[test]
    fn writes_one_chart_per_scheme_and_setting() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let reports = [
            ep("reach", 1, true, 40, &[(10, 10, 0.4), (20, 10, 0.8)]),
            ep("push", 2, true, 30, &[(10, 10, 0.5), (20, 10, 0.9)]),
        ];
        let md = write(dir, "fastwam_ort", &reports).unwrap();
        assert!(md.contains("| tempowam | clean | push | 1 | 2 |"), "{md}");
        assert!(dir.join("progress_fastwam_ort_tempowam_clean.png").is_file());
        assert_eq!(write(dir, "x", &[ep("reach", 1, false, 40, &[(10, 10, 0.4)])]).unwrap(), "");
    }
}
