//! `tempo experts`: success rate and episode length of every task's scripted expert.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use tempo_adapters::suite::{self, BenchEnv, Setting, SuiteTask, expert_episode};

use crate::bar::progress_bar;
use crate::output::{Table, write_json};
use crate::pool::run_jobs;

/// What to run.
#[derive(Debug, Clone)]
pub struct ExpertOptions {
    /// Setting name.
    pub setting: String,
    /// Tasks (empty: all).
    pub tasks: Vec<String>,
    /// Episodes per task.
    pub episodes: usize,
    /// First seed; episode `i` uses `seed + i`.
    pub seed: u64,
    /// Worker threads.
    pub threads: usize,
    /// JSON output.
    pub json: Option<PathBuf>,
    /// Run the expert as a fixed-k planner instead: its nominal-mode plan of `k` actions runs open
    /// loop, then it plans again (see [`crate::dagger::nominal_planner_episode`]).
    pub open_loop: Option<usize>,
    /// Show a progress bar.
    pub progress: bool,
}

/// One task's result.
#[derive(Debug, Clone, Serialize)]
pub struct ExpertRow {
    /// Task id.
    pub task: String,
    /// Multi-stage task.
    pub long: bool,
    /// Episodes run.
    pub episodes: usize,
    /// Success rate (%).
    pub sr: f64,
    /// Mean steps of successful episodes (the task's `T_bar` when run in `clean`).
    pub mean_steps: Option<f64>,
    /// `T_bar` stored with the task.
    pub stored_t_bar: f32,
    /// Seeds of failed episodes.
    pub failed_seeds: Vec<u64>,
}

/// The whole run.
#[derive(Debug, Clone, Serialize)]
pub struct ExpertReport {
    /// Setting.
    pub setting: String,
    /// First seed.
    pub seed: u64,
    /// Episodes per task.
    pub episodes: usize,
    /// The fixed-k open-loop planner's `k`, if the expert ran as one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub open_loop: Option<usize>,
    /// Wall time (s).
    pub wall_seconds: f64,
    /// Per task.
    pub rows: Vec<ExpertRow>,
}

/// Runs the experts.
pub fn run(o: &ExpertOptions) -> anyhow::Result<ExpertReport> {
    let setting = Setting::named(&o.setting)?;
    let defs: Vec<_> = if o.tasks.is_empty() {
        suite::all().iter().collect()
    } else {
        o.tasks.iter().map(|t| suite::find(t)).collect::<Result<_, _>>()?
    };
    anyhow::ensure!(o.episodes > 0, "--episodes must be at least 1");
    anyhow::ensure!(o.open_loop != Some(0), "--open-loop must be at least 1 (actions per plan)");
    let tasks: Vec<_> = defs.iter().map(|d| SuiteTask::load(d.id)).collect::<Result<_, _>>()?;
    // Jobs: (task, block of seeds), so both cores work even on one task.
    let block = o.episodes.div_ceil(o.threads.max(1)).clamp(1, 25);
    let jobs: Vec<(usize, usize, usize)> = (0..tasks.len())
        .flat_map(|t| (0..o.episodes).step_by(block).map(move |s| (t, s, (s + block).min(o.episodes))))
        .collect();
    let bar = progress_bar(tasks.len() * o.episodes, o.progress, "{pos}/{len} expert episodes  eta {eta}");
    let start = Instant::now();
    let results =
        run_jobs(&jobs, o.threads, |_, &(t, from, to)| -> anyhow::Result<Vec<(bool, usize, u64)>> {
            let mut env = BenchEnv::with_task(tasks[t].clone(), setting.clone())?;
            let mut out = Vec::with_capacity(to - from);
            for i in from..to {
                let seed = o.seed + i as u64;
                let (success, steps) = match o.open_loop {
                    Some(k) => crate::dagger::nominal_planner_episode(&mut env, seed, k),
                    None => expert_episode(&mut env, seed, false).map(|ep| (ep.success, ep.steps)),
                }
                .with_context(|| format!("{} seed {seed}", defs[t].id))?;
                out.push((success, steps, seed));
                bar.inc(1);
            }
            Ok(out)
        })?;
    bar.finish_and_clear();
    let mut rows = Vec::new();
    for (t, def) in defs.iter().enumerate() {
        let eps: Vec<_> =
            jobs.iter().zip(&results).filter(|(j, _)| j.0 == t).flat_map(|(_, r)| r.iter()).collect();
        let ok: Vec<_> = eps.iter().filter(|e| e.0).collect();
        rows.push(ExpertRow {
            task: def.id.into(),
            long: def.long,
            episodes: eps.len(),
            sr: 100.0 * ok.len() as f64 / eps.len() as f64,
            mean_steps: (!ok.is_empty())
                .then(|| ok.iter().map(|e| e.1 as f64).sum::<f64>() / ok.len() as f64),
            stored_t_bar: def.t_bar,
            failed_seeds: eps.iter().filter(|e| !e.0).map(|e| e.2).collect(),
        });
    }
    let report = ExpertReport {
        setting: o.setting.clone(),
        seed: o.seed,
        episodes: o.episodes,
        open_loop: o.open_loop,
        wall_seconds: start.elapsed().as_secs_f64(),
        rows,
    };
    if let Some(p) = &o.json {
        write_json(p, &report)?;
    }
    Ok(report)
}

impl ExpertReport {
    /// A markdown table.
    pub fn to_markdown(&self) -> String {
        let mut t =
            Table::left_right(&["task", "kind"], &["SR (%)", "mean steps (successes)", "stored T_bar"]);
        for r in &self.rows {
            let steps = r.mean_steps.map_or("–".into(), |m| format!("{m:.1}"));
            let kind = if r.long { "long" } else { "short" };
            t.row([
                r.task.clone(),
                kind.into(),
                format!("{:.1}", r.sr),
                steps,
                format!("{:.1}", r.stored_t_bar),
            ]);
        }
        t.finish()
    }
}
