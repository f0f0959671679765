//! Tables and plots of a run folder, from its results files alone (`tempo report DIR`).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;
use tempo_core::interval::BOOTSTRAP_RESAMPLES;
use tempo_core::{EpisodeReport, Error, Result, Summary, write_atomic};

use super::backbone::is_planner;
use super::frontier::{FrontierRow, backbone_label, frontier, frontier_markdown};
use super::groups::{GroupRow, groups, groups_markdown};
use super::plan::{SUITE_DEMO_SEEDS, TOY_DEMO_SEEDS};
use super::replans::{ReplanRow, RuleConstants, replan_rows, replans_markdown};
use super::run::read_results;
use crate::plot::{Series, line_chart, trace_chart};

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
    /// Every scheme's point per setting and group against the fixed-k frontier, with the
    /// adaptive schemes' dSR@calls, calls@SR, dSR@ms and ms@SR.
    pub frontier: Vec<FrontierRow>,
    /// Why each TempoWAM scheme replanned, per setting (see [`super::replans`]).
    pub replans: Vec<ReplanRow>,
}

/// `name` as a file-name part (a backbone may be a model folder's path).
pub(super) fn slug(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

/// What the tables' columns and brackets mean. AAC's batch size comes from `config` (the run's
/// `config.toml`) and is mentioned when an AAC scheme ran.
fn legend<'a>(config: &str, reports: impl IntoIterator<Item = &'a EpisodeReport>) -> String {
    let mut s = format!(
        "SR in % with its 95% Wilson score interval in brackets; Calls = WAM calls per successful episode with its 95% bootstrap percentile interval ({BOOTSTRAP_RESAMPLES} resamples of the successful episodes from a fixed seed); Steps = steps per successful episode; (+/-) = difference to the first scheme. WAM ms = milliseconds inside the WAM per successful episode; decide ms = milliseconds in the scheme's decisions per successful episode, the progress monitor included (wall clock of the machine that ran the evaluation). Group rows average their tasks: SR is the mean of the tasks' SR, its interval the Wilson interval of the group's pooled successes / episodes; Calls, Steps, WAM ms and decide ms are means over the tasks with successes, and the Calls interval resamples the successful episodes within each task and averages the per-task means."
    );
    if reports.into_iter().any(|r| r.scheme == "aac") {
        let samples = toml::from_str::<super::config::EvalConfig>(config)
            .map_or_else(|_| "several".to_string(), |c| c.core.aac.samples.to_string());
        s.push_str(&format!(
            " One AAC call is one batched forward of {samples} samples, so its WAM time per call is larger than the other schemes'."
        ));
    }
    s.push('\n');
    s
}

/// The continue threshold and `delta'`'s lower bound of TempoWAM scheme `scheme` under the run's
/// `core` constants; `None` for other schemes.
fn rule_constants(core: &tempo_core::Config, scheme: &str) -> Option<RuleConstants> {
    let spec: super::config::SchemeSpec = scheme.parse().ok()?;
    if !spec.is_tempo() {
        return None;
    }
    let tempo = spec.tempo_config(&core.tempo);
    Some(RuleConstants { threshold: tempo.threshold, delta_min: tempo.delta.min })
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

/// Regenerates `summary.md`, `summary.json` and the plots (`calls_vs_sr_<backbone>_<runtime>.png`,
/// the fixed-k frontier's, ...) in `dir` from `results.jsonl`. Returns the markdown.
pub fn write_report(dir: &Path) -> Result<String> {
    write_report_with_results(dir).map(|(md, _)| md)
}

/// [`write_report`], returning the markdown and the results `summary.json` holds.
pub fn write_report_with_results(dir: &Path) -> Result<(String, Vec<BackboneResults>)> {
    let lines = read_results(dir)?;
    if lines.is_empty() {
        return Err(Error::refused(format!("{} has no episodes: run `tempo eval` first", dir.display())));
    }
    let (lo, hi) =
        lines.iter().fold((u64::MAX, 0), |(lo, hi), l| (lo.min(l.report.seed), hi.max(l.report.seed)));
    let mut by: BTreeMap<(String, String), Vec<EpisodeReport>> = BTreeMap::new();
    for l in lines {
        by.entry((l.backbone, l.runtime)).or_default().push(l.report);
    }
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
    let parsed = toml::from_str::<super::config::EvalConfig>(&config).ok();
    // The scheme constants the replans are judged by (the defaults when config.toml is unreadable).
    let core = parsed.as_ref().map(|c| c.core.clone()).unwrap_or_default();
    // Tables follow the config's order (not the workers'): the first scheme is each backbone's baseline.
    if let Some(cfg) = &parsed {
        let pos = |list: &[String], x: &str| list.iter().position(|y| y == x).unwrap_or(usize::MAX);
        let settings: Vec<String> = cfg.settings.iter().map(|s| s.name().to_string()).collect();
        for ((backbone, _), reports) in by.iter_mut() {
            let schemes: Vec<String> = cfg.schemes_of(backbone).iter().map(|s| s.to_string()).collect();
            reports.sort_by_key(|r| {
                (pos(&schemes, &r.scheme), pos(&settings, &r.setting), pos(&cfg.tasks, &r.task), r.seed)
            });
        }
    }
    let mut md = String::from(
        "# Evaluation results\n\nGenerated by `tempo report` from `results.jsonl`; the resolved config is `config.toml`:\n\n```toml\n",
    );
    md.push_str(&config);
    md.push_str(&format!(
        "```\n\nEvaluation seeds {lo}..={hi}. Demonstrations (what models and monitors are trained and calibrated on) use seeds {}..{} on TempoBench and {}..{} on the toy, so no evaluation episode repeats one of them (`tempo eval` refuses overlapping seeds).\n\n",
        SUITE_DEMO_SEEDS.start,
        SUITE_DEMO_SEEDS.end,
        TOY_DEMO_SEEDS.start,
        TOY_DEMO_SEEDS.end
    ));
    md.push_str(&legend(&config, by.values().flatten()));
    let mut all = Vec::new();
    for ((backbone, runtime), reports) in &by {
        let summary = Summary::from_reports(reports);
        let groups = groups(&summary, reports);
        let frontier = frontier(&summary, reports);
        let label = backbone_label(backbone);
        md.push_str(&format!(
            "\n## {label} on {runtime}\n\n{}\nWAM and decision time per successful episode (ms):\n\n{}\n{}{}",
            summary.to_markdown(),
            summary.compute_markdown(),
            groups_markdown(&summary, &groups),
            frontier_markdown(backbone, &frontier)
        ));
        let replans = replan_rows(reports, |scheme| rule_constants(&core, scheme));
        if !replans.is_empty() {
            md.push_str(&format!("\n{}", replans_markdown(&replans)));
        }
        super::frontier::write_plots(dir, backbone, runtime, &frontier)?;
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
                &dir.join(format!("calls_vs_sr_{}_{runtime}.png", slug(backbone))),
                &format!("{label} / {runtime}: calls vs success, per task and setting"),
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
                let name = format!("trace_{}_{runtime}_{scheme}_{task}_{setting}.png", slug(backbone))
                    .replace([':', '/'], "_");
                let title = format!(
                    "{scheme} on {task} ({setting}), seed {}: {}{}",
                    ep.seed,
                    if ep.success { "success" } else { "failure" },
                    if is_planner(backbone) { ", privileged backbone: reads the simulator" } else { "" }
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
                &dir.join(format!("delta_{}_{runtime}.png", slug(backbone))),
                &format!("{label} / {runtime}: cross-episode delta' per task"),
                "episode",
                "delta' at the episode's first decision",
                (0.0, 1.05),
                &trajectories,
            )?;
        }
        md.push_str(&super::progress::write(dir, &format!("{}_{runtime}", slug(backbone)), reports)?);
        all.push(BackboneResults {
            backbone: backbone.clone(),
            runtime: runtime.clone(),
            summary,
            groups,
            frontier,
            replans,
        });
    }
    super::frontier::write_regime_plots(dir, &all)?;
    write_atomic(
        &dir.join("summary.json"),
        serde_json::to_string_pretty(&all).map_err(|e| Error::backend("serde_json", e))?.as_bytes(),
    )?;
    write_atomic(&dir.join("summary.md"), md.as_bytes())?;
    Ok((md, all))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_legend_names_aac_s_batch_only_when_aac_ran() {
        let fixed = super::super::groups::tests::eps("fixed", "a", 1, 1, |_| 1);
        assert!(!legend("", &fixed).contains("AAC"));
        let aac = super::super::groups::tests::eps("aac", "a", 1, 1, |_| 1);
        assert!(legend("[core.aac]\nsamples = 7\n", &aac).contains("one batched forward of 7 samples"));
        assert!(legend("not toml", &aac).contains("one batched forward of several samples"));
        assert!(legend("", &aac).contains("Wilson"));
    }
}
