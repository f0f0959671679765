//! Tables and plots of a run folder, from its results files alone (`tempo report DIR`).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;
use tempo_core::{EpisodeReport, Summary, write_atomic};

use super::run::read_results;

/// TempoBench's demonstration seeds (also without the `mujoco` feature, for reports of copied runs).
const DEMO_SEEDS_SUITE: std::ops::Range<u64> = 1_000_000_000..2_000_000_000;
use crate::plot::{Series, line_chart, trace_chart};

/// Averages of one (group, scheme, setting) over the group's tasks.
#[derive(Debug, Clone, Serialize)]
pub struct GroupRow {
    /// `short`, `long` or `overall`.
    pub group: String,
    /// Scheme.
    pub scheme: String,
    /// Setting.
    pub setting: String,
    /// Tasks in the group.
    pub tasks: usize,
    /// Mean SR (%).
    pub sr: f64,
    /// Mean Calls per successful episode (over tasks that had successes).
    pub calls: Option<f64>,
    /// Mean Steps per successful episode.
    pub steps: Option<f64>,
}

/// The results of one (backbone, runtime).
#[derive(Debug, Clone, Serialize)]
pub struct BackboneResults {
    /// Backbone.
    pub backbone: String,
    /// Runtime.
    pub runtime: String,
    /// Per task and setting.
    pub summary: Summary,
    /// Short / long / overall averages (short: the baseline makes fewer than 10 calls).
    pub groups: Vec<GroupRow>,
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// Groups tasks short / long by the baseline's (first scheme's) calls per successful episode
/// averaged over settings, as the paper's RoboTwin table does, and averages each group.
fn groups(summary: &Summary) -> Vec<GroupRow> {
    let schemes = summary.schemes();
    let Some(base) = schemes.first() else { return Vec::new() };
    let mut kind: BTreeMap<&str, &str> = BTreeMap::new();
    for r in summary.rows.iter().filter(|r| r.scheme == *base) {
        let calls = mean(
            summary
                .rows
                .iter()
                .filter(|x| x.scheme == *base && x.task == r.task)
                .map(|x| x.calls_success.unwrap_or(x.calls_all)),
        );
        kind.insert(&r.task, if calls.unwrap_or(0.0) < 10.0 { "short" } else { "long" });
    }
    let settings: Vec<&str> = {
        let mut v: Vec<&str> = Vec::new();
        for r in &summary.rows {
            if !v.contains(&r.setting.as_str()) {
                v.push(&r.setting);
            }
        }
        v
    };
    let mut out = Vec::new();
    for group in ["short", "long", "overall"] {
        for scheme in &schemes {
            for setting in &settings {
                let rows: Vec<_> = summary
                    .rows
                    .iter()
                    .filter(|r| r.scheme == *scheme && r.setting == *setting)
                    .filter(|r| group == "overall" || kind.get(r.task.as_str()) == Some(&group))
                    .collect();
                if rows.is_empty() {
                    continue;
                }
                out.push(GroupRow {
                    group: group.into(),
                    scheme: scheme.to_string(),
                    setting: setting.to_string(),
                    tasks: rows.len(),
                    sr: mean(rows.iter().map(|r| r.sr)).unwrap_or(0.0),
                    calls: mean(rows.iter().filter_map(|r| r.calls_success)),
                    steps: mean(rows.iter().filter_map(|r| r.steps_success)),
                });
            }
        }
    }
    out
}

/// The (scheme, task, setting) groups whose episodes made TempoWAM decisions, sorted.
fn tempo_keys(reports: &[EpisodeReport]) -> Vec<(&str, &str, &str)> {
    let mut keys: Vec<(&str, &str, &str)> = reports
        .iter()
        .filter(|r| r.decisions.iter().any(|d| d.signals.ratio.is_finite()))
        .map(|r| (r.scheme.as_str(), r.task.as_str(), r.setting.as_str()))
        .collect();
    keys.sort();
    keys.dedup();
    keys
}

fn groups_markdown(rows: &[GroupRow]) -> String {
    let mut s = String::from(
        "| group | scheme | setting | tasks | SR | Calls | Steps |\n|---|---|---|---:|---:|---:|---:|\n",
    );
    let opt = |v: Option<f64>, p: usize| v.map_or("–".to_string(), |v| format!("{v:.p$}"));
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} | {} | {} |\n",
            r.group,
            r.scheme,
            r.setting,
            r.tasks,
            r.sr,
            opt(r.calls, 2),
            opt(r.steps, 1)
        ));
    }
    s
}

/// Regenerates `summary.md`, `summary.json` and `calls_vs_sr_<backbone>_<runtime>.png` in `dir`
/// from `results.jsonl`. Returns the markdown.
pub fn write_report(dir: &Path) -> anyhow::Result<String> {
    let lines = read_results(dir)?;
    anyhow::ensure!(!lines.is_empty(), "{} has no episodes: run `tempo eval` first", dir.display());
    let (lo, hi) =
        lines.iter().fold((u64::MAX, 0), |(lo, hi), l| (lo.min(l.report.seed), hi.max(l.report.seed)));
    let mut by: BTreeMap<(String, String), Vec<EpisodeReport>> = BTreeMap::new();
    for l in lines {
        by.entry((l.backbone, l.runtime)).or_default().push(l.report);
    }
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
    let mut md = String::from(
        "# Evaluation results\n\nGenerated by `tempo report` from `results.jsonl`; the resolved config is `config.toml`:\n\n```toml\n",
    );
    md.push_str(&config);
    md.push_str(&format!(
        "```\n\nEvaluation seeds {lo}..={hi}. Demonstrations (what models and monitors are trained and calibrated on) use seeds {}..{} on TempoBench and {}..{} on the toy, so no evaluation episode repeats one of them (`tempo eval` refuses overlapping seeds).\n\n",
        DEMO_SEEDS_SUITE.start,
        DEMO_SEEDS_SUITE.end,
        tempo_core::testing::DEMO_SEEDS.start,
        tempo_core::testing::DEMO_SEEDS.end
    ));
    md.push_str("SR in %; Calls = WAM calls per successful episode; Steps = steps per successful episode; (+/-) = difference to the first scheme.\n");
    let mut all = Vec::new();
    for ((backbone, runtime), reports) in &by {
        let summary = Summary::from_reports(reports);
        let groups = groups(&summary);
        md.push_str(&format!(
            "\n## {backbone} on {runtime}\n\n{}\n{}",
            summary.to_markdown(),
            groups_markdown(&groups)
        ));
        let series: Vec<Series> = summary
            .schemes()
            .iter()
            .map(|scheme| Series {
                label: scheme.to_string(),
                points: summary
                    .rows
                    .iter()
                    .filter(|r| r.scheme == *scheme)
                    .filter_map(|r| r.calls_success.map(|c| (c, r.sr)))
                    .collect(),
                dashed: true,
            })
            .filter(|s| !s.points.is_empty())
            .collect();
        if !series.is_empty() {
            line_chart(
                &dir.join(format!("calls_vs_sr_{backbone}_{runtime}.png")),
                &format!("{backbone} / {runtime}: calls vs success, per task and setting"),
                "WAM calls per successful episode",
                "success rate (%)",
                (0.0, 102.0),
                &series,
            )?;
        }
        // The paper's trace figure: r_t of the first (lowest-seed) episode of every TempoWAM
        // (scheme, task, setting), replans marked and hard stages shaded.
        for (scheme, task, setting) in tempo_keys(reports) {
            let Some(ep) = reports
                .iter()
                .filter(|r| r.scheme == scheme && r.task == task && r.setting == setting)
                .min_by_key(|r| r.seed)
            else {
                continue;
            };
            let points: Vec<(f64, f64)> =
                ep.decisions.iter().map(|d| (d.u as f64, d.signals.ratio as f64)).collect();
            let replans: Vec<f64> = ep
                .decisions
                .iter()
                .filter(|d| d.decision == tempo_core::Decision::Replan)
                .map(|d| d.u as f64)
                .collect();
            let mut hard: Vec<(f64, f64)> = Vec::new();
            for (i, d) in ep.decisions.iter().enumerate() {
                if d.stage.hard {
                    let end = ep.decisions.get(i + 1).map_or(ep.steps, |n| n.u) as f64;
                    match hard.last_mut() {
                        Some(last) if last.1 >= d.u as f64 => last.1 = end,
                        _ => hard.push((d.u as f64, end)),
                    }
                }
            }
            if !points.is_empty() {
                let name = format!("trace_{backbone}_{runtime}_{scheme}_{task}_{setting}.png")
                    .replace([':', '/'], "_");
                let title = format!(
                    "{scheme} on {task} ({setting}), seed {}: {}",
                    ep.seed,
                    if ep.success { "success" } else { "failure" }
                );
                trace_chart(&dir.join(name), &title, &points, &replans, &hard, 1.0)?;
            }
        }
        // delta' over episodes: the value each TempoWAM episode started with, in seed order.
        let mut trajectories: Vec<Series> = Vec::new();
        for (scheme, task, setting) in tempo_keys(reports) {
            let mut eps: Vec<&EpisodeReport> = reports
                .iter()
                .filter(|r| r.scheme == scheme && r.task == task && r.setting == setting)
                .collect();
            eps.sort_by_key(|r| r.seed);
            let points = eps
                .iter()
                .enumerate()
                .filter_map(|(i, r)| {
                    r.decisions
                        .iter()
                        .find(|d| d.signals.delta.is_finite())
                        .map(|d| (i as f64, d.signals.delta as f64))
                })
                .collect();
            trajectories.push(Series {
                label: format!("{scheme}: {task}, {setting}"),
                points,
                dashed: false,
            });
        }
        if trajectories.iter().any(|s| s.points.len() > 1) {
            line_chart(
                &dir.join(format!("delta_{backbone}_{runtime}.png")),
                &format!("{backbone} / {runtime}: cross-episode delta' per task"),
                "episode",
                "delta' at the episode's first decision",
                (0.0, 1.05),
                &trajectories,
            )?;
        }
        all.push(BackboneResults { backbone: backbone.clone(), runtime: runtime.clone(), summary, groups });
    }
    write_atomic(&dir.join("summary.json"), serde_json::to_string_pretty(&all)?.as_bytes())?;
    write_atomic(&dir.join("summary.md"), md.as_bytes())?;
    Ok(md)
}

#[cfg(all(test, feature = "mujoco"))]
mod tests {
    #[test]
    fn the_reported_demonstration_seeds_are_tempobench_s() {
        assert_eq!(super::DEMO_SEEDS_SUITE, tempo_adapters::suite::DEMO_SEEDS);
    }
}
