//! The paper's grouping of a run's tasks: short and long by the baseline's calls per successful
//! episode, and each group's averages with pooled intervals.

use std::collections::BTreeMap;

use serde::Serialize;
use tempo_core::interval::{
    BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Z95, bootstrap_mean_of_means, format_ci, wilson,
};
use tempo_core::{EpisodeReport, Summary};

/// Averages of one (group, scheme, setting) over the group's tasks.
#[derive(Debug, Clone, Serialize)]
pub struct GroupRow {
    /// `short`, `long` or `overall` (`overall` only when both other groups have tasks).
    pub group: String,
    /// Scheme.
    pub scheme: String,
    /// Setting.
    pub setting: String,
    /// Tasks in the group.
    pub tasks: usize,
    /// Episodes of the group's tasks, pooled.
    pub episodes: usize,
    /// Successful episodes of the group's tasks, pooled.
    pub successes: usize,
    /// Mean SR (%) over the tasks.
    pub sr: f64,
    /// 95% Wilson score interval (%) of the pooled `successes / episodes`.
    pub sr_ci: [f64; 2],
    /// Mean Calls per successful episode (over tasks that had successes).
    pub calls: Option<f64>,
    /// 95% bootstrap percentile interval of `calls`: each resample draws every task's successful
    /// episodes with replacement within the task and averages the per-task means.
    pub calls_ci: Option<[f64; 2]>,
    /// Mean Steps per successful episode.
    pub steps: Option<f64>,
    /// Mean milliseconds inside the WAM per successful episode (over tasks that had successes).
    pub model_ms: Option<f64>,
    /// Mean milliseconds in the scheme's decisions (monitor included) per successful episode.
    pub decide_ms: Option<f64>,
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// Short tasks: the baseline makes fewer calls per successful episode than this.
const SHORT_CALLS: f64 = 10.0;

/// Each task's group, `short` or `long`, by the baseline's (first scheme's) calls per successful
/// episode averaged over settings (all episodes' calls where it never succeeded), as the paper's
/// RoboTwin table does.
pub(super) fn task_kinds(summary: &Summary) -> BTreeMap<&str, &'static str> {
    let schemes = summary.schemes();
    let Some(base) = schemes.first() else { return BTreeMap::new() };
    let mut kind: BTreeMap<&str, &'static str> = BTreeMap::new();
    for r in summary.rows.iter().filter(|r| r.scheme == *base) {
        let calls = mean(
            summary
                .rows
                .iter()
                .filter(|x| x.scheme == *base && x.task == r.task)
                .map(|x| x.calls_success.unwrap_or(x.calls_all)),
        );
        kind.insert(&r.task, if calls.unwrap_or(0.0) < SHORT_CALLS { "short" } else { "long" });
    }
    kind
}

/// The groups that have tasks: `short` and / or `long`, and `overall` only when both do (with one
/// group it would repeat that group's rows).
pub(super) fn group_names(kind: &BTreeMap<&str, &'static str>) -> Vec<&'static str> {
    let mut names: Vec<&'static str> =
        ["short", "long"].into_iter().filter(|g| kind.values().any(|k| k == g)).collect();
    if names.len() == 2 {
        names.push("overall");
    }
    names
}

/// Averages each group of tasks (see [`task_kinds`]) per scheme and setting, with intervals from
/// the episodes in `reports`.
pub(super) fn groups(summary: &Summary, reports: &[EpisodeReport]) -> Vec<GroupRow> {
    let schemes = summary.schemes();
    let kind = task_kinds(summary);
    let mut calls: BTreeMap<(&str, &str, &str), Vec<f64>> = BTreeMap::new();
    for r in reports.iter().filter(|r| r.success) {
        calls.entry((&r.scheme, &r.task, &r.setting)).or_default().push(r.calls as f64);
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
    for group in group_names(&kind) {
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
                let episodes = rows.iter().map(|r| r.episodes).sum();
                let successes = rows.iter().map(|r| r.successes).sum();
                let per_task: Vec<&[f64]> = rows
                    .iter()
                    .map(|r| calls.get(&(r.scheme.as_str(), r.task.as_str(), r.setting.as_str())))
                    .map(|c| c.map_or(&[][..], Vec::as_slice))
                    .collect();
                out.push(GroupRow {
                    group: group.into(),
                    scheme: scheme.to_string(),
                    setting: setting.to_string(),
                    tasks: rows.len(),
                    episodes,
                    successes,
                    sr: mean(rows.iter().map(|r| r.sr)).unwrap_or(0.0),
                    sr_ci: wilson(successes, episodes, Z95).map(|p| 100.0 * p),
                    calls: mean(rows.iter().filter_map(|r| r.calls_success)),
                    calls_ci: bootstrap_mean_of_means(&per_task, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED),
                    steps: mean(rows.iter().filter_map(|r| r.steps_success)),
                    model_ms: mean(rows.iter().filter_map(|r| r.model_ms_success)),
                    decide_ms: mean(rows.iter().filter_map(|r| r.decide_ms_success)),
                });
            }
        }
    }
    out
}

/// The group table, headed by a line that names each group's tasks.
pub(super) fn groups_markdown(summary: &Summary, rows: &[GroupRow]) -> String {
    let kind = task_kinds(summary);
    let names = group_names(&kind);
    let base = summary.schemes().first().map_or(String::new(), |b| b.to_string());
    let list = |g: &str| {
        let mut tasks: Vec<&str> = Vec::new();
        for r in &summary.rows {
            if kind.get(r.task.as_str()) == Some(&g) && !tasks.contains(&r.task.as_str()) {
                tasks.push(&r.task);
            }
        }
        tasks.join(", ")
    };
    let mut s = format!(
        "Groups by the baseline's ({base}) calls per successful episode: short (fewer than {SHORT_CALLS}): {}; long: {}.",
        or_none(list("short")),
        or_none(list("long"))
    );
    s.push_str(if names.contains(&"overall") {
        " Overall: every task.\n\n"
    } else {
        " Every task is in that one group, so it is also the overall average.\n\n"
    });
    s.push_str(
        "| group | scheme | setting | tasks | SR | Calls | Steps | WAM ms | decide ms |\n|---|---|---|---:|---:|---:|---:|---:|---:|\n",
    );
    let opt = |v: Option<f64>, p: usize| v.map_or("–".to_string(), |v| format!("{v:.p$}"));
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.1}{} | {}{} | {} | {} | {} |\n",
            r.group,
            r.scheme,
            r.setting,
            r.tasks,
            r.sr,
            format_ci(r.sr_ci, 1),
            opt(r.calls, 2),
            r.calls_ci.map_or(String::new(), |ci| format_ci(ci, 2)),
            opt(r.steps, 1),
            opt(r.model_ms, 2),
            opt(r.decide_ms, 2)
        ));
    }
    s
}

fn or_none(list: String) -> String {
    if list.is_empty() { "none".into() } else { list }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// `n` episodes of (scheme, task) in `clean`, the first `ok` successful with `calls(i)` calls.
    pub(in crate::eval) fn eps(
        scheme: &str,
        task: &str,
        n: usize,
        ok: usize,
        calls: impl Fn(usize) -> usize,
    ) -> Vec<EpisodeReport> {
        (0..n)
            .map(|i| EpisodeReport {
                scheme: scheme.into(),
                task: task.into(),
                setting: "clean".into(),
                seed: i as u64,
                success: i < ok,
                calls: calls(i),
                steps: 10 * calls(i),
                model_seconds: 0.001 * calls(i) as f64,
                decide_seconds: 0.0005,
                ..EpisodeReport::default()
            })
            .collect()
    }

    fn group<'a>(rows: &'a [GroupRow], group: &str, scheme: &str) -> &'a GroupRow {
        rows.iter().find(|r| r.group == group && r.scheme == scheme).expect("a group row")
    }

    #[test]
    fn one_group_is_not_repeated_as_overall() {
        // The baseline makes 2 and 4 calls: both tasks are short.
        let reports = [eps("fixed", "a", 10, 5, |_| 2), eps("fixed", "b", 10, 10, |_| 4)].concat();
        let summary = Summary::from_reports(&reports);
        let rows = groups(&summary, &reports);
        assert_eq!(rows.iter().map(|r| r.group.as_str()).collect::<Vec<_>>(), ["short"]);
        let md = groups_markdown(&summary, &rows);
        assert!(md.contains("short (fewer than 10): a, b; long: none."), "{md}");
        assert!(md.contains("Every task is in that one group"), "{md}");
        assert!(!md.contains("| overall |") && !md.contains("| long |"), "{md}");
        // All long: only `long`.
        let reports = eps("fixed", "a", 4, 4, |_| 12);
        let summary = Summary::from_reports(&reports);
        let rows = groups(&summary, &reports);
        assert_eq!(rows.iter().map(|r| r.group.as_str()).collect::<Vec<_>>(), ["long"]);
    }

    #[test]
    fn short_long_and_overall_with_pooled_intervals() {
        // Baseline: task a short (2 calls), task b long (12 calls). The rival solves 5/10 of a
        // with calls {1, 3, 1, 3, 1} and 31/50 of b with 20 calls each.
        let reports = [
            eps("fixed", "a", 10, 10, |_| 2),
            eps("fixed", "b", 50, 31, |_| 12),
            eps("rival", "a", 10, 5, |i| if i % 2 == 0 { 1 } else { 3 }),
            eps("rival", "b", 50, 31, |_| 20),
        ]
        .concat();
        let summary = Summary::from_reports(&reports);
        let rows = groups(&summary, &reports);
        let names: Vec<&str> = rows.iter().map(|r| r.group.as_str()).collect();
        assert_eq!(names, ["short", "short", "long", "long", "overall", "overall"]);
        // Long, rival: one task, 31/50, Wilson [48.15, 74.14] (hand-computed in tempo-core).
        let long = group(&rows, "long", "rival");
        assert_eq!((long.tasks, long.episodes, long.successes), (1, 50, 31));
        assert!((long.sr_ci[0] - 48.150_446_822_858_95).abs() < 1e-9, "{:?}", long.sr_ci);
        assert!((long.sr_ci[1] - 74.137_210_772_854_3).abs() < 1e-9, "{:?}", long.sr_ci);
        assert_eq!((long.calls, long.calls_ci), (Some(20.0), Some([20.0, 20.0])));
        // Overall, rival: SR is the mean of 50% and 62%, the interval Wilson of the pooled 36/60.
        let all = group(&rows, "overall", "rival");
        assert_eq!((all.tasks, all.episodes, all.successes), (2, 60, 36));
        assert!((all.sr - 56.0).abs() < 1e-9);
        let w = wilson(36, 60, Z95);
        assert_eq!(all.sr_ci, [100.0 * w[0], 100.0 * w[1]]);
        // Calls: mean of a's mean (9/5 = 1.8) and b's 20 = 10.9; the interval resamples a only
        // (b is constant), so it is (mean of a resample + 20) / 2 and lies within [10.5, 11.5].
        assert!((all.calls.unwrap() - 10.9).abs() < 1e-9);
        let [lo, hi] = all.calls_ci.unwrap();
        assert!((10.5..10.9).contains(&lo) && hi > 10.9 && hi <= 11.5, "{lo} {hi}");
        let a = bootstrap_mean_of_means(
            &[&[1.0, 3.0, 1.0, 3.0, 1.0], &[20.0; 31]],
            BOOTSTRAP_RESAMPLES,
            BOOTSTRAP_SEED,
        );
        assert_eq!(all.calls_ci, a);
        // Compute: model 1 ms per call, so a's successes 1.8 ms and b's 20 ms; decisions 0.5 ms.
        assert!((all.model_ms.unwrap() - 10.9).abs() < 1e-9);
        assert!((all.decide_ms.unwrap() - 0.5).abs() < 1e-9);
        let md = groups_markdown(&summary, &rows);
        assert!(md.contains("short (fewer than 10): a; long: b. Overall: every task."), "{md}");
        assert!(md.contains("| long | rival | clean | 1 | 62.0 [48.2, 74.1] | 20.00 [20.00, 20.00] | 200.0 | 20.00 | 0.50 |"), "{md}");
    }

    #[test]
    fn a_group_without_successes_has_no_calls_interval() {
        let reports = [eps("fixed", "a", 5, 5, |_| 2), eps("rival", "a", 5, 0, |_| 2)].concat();
        let summary = Summary::from_reports(&reports);
        let rows = groups(&summary, &reports);
        let r = group(&rows, "short", "rival");
        assert_eq!((r.calls, r.calls_ci, r.model_ms), (None, None, None));
        assert_eq!(r.sr_ci[0], 0.0);
        assert!(
            groups_markdown(&summary, &rows)
                .contains("| short | rival | clean | 1 | 0.0 [0.0, 43.4] | – | – | – | – |")
        );
    }
}
