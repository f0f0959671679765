//! The fixed-k frontier (DESIGN.md section 5): fixed-k traces a curve of SR against cost as k
//! runs, and an adaptive scheme is better only where it lies above that curve. Per (group,
//! setting) of one backbone and runtime, every scheme's point (SR, calls per episode, WAM ms per
//! episode, failed episodes included), the Pareto envelope of the `fixed:K` points on each cost
//! axis, and per adaptive scheme `dSR@calls` / `calls@SR` (and `dSR@ms` / `ms@SR`) with bootstrap
//! intervals that resample every cell, fixed-k cells included, so the frontier's own uncertainty
//! is counted.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;
use tempo_core::interval::{
    BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, SplitMix64, Z95, bootstrap_mean_of_means, format_ci, wilson,
};
use tempo_core::quantile::linear;
use tempo_core::{EpisodeReport, Result, Summary};

use super::backbone::is_planner;
use super::config::SchemeSpec;
use super::groups::{group_names, task_kinds};
use super::report::{BackboneResults, slug};
use crate::plot::{Marker, Series, frontier_chart, line_chart};

/// What a privileged backbone's label carries, in every table and plot title.
const PRIVILEGED: &str = " (privileged: reads the simulator)";

/// Seed of the frontier's bootstrap (derived from the report's [`BOOTSTRAP_SEED`], so the
/// frontier's draws are not those of the per-row intervals).
const FRONTIER_SEED: u64 = BOOTSTRAP_SEED ^ 0x6672_6f6e_7469_6572;

/// Share of resamples that must define a statistic for its interval to be reported.
const MIN_DEFINED: f64 = 0.95;

/// `backbone` as tables and plot titles name it: the privileged planner (see [`is_planner`]: it
/// reads the simulator, a measuring instrument, never a result about a learned WAM) with
/// ` (privileged: reads the simulator)` after its name.
pub fn backbone_label(backbone: &str) -> String {
    if is_planner(backbone) { format!("{backbone}{PRIVILEGED}") } else { backbone.to_string() }
}

/// `K` of a scheme named `fixed:K`; `None` for every other scheme (`fixed` alone, whose k the
/// name does not say, included).
pub fn fixed_k(scheme: &str) -> Option<usize> {
    match scheme.parse() {
        Ok(SchemeSpec::Fixed(k)) => k,
        _ => None,
    }
}

/// Whether `scheme` is judged against the frontier: neither `fixed:K` nor `fixed`.
fn adaptive(scheme: &str) -> bool {
    !matches!(scheme.parse(), Ok(SchemeSpec::Fixed(_)))
}

/// The Pareto envelope of a set of (cost, SR) points: the points no other point dominates (cost
/// `<=` and SR `>=`, one strictly), in cost order, joined by straight lines. The kept points
/// increase strictly in both cost and SR (of equal points one is kept), so the envelope has an
/// inverse. Both are undefined outside the kept points' range.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Envelope {
    kept: Vec<(f64, f64)>,
    index: Vec<usize>,
    scratch: Vec<(usize, f64, f64)>,
}

impl Envelope {
    /// The envelope of `points`, each `(cost, SR)`.
    pub fn new(points: &[(f64, f64)]) -> Self {
        let mut e = Envelope::default();
        e.rebuild(points.iter().copied());
        e
    }

    /// Recomputes the envelope in place (no allocation once the buffers have grown).
    fn rebuild(&mut self, points: impl Iterator<Item = (f64, f64)>) {
        self.scratch.clear();
        self.scratch.extend(points.enumerate().map(|(i, (c, s))| (i, c, s)));
        // Cost up, SR down at equal cost, input order last: a sweep that keeps every point whose
        // SR beats all cheaper (or equally cheap) ones keeps exactly the non-dominated points.
        self.scratch
            .sort_unstable_by(|a, b| a.1.total_cmp(&b.1).then(b.2.total_cmp(&a.2)).then(a.0.cmp(&b.0)));
        self.kept.clear();
        self.index.clear();
        let mut best = f64::NEG_INFINITY;
        for &(i, c, s) in &self.scratch {
            if s > best {
                best = s;
                self.kept.push((c, s));
                self.index.push(i);
            }
        }
    }

    /// The kept points, `(cost, SR)` in cost order.
    pub fn points(&self) -> &[(f64, f64)] {
        &self.kept
    }

    /// The kept points' indices into the points the envelope was made from, in cost order.
    pub fn kept(&self) -> &[usize] {
        &self.index
    }

    /// `E(cost)`: the envelope's SR at `cost`, interpolated linearly between the kept points;
    /// `None` outside `[cheapest, costliest]` (with one kept point, anywhere but its cost).
    pub fn sr_at(&self, cost: f64) -> Option<f64> {
        interpolate(&self.kept, cost, |p| p)
    }

    /// `C(sr)`: the cost at which the envelope first reaches `sr`, interpolated linearly between
    /// the kept points; `None` outside `[lowest SR, highest SR]` of the kept points.
    pub fn cost_at(&self, sr: f64) -> Option<f64> {
        interpolate(&self.kept, sr, |(c, s)| (s, c))
    }
}

/// The piecewise-linear function through `points` (increasing in `key(p).0`) at `x`.
fn interpolate(points: &[(f64, f64)], x: f64, key: impl Fn((f64, f64)) -> (f64, f64)) -> Option<f64> {
    let (first, last) = (key(*points.first()?), key(*points.last()?));
    if !(first.0 <= x && x <= last.0) {
        return None;
    }
    for w in points.windows(2) {
        let (a, b) = (key(w[0]), key(w[1]));
        if x == b.0 {
            return Some(b.1);
        }
        if x < b.0 {
            return Some(a.1 + (x - a.0) / (b.0 - a.0) * (b.1 - a.1));
        }
    }
    Some(first.1)
}

/// One statistic of an adaptive point against the frontier, with its bootstrap interval.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrontierStat {
    /// The statistic on the episodes as they are; `None` where the frontier does not reach the
    /// point (see `why`).
    pub value: Option<f64>,
    /// 95% bootstrap percentile interval; `None` when fewer than 95% of the resamples define the
    /// statistic (see `why`).
    pub ci: Option<[f64; 2]>,
    /// Share of the resamples (0..=1) in which the statistic is defined.
    pub defined: f64,
    /// Why `value` or `ci` is missing, as the tables print it.
    pub why: Option<String>,
}

/// One scheme's point in one (group, setting), and for an adaptive scheme its place against the
/// fixed-k frontier.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrontierRow {
    /// `short`, `long` or `overall` (as the group table has them).
    pub group: String,
    /// Setting.
    pub setting: String,
    /// Scheme.
    pub scheme: String,
    /// `K` of a `fixed:K` scheme; `None` for the others.
    pub k: Option<usize>,
    /// Tasks of the group the scheme ran.
    pub tasks: usize,
    /// Episodes, pooled over the tasks.
    pub episodes: usize,
    /// Successful episodes, pooled over the tasks.
    pub successes: usize,
    /// Mean SR (%) over the tasks.
    pub sr: f64,
    /// 95% Wilson score interval (%) of the pooled `successes / episodes`.
    pub sr_ci: [f64; 2],
    /// WAM calls per episode (all episodes, failed included): the mean over tasks of each task's
    /// mean.
    pub calls: f64,
    /// 95% bootstrap percentile interval of `calls` (episodes resampled within each task).
    pub calls_ci: Option<[f64; 2]>,
    /// Milliseconds inside the WAM per episode (all episodes), the mean over tasks of each task's
    /// mean.
    pub model_ms: f64,
    /// 95% bootstrap percentile interval of `model_ms`.
    pub model_ms_ci: Option<[f64; 2]>,
    /// A `fixed:K` point kept on the calls envelope.
    pub on_calls_frontier: bool,
    /// A `fixed:K` point kept on the WAM-ms envelope.
    pub on_model_ms_frontier: bool,
    /// Adaptive schemes: SR minus the calls envelope's SR at this point's calls (SR points).
    pub dsr_at_calls: Option<FrontierStat>,
    /// Adaptive schemes: calls over the calls envelope's calls at this point's SR.
    pub calls_at_sr: Option<FrontierStat>,
    /// Adaptive schemes: SR minus the WAM-ms envelope's SR at this point's WAM ms (SR points; the
    /// table's dSR@ms; the names of timing-derived fields contain `_ms`).
    pub dsr_at_model_ms: Option<FrontierStat>,
    /// Adaptive schemes: WAM ms over the WAM-ms envelope's at this point's SR (the table's ms@SR).
    pub model_ms_at_sr: Option<FrontierStat>,
}

/// The episodes of one (scheme, task, setting): success (0 or 1), calls and WAM ms of each.
struct Cell {
    ok: Vec<f64>,
    calls: Vec<f64>,
    ms: Vec<f64>,
}

/// One scheme's cells in a (group, setting).
struct Scheme<'a> {
    name: &'a str,
    cells: Vec<&'a Cell>,
}

/// (SR %, calls per episode, WAM ms per episode): means over cells of each cell's mean.
type Point = [f64; 3];

fn point(cells: &[&Cell]) -> Point {
    let mut acc = [0.0; 3];
    for c in cells {
        let n = c.ok.len() as f64;
        acc[0] += c.ok.iter().sum::<f64>() / n;
        acc[1] += c.calls.iter().sum::<f64>() / n;
        acc[2] += c.ms.iter().sum::<f64>() / n;
    }
    let m = cells.len() as f64;
    [100.0 * acc[0] / m, acc[1] / m, acc[2] / m]
}

/// [`point`] of one resample: every cell's episodes drawn with replacement within the cell.
fn resampled_point(cells: &[&Cell], rng: &mut SplitMix64) -> Point {
    let mut acc = [0.0; 3];
    for c in cells {
        let n = c.ok.len();
        let mut s = [0.0; 3];
        for _ in 0..n {
            let j = rng.below(n);
            s[0] += c.ok[j];
            s[1] += c.calls[j];
            s[2] += c.ms[j];
        }
        for (a, s) in acc.iter_mut().zip(s) {
            *a += s / n as f64;
        }
    }
    let m = cells.len() as f64;
    [100.0 * acc[0] / m, acc[1] / m, acc[2] / m]
}

/// `cost / frontier`, where the frontier's cost is positive.
fn ratio(cost: f64, frontier: Option<f64>) -> Option<f64> {
    frontier.filter(|c| *c > 0.0).map(|c| cost / c)
}

/// `[dSR@calls, calls@SR, dSR@ms, ms@SR]` of point `p` against the two envelopes.
fn statistics(by_calls: &Envelope, by_ms: &Envelope, p: Point) -> [Option<f64>; 4] {
    [
        by_calls.sr_at(p[1]).map(|e| p[0] - e),
        ratio(p[1], by_calls.cost_at(p[0])),
        by_ms.sr_at(p[2]).map(|e| p[0] - e),
        ratio(p[2], by_ms.cost_at(p[0])),
    ]
}

/// The defined values of every adaptive scheme's four statistics over `resamples` resamples.
fn bootstrap(
    schemes: &[Scheme<'_>],
    fixed: &[usize],
    judged: &[usize],
    resamples: usize,
    seed: u64,
) -> Vec<[Vec<f64>; 4]> {
    let mut rng = SplitMix64(seed);
    let mut points = vec![[0.0; 3]; schemes.len()];
    let (mut by_calls, mut by_ms) = (Envelope::default(), Envelope::default());
    let mut out: Vec<[Vec<f64>; 4]> =
        judged.iter().map(|_| std::array::from_fn(|_| Vec::with_capacity(resamples))).collect();
    for _ in 0..resamples {
        for &i in fixed.iter().chain(judged) {
            points[i] = resampled_point(&schemes[i].cells, &mut rng);
        }
        by_calls.rebuild(fixed.iter().map(|&i| (points[i][1], points[i][0])));
        by_ms.rebuild(fixed.iter().map(|&i| (points[i][2], points[i][0])));
        for (values, &i) in out.iter_mut().zip(judged) {
            for (v, s) in values.iter_mut().zip(statistics(&by_calls, &by_ms, points[i])) {
                if let Some(s) = s {
                    v.push(s);
                }
            }
        }
    }
    out
}

/// Why the frontier does not reach a point: on the cost axis (`sr_axis` false: the point's cost
/// `x` is outside the envelope's costs) or on the SR axis.
fn why_undefined(env: &Envelope, names: &[&str], x: f64, sr_axis: bool, unit: &str) -> String {
    let (Some(&(c0, s0)), Some(&(c1, s1))) = (env.points().first(), env.points().last()) else {
        return "no fixed:K scheme ran".into();
    };
    let name = |j: usize| env.kept().get(j).and_then(|&i| names.get(i)).copied().unwrap_or("?");
    let last = env.kept().len().saturating_sub(1);
    match sr_axis {
        false if x < c0 => format!("below the cheapest fixed k ({}: {c0:.2} {unit})", name(0)),
        false if x > c1 => format!("above the costliest fixed k ({}: {c1:.2} {unit})", name(last)),
        true if x < s0 => format!("below every fixed k's SR (lowest: {}, {s0:.1}%)", name(0)),
        true if x > s1 => format!("above every fixed k's SR (highest: {}, {s1:.1}%)", name(last)),
        true => format!("the frontier's cost at this SR is 0 {unit}"),
        false => "undefined".into(),
    }
}

/// A statistic from its value on the data and its defined resample values.
fn stat(
    value: Option<f64>,
    why: impl FnOnce() -> String,
    mut samples: Vec<f64>,
    resamples: usize,
) -> FrontierStat {
    let defined = if resamples == 0 { 0.0 } else { samples.len() as f64 / resamples as f64 };
    let enough = resamples > 0 && samples.len() as f64 >= MIN_DEFINED * resamples as f64;
    let ci = enough.then(|| {
        samples.sort_by(f64::total_cmp);
        [linear(&samples, 0.025), linear(&samples, 0.975)]
    });
    let why = match (value, ci) {
        (None, _) => Some(why()),
        (Some(_), None) => Some(format!(
            "no interval: defined in {:.1}% of resamples, fewer than {:.0}%",
            100.0 * defined,
            100.0 * MIN_DEFINED
        )),
        _ => None,
    };
    FrontierStat { value, ci, defined, why }
}

/// The rows of one (group, setting), in `schemes` order, with `resamples` bootstrap resamples.
fn group_rows(group: &str, setting: &str, schemes: &[Scheme<'_>], resamples: usize) -> Vec<FrontierRow> {
    let names: Vec<&str> = schemes.iter().map(|s| s.name).collect();
    let points: Vec<Point> = schemes.iter().map(|s| point(&s.cells)).collect();
    let fixed: Vec<usize> = (0..schemes.len()).filter(|&i| fixed_k(names[i]).is_some()).collect();
    let judged: Vec<usize> = (0..schemes.len()).filter(|&i| adaptive(names[i])).collect();
    let fixed_names: Vec<&str> = fixed.iter().map(|&i| names[i]).collect();
    let by_calls = Envelope::new(&fixed.iter().map(|&i| (points[i][1], points[i][0])).collect::<Vec<_>>());
    let by_ms = Envelope::new(&fixed.iter().map(|&i| (points[i][2], points[i][0])).collect::<Vec<_>>());
    let mut samples = if fixed.is_empty() || judged.is_empty() {
        judged.iter().map(|_| Default::default()).collect()
    } else {
        bootstrap(schemes, &fixed, &judged, resamples, FRONTIER_SEED)
    };
    let mut out = Vec::with_capacity(schemes.len());
    for (i, s) in schemes.iter().enumerate() {
        let p = points[i];
        let column = |f: fn(&Cell) -> &[f64]| -> Option<[f64; 2]> {
            let cols: Vec<&[f64]> = s.cells.iter().map(|c| f(c)).collect();
            bootstrap_mean_of_means(&cols, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED)
        };
        let episodes = s.cells.iter().map(|c| c.ok.len()).sum();
        let successes = s.cells.iter().map(|c| c.ok.iter().filter(|&&o| o > 0.0).count()).sum();
        let on = |env: &Envelope| fixed.iter().position(|&f| f == i).is_some_and(|j| env.kept().contains(&j));
        let mut row = FrontierRow {
            group: group.into(),
            setting: setting.into(),
            scheme: s.name.into(),
            k: fixed_k(s.name),
            tasks: s.cells.len(),
            episodes,
            successes,
            sr: p[0],
            sr_ci: wilson(successes, episodes, Z95).map(|p| 100.0 * p),
            calls: p[1],
            calls_ci: column(|c| &c.calls),
            model_ms: p[2],
            model_ms_ci: column(|c| &c.ms),
            on_calls_frontier: on(&by_calls),
            on_model_ms_frontier: on(&by_ms),
            dsr_at_calls: None,
            calls_at_sr: None,
            dsr_at_model_ms: None,
            model_ms_at_sr: None,
        };
        if let Some(j) = judged.iter().position(|&a| a == i) {
            let [v0, v1, v2, v3] = statistics(&by_calls, &by_ms, p);
            let [s0, s1, s2, s3] = std::mem::take(&mut samples[j]);
            let fx = &fixed_names;
            row.dsr_at_calls =
                Some(stat(v0, || why_undefined(&by_calls, fx, p[1], false, "calls/ep"), s0, resamples));
            row.calls_at_sr =
                Some(stat(v1, || why_undefined(&by_calls, fx, p[0], true, "calls/ep"), s1, resamples));
            row.dsr_at_model_ms =
                Some(stat(v2, || why_undefined(&by_ms, fx, p[2], false, "WAM ms/ep"), s2, resamples));
            row.model_ms_at_sr =
                Some(stat(v3, || why_undefined(&by_ms, fx, p[0], true, "WAM ms/ep"), s3, resamples));
        }
        out.push(row);
    }
    out
}

/// Every scheme's point against the fixed-k frontier, per setting and group (the group table's
/// groups), from the episodes in `reports` (those of one backbone and runtime); `summary` is
/// theirs and decides the groups. Rows follow setting, then group, then `summary`'s scheme order.
pub(super) fn frontier(summary: &Summary, reports: &[EpisodeReport]) -> Vec<FrontierRow> {
    frontier_with(summary, reports, BOOTSTRAP_RESAMPLES)
}

fn frontier_with(summary: &Summary, reports: &[EpisodeReport], resamples: usize) -> Vec<FrontierRow> {
    let kind = task_kinds(summary);
    let mut cells: BTreeMap<(&str, &str, &str), Cell> = BTreeMap::new();
    for r in reports {
        let c = cells.entry((&r.scheme, &r.task, &r.setting)).or_insert_with(|| Cell {
            ok: Vec::new(),
            calls: Vec::new(),
            ms: Vec::new(),
        });
        c.ok.push(if r.success { 1.0 } else { 0.0 });
        c.calls.push(r.calls as f64);
        c.ms.push(1000.0 * r.model_seconds);
    }
    let mut settings: Vec<&str> = Vec::new();
    let mut tasks: Vec<&str> = Vec::new();
    for r in &summary.rows {
        if !settings.contains(&r.setting.as_str()) {
            settings.push(&r.setting);
        }
        if !tasks.contains(&r.task.as_str()) {
            tasks.push(&r.task);
        }
    }
    let mut out = Vec::new();
    for setting in &settings {
        for group in group_names(&kind) {
            let schemes: Vec<Scheme<'_>> = summary
                .schemes()
                .into_iter()
                .map(|name| Scheme {
                    name,
                    cells: tasks
                        .iter()
                        .filter(|t| group == "overall" || kind.get(*t) == Some(&group))
                        .filter_map(|t| cells.get(&(name, *t, *setting)))
                        .collect(),
                })
                .filter(|s| !s.cells.is_empty())
                .collect();
            out.extend(group_rows(group, setting, &schemes, resamples));
        }
    }
    out
}

fn signed(v: f64, prec: usize) -> String {
    format!("{v:+.prec$}")
}

/// A statistic as a table cell: the value and its interval, or a dash and why.
fn stat_cell(s: Option<&FrontierStat>, fmt: fn(f64) -> String) -> String {
    let Some(s) = s else { return "–".into() };
    match (s.value, s.ci) {
        (Some(v), Some([lo, hi])) => format!("{} [{}, {}]", fmt(v), fmt(lo), fmt(hi)),
        (Some(v), None) => format!("{} ({})", fmt(v), s.why.as_deref().unwrap_or("no interval")),
        (None, _) => format!("– ({})", s.why.as_deref().unwrap_or("undefined")),
    }
}

fn fmt_dsr(v: f64) -> String {
    signed(v, 1)
}

fn fmt_ratio(v: f64) -> String {
    format!("{v:.2}")
}

/// The kept fixed points of one (group, setting) on one axis, in cost order.
fn kept<'a>(rows: &[&'a FrontierRow], ms: bool) -> Vec<&'a FrontierRow> {
    let mut v: Vec<&FrontierRow> = rows
        .iter()
        .copied()
        .filter(|r| if ms { r.on_model_ms_frontier } else { r.on_calls_frontier })
        .collect();
    v.sort_by(|a, b| if ms { a.model_ms.total_cmp(&b.model_ms) } else { a.calls.total_cmp(&b.calls) });
    v
}

/// The `### Against the fixed-k frontier` subsection of one backbone: a legend, then per setting a
/// table of the adaptive schemes and a line per group listing the envelope's kept fixed points.
pub(super) fn frontier_markdown(backbone: &str, rows: &[FrontierRow]) -> String {
    let mut s = format!(
        "\n### Against the fixed-k frontier{}\n\n",
        if is_planner(backbone) { PRIVILEGED } else { "" }
    );
    if !rows.iter().any(|r| r.k.is_some()) {
        s.push_str("No `fixed:K` scheme ran, so there is no fixed-k frontier to compare with.\n");
        return s;
    }
    s.push_str(&format!(
        "The frontier is the Pareto-optimal `fixed:K` points of a group and setting (SR against cost, calls and WAM ms per episode counting every episode, failed ones included), joined by straight lines and undefined outside them. dSR@calls = the scheme's SR minus the frontier's SR at the scheme's calls per episode (SR points; above 0: more success than fixed k at the same cost); calls@SR = the scheme's calls per episode over the frontier's calls at the scheme's SR (below 1: cheaper than fixed k at the same success). dSR@ms and ms@SR are the same on WAM ms per episode. Brackets: SR with its 95% Wilson interval, the rest 95% bootstrap percentile intervals ({BOOTSTRAP_RESAMPLES} resamples of the episodes within every scheme, task and setting, fixed-k ones included, so the frontier's own uncertainty counts; an interval is given when at least {:.0}% of the resamples define the number).\n",
        100.0 * MIN_DEFINED
    ));
    let mut settings: Vec<&str> = Vec::new();
    for r in rows {
        if !settings.contains(&r.setting.as_str()) {
            settings.push(&r.setting);
        }
    }
    for setting in settings {
        let of: Vec<&FrontierRow> = rows.iter().filter(|r| r.setting == setting).collect();
        s.push_str(&format!("\n{setting}:\n\n"));
        if of.iter().any(|r| r.dsr_at_calls.is_some()) {
            s.push_str(
                "| group | scheme | SR | calls/ep | WAM ms/ep | dSR@calls | calls@SR | dSR@ms | ms@SR |\n|---|---|---:|---:|---:|---:|---:|---:|---:|\n",
            );
            for r in of.iter().filter(|r| r.dsr_at_calls.is_some()) {
                s.push_str(&format!(
                    "| {} | {} | {:.1}{} | {:.2}{} | {:.2} | {} | {} | {} | {} |\n",
                    r.group,
                    r.scheme,
                    r.sr,
                    format_ci(r.sr_ci, 1),
                    r.calls,
                    r.calls_ci.map_or(String::new(), |ci| format_ci(ci, 2)),
                    r.model_ms,
                    stat_cell(r.dsr_at_calls.as_ref(), fmt_dsr),
                    stat_cell(r.calls_at_sr.as_ref(), fmt_ratio),
                    stat_cell(r.dsr_at_model_ms.as_ref(), fmt_dsr),
                    stat_cell(r.model_ms_at_sr.as_ref(), fmt_ratio),
                ));
            }
            s.push('\n');
        } else {
            s.push_str("No adaptive scheme ran.\n\n");
        }
        let mut groups: Vec<&str> = Vec::new();
        for r in &of {
            if !groups.contains(&r.group.as_str()) {
                groups.push(&r.group);
            }
        }
        for group in groups {
            let g: Vec<&FrontierRow> = of.iter().copied().filter(|r| r.group == group).collect();
            let list = |ms: bool| {
                let v: Vec<String> = kept(&g, ms)
                    .iter()
                    .map(|r| {
                        format!("{} ({:.2}, {:.1}%)", r.scheme, if ms { r.model_ms } else { r.calls }, r.sr)
                    })
                    .collect();
                if v.is_empty() { "none".to_string() } else { v.join(" → ") }
            };
            let off: Vec<&str> = g
                .iter()
                .filter(|r| r.k.is_some() && !r.on_calls_frontier)
                .map(|r| r.scheme.as_str())
                .collect();
            s.push_str(&format!(
                "- {group} frontier (fixed k kept, cost order): by calls/ep {}; by WAM ms/ep {}; off the calls frontier: {}.\n",
                list(false),
                list(true),
                if off.is_empty() { "none".to_string() } else { off.join(", ") }
            ));
        }
    }
    s
}

/// The frontier plots of one backbone and runtime: per group and setting with a fixed-k point,
/// `frontier_<backbone>_<runtime>_<group>_<setting>.png` (SR against calls per episode).
pub(super) fn write_plots(dir: &Path, backbone: &str, runtime: &str, rows: &[FrontierRow]) -> Result<()> {
    let mut keys: Vec<(&str, &str)> = Vec::new();
    for r in rows {
        if !keys.contains(&(r.group.as_str(), r.setting.as_str())) {
            keys.push((&r.group, &r.setting));
        }
    }
    for (group, setting) in keys {
        let g: Vec<&FrontierRow> = rows.iter().filter(|r| r.group == group && r.setting == setting).collect();
        if !g.iter().any(|r| r.k.is_some()) {
            continue;
        }
        let envelope: Vec<(f64, f64)> = kept(&g, false).iter().map(|r| (r.calls, r.sr)).collect();
        let marker = |r: &FrontierRow, label: String| Marker {
            label,
            x: r.calls,
            y: r.sr,
            x_ci: r.calls_ci,
            y_ci: Some(r.sr_ci),
        };
        let fixed: Vec<Marker> = g.iter().filter_map(|r| r.k.map(|k| marker(r, format!("k={k}")))).collect();
        let judged: Vec<Marker> =
            g.iter().filter(|r| r.dsr_at_calls.is_some()).map(|r| marker(r, r.scheme.clone())).collect();
        let name =
            format!("frontier_{}_{}_{}_{}.png", slug(backbone), slug(runtime), slug(group), slug(setting));
        frontier_chart(
            &dir.join(name),
            &format!("{} / {runtime}: {group} tasks, {setting}: SR against calls", backbone_label(backbone)),
            "WAM calls per episode (failed episodes included)",
            &envelope,
            &fixed,
            &judged,
        )?;
    }
    Ok(())
}

/// The regime plots of a run folder: per group and setting, each adaptive scheme's calls@SR
/// (`regime_calls_<group>_<setting>.png`) and dSR@calls (`regime_dsr_<group>_<setting>.png`)
/// against each backbone's `fixed:24` SR, one series per scheme; written where at least one
/// backbone has `fixed:24` and a defined value.
pub(super) fn write_regime_plots(dir: &Path, results: &[BackboneResults]) -> Result<()> {
    /// One backbone's point of one scheme: its fixed:24 SR, calls@SR, dSR@calls, privileged.
    struct Regime {
        x: f64,
        calls: Option<f64>,
        dsr: Option<f64>,
        privileged: bool,
    }
    type Schemes<'a> = Vec<(&'a str, Vec<Regime>)>;
    let mut by: Vec<((&str, &str), Schemes<'_>)> = Vec::new();
    for b in results {
        for r in b.frontier.iter().filter(|r| r.dsr_at_calls.is_some()) {
            let Some(base) = b
                .frontier
                .iter()
                .find(|x| x.scheme == "fixed:24" && x.group == r.group && x.setting == r.setting)
            else {
                continue;
            };
            let key = (r.group.as_str(), r.setting.as_str());
            let i = by.iter().position(|(k, _)| *k == key).unwrap_or_else(|| {
                by.push((key, Vec::new()));
                by.len() - 1
            });
            let schemes = &mut by[i].1;
            let j = schemes.iter().position(|(s, _)| *s == r.scheme).unwrap_or_else(|| {
                schemes.push((&r.scheme, Vec::new()));
                schemes.len() - 1
            });
            let value = |s: &Option<FrontierStat>| s.as_ref().and_then(|s| s.value);
            schemes[j].1.push(Regime {
                x: base.sr,
                calls: value(&r.calls_at_sr),
                dsr: value(&r.dsr_at_calls),
                privileged: is_planner(&b.backbone),
            });
        }
    }
    for ((group, setting), schemes) in &by {
        let any_privileged = schemes.iter().any(|(_, p)| p.iter().any(|q| q.privileged));
        let note = if any_privileged { " (incl. privileged: reads the simulator)" } else { "" };
        for (calls, file, y_label, reference) in [
            (true, "calls", "calls@SR (below 1: cheaper than fixed k)", 1.0f64),
            (false, "dsr", "dSR@calls (SR points; above 0: better than fixed k)", 0.0),
        ] {
            let mut series: Vec<Series> = schemes
                .iter()
                .map(|(scheme, points)| {
                    let mut p: Vec<(f64, f64)> = points
                        .iter()
                        .filter_map(|q| (if calls { q.calls } else { q.dsr }).map(|y| (q.x, y)))
                        .collect();
                    p.sort_by(|a, b| a.0.total_cmp(&b.0));
                    Series { label: scheme.to_string(), points: p, dashed: true }
                })
                .filter(|s| !s.points.is_empty())
                .collect();
            if series.is_empty() {
                continue;
            }
            let ys = series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
            let (lo, hi) = ys.fold((reference, reference), |(a, b), y| (a.min(y), b.max(y)));
            let (x0, x1) = series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.0))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
            let y_range = if calls { (0.0, hi.max(1.0) * 1.15) } else { (lo - 5.0, hi + 5.0) };
            series.push(Series {
                label: if calls { "fixed-k frontier (1)".into() } else { "fixed-k frontier (0)".into() },
                points: vec![(x0, reference), (x1, reference)],
                dashed: true,
            });
            line_chart(
                &dir.join(format!("regime_{file}_{}_{}.png", slug(group), slug(setting))),
                &format!(
                    "{group}, {setting}: {} per backbone{note}",
                    if calls { "calls@SR" } else { "dSR@calls" }
                ),
                "the backbone's fixed:24 SR (%)",
                y_label,
                y_range,
                &series,
            )?;
        }
    }
    Ok(())
}

/// A statistic in a verdict line: `+2.1 [-1.0, +5.3] SR points`, or `undefined: why`.
fn verdict_stat(s: Option<&FrontierStat>, fmt: fn(f64) -> String, unit: &str) -> String {
    let Some(s) = s else { return "undefined".into() };
    match (s.value, s.ci) {
        (Some(v), Some([lo, hi])) => format!("{} [{}, {}]{unit}", fmt(v), fmt(lo), fmt(hi)),
        (Some(v), None) => format!("{}{unit} ({})", fmt(v), s.why.as_deref().unwrap_or("no interval")),
        (None, _) => format!("undefined: {}", s.why.as_deref().unwrap_or("no frontier")),
    }
}

/// One line per (backbone, runtime, setting) and scheme whose name starts with `tempowam`, in
/// group `overall` where there is one (else the only group): its dSR@calls and calls@SR with their
/// intervals, or why they are undefined, and the fixed k the frontier runs over, e.g.
/// `fastwam/ort clean: tempowam dSR@calls +2.1 [-1.0, +5.3] SR points, calls@SR 0.91 [0.80, 1.05]
/// (frontier: fixed:8..fixed:32)`.
pub fn verdict_lines(results: &[BackboneResults]) -> Vec<String> {
    let mut out = Vec::new();
    for b in results {
        let group = if b.frontier.iter().any(|r| r.group == "overall") {
            "overall"
        } else {
            match b.frontier.first() {
                Some(r) => r.group.as_str(),
                None => continue,
            }
        };
        let mut settings: Vec<&str> = Vec::new();
        for r in b.frontier.iter().filter(|r| r.group == group) {
            if !settings.contains(&r.setting.as_str()) {
                settings.push(&r.setting);
            }
        }
        for setting in settings {
            let g: Vec<&FrontierRow> =
                b.frontier.iter().filter(|r| r.group == group && r.setting == setting).collect();
            let ks: Vec<usize> = g.iter().filter(|r| r.on_calls_frontier).filter_map(|r| r.k).collect();
            let span = match (ks.iter().min(), ks.iter().max()) {
                (Some(a), Some(z)) if a == z => format!("frontier: fixed:{a}"),
                (Some(a), Some(z)) => format!("frontier: fixed:{a}..fixed:{z}"),
                _ => "no fixed-k frontier".into(),
            };
            for r in g.iter().filter(|r| r.scheme.starts_with("tempowam")) {
                out.push(format!(
                    "{}/{} {setting}: {} dSR@calls {}, calls@SR {} ({span})",
                    backbone_label(&b.backbone),
                    b.runtime,
                    r.scheme,
                    verdict_stat(r.dsr_at_calls.as_ref(), fmt_dsr, " SR points"),
                    verdict_stat(r.calls_at_sr.as_ref(), fmt_ratio, ""),
                ));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::groups::tests::eps;
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    fn row<'a>(rows: &'a [FrontierRow], group: &str, scheme: &str) -> &'a FrontierRow {
        rows.iter().find(|r| r.group == group && r.scheme == scheme).expect("a frontier row")
    }

    fn value(s: &Option<FrontierStat>) -> Option<f64> {
        s.as_ref().expect("an adaptive row").value
    }

    /// Fixed-k at (2 calls, 60%), (3, 50%: dominated) and (4, 80%), TempoWAM at (3, 75%).
    fn by_hand() -> Vec<EpisodeReport> {
        [
            eps("fixed:32", "a", 10, 6, |_| 2),
            eps("fixed:16", "a", 10, 5, |_| 3),
            eps("fixed:8", "a", 10, 8, |_| 4),
            eps("tempowam", "a", 20, 15, |_| 3),
        ]
        .concat()
    }

    fn rows_of(reports: &[EpisodeReport]) -> Vec<FrontierRow> {
        frontier(&Summary::from_reports(reports), reports)
    }

    #[test]
    fn a_dominated_fixed_point_is_dropped() {
        // (3, 50) is dominated by (2, 60); (2, 55) by (2, 60) at equal cost; the duplicate (2, 60)
        // is kept once, the first one.
        let e = Envelope::new(&[(3.0, 50.0), (2.0, 60.0), (4.0, 80.0), (2.0, 55.0), (2.0, 60.0)]);
        assert_eq!(e.points(), [(2.0, 60.0), (4.0, 80.0)]);
        assert_eq!(e.kept(), [1, 2]);
        // A costlier point with the same SR is dominated too.
        assert_eq!(Envelope::new(&[(2.0, 60.0), (5.0, 60.0)]).points(), [(2.0, 60.0)]);
    }

    #[test]
    fn the_envelope_interpolates_and_inverts() {
        let e = Envelope::new(&[(2.0, 60.0), (4.0, 80.0)]);
        assert_eq!(e.sr_at(3.0), Some(70.0));
        assert_eq!(e.cost_at(75.0), Some(3.5));
        assert_eq!((e.sr_at(2.0), e.sr_at(4.0)), (Some(60.0), Some(80.0)));
        assert_eq!((e.cost_at(60.0), e.cost_at(80.0)), (Some(2.0), Some(4.0)));
        // Three points: the second segment, (4, 80) to (8, 90): E(6) = 85, C(82.5) = 5.
        let e = Envelope::new(&[(2.0, 60.0), (8.0, 90.0), (4.0, 80.0)]);
        assert_eq!((e.sr_at(6.0), e.cost_at(82.5)), (Some(85.0), Some(5.0)));
    }

    #[test]
    fn the_envelope_is_undefined_outside_its_points() {
        let e = Envelope::new(&[(2.0, 60.0), (4.0, 80.0)]);
        assert_eq!((e.sr_at(1.99), e.sr_at(4.01)), (None, None));
        assert_eq!((e.cost_at(59.9), e.cost_at(80.1)), (None, None));
        assert_eq!(e.sr_at(f64::NAN), None);
        // One point: defined only at its cost and at its SR.
        let one = Envelope::new(&[(2.0, 60.0)]);
        assert_eq!((one.sr_at(2.0), one.cost_at(60.0)), (Some(60.0), Some(2.0)));
        assert_eq!((one.sr_at(2.1), one.sr_at(1.9), one.cost_at(61.0)), (None, None, None));
        let none = Envelope::new(&[]);
        assert_eq!((none.sr_at(2.0), none.cost_at(60.0)), (None, None));
    }

    #[test]
    fn dsr_at_calls_and_calls_at_sr_by_hand() {
        let rows = rows_of(&by_hand());
        assert_eq!(
            rows.iter().map(|r| r.scheme.as_str()).collect::<Vec<_>>(),
            ["fixed:32", "fixed:16", "fixed:8", "tempowam"]
        );
        assert!(rows.iter().all(|r| r.group == "short" && r.setting == "clean"));
        let k: Vec<(Option<usize>, bool)> = rows.iter().map(|r| (r.k, r.on_calls_frontier)).collect();
        assert_eq!(k, [(Some(32), true), (Some(16), false), (Some(8), true), (None, false)]);
        let t = row(&rows, "short", "tempowam");
        assert_eq!((t.tasks, t.episodes, t.successes), (1, 20, 15));
        assert!(close(t.sr, 75.0) && close(t.calls, 3.0) && close(t.model_ms, 3.0));
        assert_eq!(t.calls_ci, Some([3.0, 3.0]));
        // E(3) = 70 on (2, 60)-(4, 80): dSR@calls = 75 - 70 = +5; C(75) = 3.5: calls@SR = 3/3.5.
        // The model takes 1 ms per call, so the WAM-ms axis is the same.
        assert!(close(value(&t.dsr_at_calls).unwrap(), 5.0));
        assert!(close(value(&t.calls_at_sr).unwrap(), 3.0 / 3.5));
        assert!(close(value(&t.dsr_at_model_ms).unwrap(), 5.0));
        assert!(close(value(&t.model_ms_at_sr).unwrap(), 3.0 / 3.5));
        // Fixed rows carry no statistics.
        assert!(rows.iter().filter(|r| r.k.is_some()).all(|r| r.dsr_at_calls.is_none()));
        let md = frontier_markdown("mock", &rows);
        assert!(md.starts_with("\n### Against the fixed-k frontier\n\n"), "{md}");
        assert!(md.contains(
            "| group | scheme | SR | calls/ep | WAM ms/ep | dSR@calls | calls@SR | dSR@ms | ms@SR |"
        ));
        // Ten episodes a fixed k leave the frontier itself uncertain: in a fifth of the resamples
        // fixed:32 reaches fixed:8's SR, the frontier shrinks to one point and E(3) is undefined.
        assert!(md.contains("| short | tempowam | 75.0 [53.1, 88.8] | 3.00 [3.00, 3.00] | 3.00 | +5.0 (no interval: defined in 79.2% of resamples, fewer than 95%) | 0.86 (no interval: "), "{md}");
        assert!(md.contains("- short frontier (fixed k kept, cost order): by calls/ep fixed:32 (2.00, 60.0%) → fixed:8 (4.00, 80.0%); by WAM ms/ep fixed:32 (2.00, 60.0%) → fixed:8 (4.00, 80.0%); off the calls frontier: fixed:16.\n"), "{md}");
        assert!(!md.contains("| fixed:"), "fixed rows are not in the table: {md}");
    }

    #[test]
    fn points_off_the_frontier_say_why() {
        // fixed:32 at (2, 60%), fixed:8 at (4, 80%); tempowam at (1 call, 70%): cheaper than every
        // fixed k, so no dSR@calls, but calls@SR = 1 / C(70) = 1/3; aac at (4, 90%): above every
        // fixed k's SR, so no calls@SR, but dSR@calls = 90 - 80 = +10.
        let reports = [
            eps("fixed:32", "a", 10, 6, |_| 2),
            eps("fixed:8", "a", 10, 8, |_| 4),
            eps("tempowam", "a", 10, 7, |_| 1),
            eps("aac", "a", 10, 9, |_| 4),
        ]
        .concat();
        let rows = rows_of(&reports);
        let t = row(&rows, "short", "tempowam");
        let d = t.dsr_at_calls.as_ref().unwrap();
        assert_eq!((d.value, d.ci, d.defined), (None, None, 0.0));
        assert_eq!(d.why.as_deref(), Some("below the cheapest fixed k (fixed:32: 2.00 calls/ep)"));
        assert!(close(value(&t.calls_at_sr).unwrap(), 1.0 / 3.0));
        let a = row(&rows, "short", "aac");
        assert!(close(value(&a.dsr_at_calls).unwrap(), 10.0));
        let c = a.calls_at_sr.as_ref().unwrap();
        assert_eq!(c.value, None);
        assert_eq!(c.why.as_deref(), Some("above every fixed k's SR (highest: fixed:8, 80.0%)"));
        let md = frontier_markdown("mock", &rows);
        assert!(md.contains("| – (below the cheapest fixed k (fixed:32: 2.00 calls/ep)) |"), "{md}");
        assert!(md.contains("| – (above every fixed k's SR (highest: fixed:8, 80.0%)) |"), "{md}");
        let lines = verdict_lines(&[results("mock", &reports)]);
        assert_eq!(lines.len(), 1, "{lines:?}");
        assert!(
            lines[0].starts_with(
                "mock/native clean: tempowam dSR@calls undefined: below the cheapest fixed k (fixed:32: 2.00 calls/ep), calls@SR 0.33"
            ),
            "{lines:?}"
        );
        assert!(lines[0].ends_with(" (frontier: fixed:8..fixed:32)"), "{lines:?}");
    }

    #[test]
    fn without_fixed_k_there_is_no_frontier() {
        let reports = [eps("fixed", "a", 10, 6, |_| 2), eps("tempowam", "a", 10, 7, |_| 1)].concat();
        let rows = rows_of(&reports);
        // `fixed` alone (k from the config) is neither a frontier point nor judged.
        assert!(row(&rows, "short", "fixed").dsr_at_calls.is_none());
        let t = row(&rows, "short", "tempowam");
        assert_eq!(t.dsr_at_calls.as_ref().unwrap().why.as_deref(), Some("no fixed:K scheme ran"));
        assert!(frontier_markdown("mock", &rows).contains("No `fixed:K` scheme ran"));
        let lines = verdict_lines(&[results("mock", &reports)]);
        assert!(
            lines[0].ends_with("calls@SR undefined: no fixed:K scheme ran (no fixed-k frontier)"),
            "{lines:?}"
        );
    }

    /// 100 episodes each: fixed:32 at (2, 40%), fixed:8 at (4, 90%), tempowam at (2.5, 65%).
    fn wide() -> Vec<EpisodeReport> {
        [
            eps("fixed:32", "a", 100, 40, |_| 2),
            eps("fixed:8", "a", 100, 90, |_| 4),
            eps("tempowam", "a", 100, 65, |i| 2 + i % 2),
            eps("rival", "a", 100, 90, |_| 3),
        ]
        .concat()
    }

    #[test]
    fn the_bootstrap_interval_holds_the_estimate_and_repeats() {
        let reports = wide();
        let rows = rows_of(&reports);
        assert_eq!(rows, rows_of(&reports), "the same episodes give the same report");
        let t = row(&rows, "short", "tempowam");
        // E(2.5) = 40 + 0.25 * 50 = 52.5: dSR = 12.5; C(65) = 2 + 0.5 * 2 = 3: calls@SR = 2.5/3.
        assert!(close(value(&t.dsr_at_calls).unwrap(), 12.5));
        assert!(close(value(&t.calls_at_sr).unwrap(), 2.5 / 3.0));
        for s in [&t.dsr_at_calls, &t.calls_at_sr, &t.dsr_at_model_ms, &t.model_ms_at_sr] {
            let s = s.as_ref().unwrap();
            let (v, [lo, hi]) = (s.value.unwrap(), s.ci.expect("an interval"));
            assert!(lo < v && v < hi, "{lo} {v} {hi}");
            assert!(s.defined >= 0.95 && s.why.is_none(), "{s:?}");
        }
        let [lo, hi] = t.dsr_at_calls.as_ref().unwrap().ci.unwrap();
        // The interval counts both the scheme's and the frontier's noise: wider than +-5 points.
        assert!(hi - lo > 10.0 && hi - lo < 40.0, "{lo} {hi}");
        // Another seed would give another interval: the rows' intervals come from FRONTIER_SEED.
        let summary = Summary::from_reports(&reports);
        let fewer = frontier_with(&summary, &reports, 500);
        assert_ne!(row(&fewer, "short", "tempowam").dsr_at_calls, t.dsr_at_calls);
    }

    #[test]
    fn an_interval_needs_95_percent_of_resamples() {
        // rival's SR (90%) is fixed:8's, the frontier's top: C(90) = 4, calls@SR = 3/4, but about
        // half the resamples put rival above fixed:8, where calls@SR is undefined.
        let rows = rows_of(&wide());
        let c = row(&rows, "short", "rival").calls_at_sr.clone().unwrap();
        assert!(close(c.value.unwrap(), 0.75));
        assert_eq!(c.ci, None);
        assert!(c.defined > 0.2 && c.defined < 0.9, "{c:?}");
        let why = c.why.unwrap();
        assert!(
            why.starts_with("no interval: defined in ") && why.ends_with("% of resamples, fewer than 95%"),
            "{why}"
        );
        assert!(frontier_markdown("mock", &rows).contains(&format!("| 0.75 ({why}) |")));
    }

    fn results(backbone: &str, reports: &[EpisodeReport]) -> BackboneResults {
        let summary = Summary::from_reports(reports);
        BackboneResults {
            backbone: backbone.into(),
            runtime: "native".into(),
            groups: super::super::groups::groups(&summary, reports),
            frontier: frontier(&summary, reports),
            replans: Vec::new(),
            summary,
        }
    }

    #[test]
    fn a_verdict_per_setting_in_the_overall_group() {
        // Task a is short (the baseline makes 2 calls), b long (12): three groups, one verdict.
        let mut reports = [
            eps("fixed:32", "a", 10, 6, |_| 2),
            eps("fixed:32", "b", 10, 6, |_| 12),
            eps("fixed:8", "a", 10, 8, |_| 4),
            eps("fixed:8", "b", 10, 8, |_| 24),
            eps("tempowam", "a", 10, 7, |_| 3),
            eps("tempowam", "b", 10, 7, |_| 18),
            eps("aac", "a", 10, 7, |_| 3),
        ]
        .concat();
        let randomized: Vec<EpisodeReport> =
            reports.iter().cloned().map(|r| EpisodeReport { setting: "randomized".into(), ..r }).collect();
        reports.extend(randomized);
        let b = results("fastwam", &reports);
        let groups: Vec<&str> = b.frontier.iter().map(|r| r.group.as_str()).collect();
        assert!(groups.contains(&"short") && groups.contains(&"long") && groups.contains(&"overall"));
        // Overall: fixed:32 (7, 60%), fixed:8 (14, 80%), tempowam (10.5, 70%): E(10.5) = 70, so
        // dSR@calls = 0 and C(70) = 10.5, calls@SR = 1.
        let o = row(&b.frontier, "overall", "tempowam");
        assert!(close(value(&o.dsr_at_calls).unwrap(), 0.0) && close(value(&o.calls_at_sr).unwrap(), 1.0));
        let lines = verdict_lines(&[b]);
        assert_eq!(lines.len(), 2, "one per setting, tempowam only: {lines:?}");
        assert!(
            lines[0].starts_with("fastwam/native clean: tempowam dSR@calls +0.0 SR points ("),
            "{lines:?}"
        );
        assert!(lines[0].contains(", calls@SR 1.00 ("), "{lines:?}");
        assert!(lines[0].ends_with(" (frontier: fixed:8..fixed:32)"), "{lines:?}");
        assert!(lines[1].starts_with("fastwam/native randomized: tempowam "), "{lines:?}");
    }

    #[test]
    fn a_privileged_backbone_is_labelled() {
        assert!(is_planner("planner") && is_planner("planner(strength=0.5)") && !is_planner("fastwam"));
        assert_eq!(backbone_label("planner"), "planner (privileged: reads the simulator)");
        assert_eq!(backbone_label("zoo/fastwam-s2"), "zoo/fastwam-s2");
        let reports = by_hand();
        let rows = rows_of(&reports);
        assert!(
            frontier_markdown("planner", &rows)
                .starts_with("\n### Against the fixed-k frontier (privileged: reads the simulator)\n")
        );
        assert!(!frontier_markdown("fastwam", &rows).contains("privileged"));
        let lines = verdict_lines(&[results("planner", &reports)]);
        assert!(
            lines[0].starts_with("planner (privileged: reads the simulator)/native clean: tempowam"),
            "{lines:?}"
        );
    }

    #[test]
    fn plots_are_written_per_group_and_setting_and_across_backbones() {
        let dir = tempfile::tempdir().unwrap();
        let mut with_24 = by_hand();
        with_24.extend(eps("fixed:24", "a", 10, 7, |_| 3));
        let all = [results("fastwam", &with_24), results("planner", &with_24), results("motus", &by_hand())];
        for b in &all {
            write_plots(dir.path(), &b.backbone, &b.runtime, &b.frontier).unwrap();
        }
        write_regime_plots(dir.path(), &all).unwrap();
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "frontier_fastwam_native_short_clean.png",
                "frontier_motus_native_short_clean.png",
                "frontier_planner_native_short_clean.png",
                "regime_calls_short_clean.png",
                "regime_dsr_short_clean.png",
            ]
        );
        // Without fixed:24 anywhere there is no regime plot.
        let dir = tempfile::tempdir().unwrap();
        write_regime_plots(dir.path(), &all[2..]).unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
