//! Why TempoWAM replanned: every `Replan` decision of a run attributed to the term of the rule that
//! rejected the slice, and how long chunks ran.
//!
//! A decision continues iff `r = r~ / (kappa delta') >= threshold`. For a replan, the first of these
//! that holds names its cause (the recorded signals decide it; the threshold is the scheme's):
//!
//! 1. `fallback`: the monitor failed in this chunk and fixed execution's rule decided.
//! 2. `tail`: the candidate was a chunk's short tail (`n_t` below the episode's first slice).
//! 3. `past T_bar`: `u + n_t` reached `T_bar`, where `rho_need = (1 - v_prev) / n_t` asks for
//!    the rest of the task within one slice (recognised by `rho_need n_t = 1 - v_prev`).
//! 4. `EMA`: with `kappa` held at the episode's first value (`kappa_task`) it would have continued.
//! 5. `kappa_task`: with `kappa = 1` (no offline calibration) it would have continued.
//! 6. `delta'`: with `delta'` at its lower clip bound it would have continued.
//! 7. `rate`: none of those: the raw ratio itself is below `delta_min x threshold`, the monitor
//!    reads the slice as too slow (or backward: `r~ < 0`).

use std::collections::BTreeMap;

use serde::Serialize;
use tempo_core::{Decision, EpisodeReport};

/// The causes, in the order they are tested.
pub const CAUSES: [&str; 7] = ["fallback", "tail", "past T_bar", "EMA", "kappa_task", "delta'", "rate"];

/// The replans of one (scheme, setting) and the lengths its chunks ran.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ReplanRow {
    /// Scheme.
    pub scheme: String,
    /// Setting.
    pub setting: String,
    /// Decisions made.
    pub decisions: usize,
    /// Of them, replans.
    pub replans: usize,
    /// Replans by cause, in the order of [`CAUSES`].
    pub causes: [usize; 7],
    /// Chunks by how many of their actions ran: `(executed, count)`, ascending.
    pub executed: Vec<(usize, usize)>,
    /// Mean actions executed per chunk.
    pub mean_executed: f64,
}

/// What a scheme's rule needs besides the recorded signals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RuleConstants {
    /// The continue threshold.
    pub threshold: f32,
    /// `delta'`'s lower clip bound.
    pub delta_min: f32,
}

/// The cause of one replan decision (an index into [`CAUSES`]); `kappa_task` is the episode's first
/// decision's `kappa` and `first_slice` its `n_t`.
pub fn cause(d: &tempo_core::DecisionRecord, kappa_task: f32, first_slice: usize, c: RuleConstants) -> usize {
    let s = &d.signals;
    if d.fallback || !s.ratio.is_finite() {
        return 0;
    }
    if d.n_t < first_slice {
        return 1;
    }
    if ((s.rho_need * d.n_t as f32) - (1.0 - s.v_prev)).abs() <= 1e-4 * (1.0 - s.v_prev).abs().max(1e-3) {
        return 2;
    }
    let continues = |kappa: f32, delta: f32| s.raw_ratio / (kappa * delta) >= c.threshold;
    if continues(kappa_task, s.delta) {
        3
    } else if continues(1.0, s.delta) {
        4
    } else if continues(s.kappa, c.delta_min) {
        5
    } else {
        6
    }
}

/// A row being filled: the row, chunk counts by actions run, chunks, actions run.
type Acc = (ReplanRow, BTreeMap<usize, usize>, usize, usize);

/// Attributes every replan of the TempoWAM episodes in `reports`; `constants` gives each scheme's
/// rule constants (`None`: not a TempoWAM scheme, left out), asked once per scheme.
pub fn replan_rows(
    reports: &[EpisodeReport],
    constants: impl Fn(&str) -> Option<RuleConstants>,
) -> Vec<ReplanRow> {
    let mut rows: BTreeMap<(String, String), Acc> = BTreeMap::new();
    let mut order: Vec<(String, String)> = Vec::new();
    let mut known: BTreeMap<&str, Option<RuleConstants>> = BTreeMap::new();
    for r in reports.iter().filter(|r| !r.decisions.is_empty()) {
        let Some(c) = *known.entry(&r.scheme).or_insert_with(|| constants(&r.scheme)) else { continue };
        let key = (r.scheme.clone(), r.setting.clone());
        if !rows.contains_key(&key) {
            order.push(key.clone());
        }
        let (row, lengths, chunks, executed) = rows.entry(key).or_insert_with(|| {
            (
                ReplanRow {
                    scheme: r.scheme.clone(),
                    setting: r.setting.clone(),
                    decisions: 0,
                    replans: 0,
                    causes: [0; 7],
                    executed: Vec::new(),
                    mean_executed: 0.0,
                },
                BTreeMap::new(),
                0,
                0,
            )
        });
        let first = &r.decisions[0];
        let (kappa_task, first_slice) = (first.signals.kappa, first.n_t);
        for d in &r.decisions {
            row.decisions += 1;
            if d.decision == Decision::Replan {
                row.replans += 1;
                row.causes[cause(d, kappa_task, first_slice, c)] += 1;
            }
        }
        for ch in &r.chunks {
            *lengths.entry(ch.executed).or_default() += 1;
            *chunks += 1;
            *executed += ch.executed;
        }
    }
    order
        .into_iter()
        .filter_map(|k| rows.remove(&k))
        .map(|(mut row, lengths, chunks, executed)| {
            row.executed = lengths.into_iter().collect();
            row.mean_executed = if chunks > 0 { executed as f64 / chunks as f64 } else { 0.0 };
            row
        })
        .collect()
}

/// The rows as a markdown table (empty when there are none).
pub fn replans_markdown(rows: &[ReplanRow]) -> String {
    if rows.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "Why TempoWAM replanned (each replan's cause: the first term of the rule without which the slice would have run; see `docs/ALGORITHM.md`):\n\n| scheme | setting | decisions | continue % |",
    );
    for c in CAUSES {
        md.push_str(&format!(" {c} |"));
    }
    md.push_str(" actions run per chunk (mean) | most common lengths |\n|---|---|---:|---:|");
    md.push_str(&"---:|".repeat(CAUSES.len()));
    md.push_str("---:|---|\n");
    for r in rows {
        let pct = |n: usize, of: usize| if of == 0 { 0.0 } else { 100.0 * n as f64 / of as f64 };
        md.push_str(&format!(
            "| {} | {} | {} | {:.1} |",
            r.scheme,
            r.setting,
            r.decisions,
            pct(r.decisions - r.replans, r.decisions)
        ));
        for &n in &r.causes {
            md.push_str(&format!(" {:.1} |", pct(n, r.decisions)));
        }
        let mut common = r.executed.clone();
        common.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let total: usize = r.executed.iter().map(|e| e.1).sum();
        let common: Vec<String> =
            common.iter().take(4).map(|(len, n)| format!("{len}: {:.0}%", pct(*n, total))).collect();
        md.push_str(&format!(" {:.1} | {} |\n", r.mean_executed, common.join(", ")));
    }
    md.push_str("\nCause columns are % of all decisions (they add up to 100 - continue %).\n");
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use tempo_core::{DecisionRecord, Signals, Stage};

    const C: RuleConstants = RuleConstants { threshold: 1.0, delta_min: 0.4 };

    fn decision(n_t: usize, raw: f32, kappa: f32, delta: f32, v_prev: f32, rho_need: f32) -> DecisionRecord {
        DecisionRecord {
            call: 0,
            t: 0,
            u: 10,
            n_t,
            decision: Decision::Replan,
            stage: Stage::easy("move"),
            fallback: false,
            signals: Signals {
                v_prev,
                v_t: 0.5,
                rho_cur: raw * rho_need,
                rho_need,
                raw_ratio: raw,
                kappa,
                delta,
                ratio: raw / (kappa * delta),
            },
        }
    }

    #[test]
    fn each_replan_is_charged_to_the_first_term_without_which_it_would_have_run() {
        // rho_need = 0.01 with n_t = 10 and v_prev = 0.5: not past T_bar (0.01 x 10 != 0.5).
        // r~ = 0.9, kappa 1.2 (the EMA rose from kappa_task 1.0), delta' 0.8: r = 0.9375 < 1; with
        // kappa_task: 0.9 / 0.8 = 1.125 -> the EMA rejected it.
        assert_eq!(cause(&decision(10, 0.9, 1.2, 0.8, 0.5, 0.01), 1.0, 10, C), 3);
        // kappa_task 1.3 itself too high, kappa = 1 would run: 0.9 / 0.8 >= 1 -> kappa_task.
        assert_eq!(cause(&decision(10, 0.9, 1.3, 0.8, 0.5, 0.01), 1.3, 10, C), 4);
        // r~ = 0.5: only delta' = 0.4 runs it (0.5 / 0.4 = 1.25) -> delta'.
        assert_eq!(cause(&decision(10, 0.5, 1.0, 0.8, 0.5, 0.01), 1.0, 10, C), 5);
        // r~ = 0.3 < 0.4: the rate itself.
        assert_eq!(cause(&decision(10, 0.3, 1.0, 0.8, 0.5, 0.01), 1.0, 10, C), 6);
        // Past T_bar: rho_need = (1 - 0.5) / 10 = 0.05.
        assert_eq!(cause(&decision(10, 0.3, 1.0, 0.8, 0.5, 0.05), 1.0, 10, C), 2);
        // A 2-action tail of a 32-action chunk after 30 ran.
        assert_eq!(cause(&decision(2, 0.3, 1.0, 0.8, 0.5, 0.01), 1.0, 10, C), 1);
        let mut fb = decision(10, 0.3, 1.0, 0.8, 0.5, 0.01);
        fb.fallback = true;
        assert_eq!(cause(&fb, 1.0, 10, C), 0);
    }

    #[test]
    fn rows_count_decisions_causes_and_chunk_lengths() {
        let mut ep = crate::eval::groups::tests::eps("tempowam", "a", 1, 1, |_| 2).remove(0);
        let mut cont = decision(10, 2.0, 1.0, 0.8, 0.2, 0.01);
        cont.decision = Decision::Continue;
        ep.decisions = vec![cont, decision(10, 0.3, 1.0, 0.8, 0.5, 0.01)];
        let rows = replan_rows(&[ep.clone()], |s| (s == "tempowam").then_some(C));
        assert_eq!(rows.len(), 1);
        let r = &rows[0];
        assert_eq!((r.decisions, r.replans), (2, 1));
        assert_eq!(r.causes, [0, 0, 0, 0, 0, 0, 1]);
        let md = replans_markdown(&rows);
        assert!(md.contains("| tempowam | clean | 2 | 50.0 |"), "{md}");
        assert!(replan_rows(&[ep], |_| None).is_empty(), "non-TempoWAM schemes are left out");
    }
}
