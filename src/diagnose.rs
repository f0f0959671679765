//! `tempo diagnose open-loop` and `tempo diagnose chunk-reliability`: how fast open-loop execution
//! degrades with depth into the plan, by stage and setting. The first plans with the expert (the
//! benchmark's structural check), the second with a WAM (the paper's Fig. 1 for a backbone).
//!
//! From states along closed-loop expert episodes (every `stride` steps), a planner gives the next
//! `k` actions: the expert open loop in a nominal world (the same physics, but no action noise,
//! unit actuator gain and no push: what a planner assumes), or the first `k` actions of one WAM
//! chunk for the observation there. Those actions then run in the real environment, after
//! which the closed-loop expert takes over again. The stage *succeeds* when the episode still ends
//! in success no more than `slack` steps after the closed-loop reference did; a recovery that costs
//! more counts as a failure of the stage. While the open-loop actions run, the closed-loop expert
//! keeps observing and says what it would do instead: the L2 distance between the two actions is
//! the open-loop *action error*, grouped by the stage of the step it was measured in (the measure of
//! the paper's motivation figure).

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;
use tempo_adapters::suite::{BenchEnv, Setting, SuiteTask};
use tempo_core::{BoxModel, Environment, InferRequest, Observation, call_seed};

use crate::bar::progress_bar;
use crate::output::{Table, write_json};
use crate::plot::{Series, line_chart};
use crate::pool::run_jobs;

/// Who plans the open-loop actions.
#[derive(Debug, Clone, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Planner {
    /// The scripted expert, in the nominal world.
    Expert,
    /// A WAM: the first `k` actions of its chunk.
    Model {
        /// Backbone name (reports).
        backbone: String,
        /// The model card's folder.
        dir: PathBuf,
        /// Runtime.
        runtime: String,
    },
}

/// A loaded planning model, and whether it reads camera images.
struct PlanModel {
    model: BoxModel,
    images: bool,
}

impl Planner {
    fn open(&self) -> anyhow::Result<Option<PlanModel>> {
        Ok(match self {
            Planner::Expert => None,
            Planner::Model { dir, runtime, .. } => {
                let card = tempo_backends::ModelCard::load(dir)?;
                let images = card.image_side().is_some();
                anyhow::ensure!(
                    !images || cfg!(feature = "renderer"),
                    "the model in {} reads camera images: rebuild with `--features renderer`",
                    dir.display()
                );
                let model = tempo_adapters::zoo::open(card, runtime.parse()?, Default::default())
                    .with_context(|| format!("cannot load the model in {}", dir.display()))?;
                Some(PlanModel { model, images })
            }
        })
    }
}

/// What a model plans from: the environment's observation, with the camera frame when it reads
/// images.
fn observation(env: &mut BenchEnv, images: bool) -> anyhow::Result<Observation> {
    let obs = env.observation().clone();
    if !images {
        return Ok(obs);
    }
    #[cfg(feature = "renderer")]
    return Ok(Observation { image: Some(tempo_adapters::suite::camera::render(env)?), ..obs });
    #[cfg(not(feature = "renderer"))]
    anyhow::bail!("the model reads camera images: rebuild with `--features renderer`")
}

/// What to run.
#[derive(Debug, Clone, Serialize)]
pub struct OpenLoopOptions {
    /// Task ids.
    pub tasks: Vec<String>,
    /// Who plans.
    pub planner: Planner,
    /// Reference expert episodes per setting.
    pub episodes: usize,
    /// First seed.
    pub seed: u64,
    /// Open-loop lengths.
    pub ks: Vec<usize>,
    /// Steps between start states.
    pub stride: usize,
    /// Extra steps a recovery may take.
    pub slack: usize,
    /// Worker threads.
    #[serde(skip)]
    pub threads: usize,
    /// Output folder (JSON and PNG).
    pub out: PathBuf,
    /// Progress bar.
    #[serde(skip)]
    pub progress: bool,
}

/// Success counts of one (setting, stage, k).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Cell {
    /// Start states tried.
    pub n: usize,
    /// Stages that succeeded.
    pub ok: usize,
    /// `100 ok / n`.
    pub sr: f64,
}

/// Mean open-loop action error of one (setting, stage, k).
#[derive(Debug, Clone, Default, Serialize)]
pub struct ErrCell {
    /// Steps measured.
    pub n: usize,
    /// Mean L2 distance between the open-loop action and the closed-loop expert's.
    pub mean: f64,
}

/// The result.
#[derive(Debug, Clone, Serialize)]
pub struct OpenLoopReport {
    /// The options it ran with.
    pub options: OpenLoopOptions,
    /// `setting -> stage label -> k -> cell`.
    pub by_stage: ByK<Cell>,
    /// `setting -> easy|hard (of the start) -> k -> cell`.
    pub by_difficulty: ByK<Cell>,
    /// `setting -> easy|hard (of the steps run open loop: hard if any was) -> k -> cell`.
    pub by_segment: ByK<Cell>,
    /// `setting -> easy|hard (of the step) -> k -> mean action error`.
    pub action_error: ByK<ErrCell>,
}

/// `setting -> easy|hard (or a stage label) -> k -> T`.
type ByK<T> = BTreeMap<String, BTreeMap<String, BTreeMap<usize, T>>>;

/// One line per (setting, easy|hard) of `table`, valued by `value`.
fn curves<T>(table: &ByK<T>, value: impl Fn(&T) -> f64) -> Vec<Series> {
    let mut series = Vec::new();
    for (setting, diffs) in table {
        for diff in ["easy", "hard"] {
            if let Some(cells) = diffs.get(diff) {
                let points = cells.iter().map(|(k, c)| (*k as f64, value(c))).collect();
                series.push(Series {
                    label: format!("{setting}, {diff} stages"),
                    points,
                    dashed: diff == "easy",
                });
            }
        }
    }
    series
}

/// One trial: setting, stage at its start, whether that stage is hard, k, success, and the action
/// errors of its open-loop steps with the hardness of each step's stage.
struct Trial {
    setting: String,
    stage: String,
    hard: bool,
    /// Whether any open-loop step was in a hard stage.
    through_hard: bool,
    k: usize,
    success: bool,
    errors: Vec<(bool, f64)>,
}

/// The open-loop plan of `k` actions from the environment's current state.
fn plan(
    env: &mut BenchEnv,
    model: Option<&mut PlanModel>,
    seed: u64,
    k: usize,
) -> anyhow::Result<Vec<[f32; 5]>> {
    let mut plan = Vec::with_capacity(k);
    match model {
        None => {
            let snap = env.snapshot();
            env.set_nominal(true);
            for _ in 0..k {
                let a = env.expert_action();
                plan.push(a);
                if env.step(&a)?.done {
                    break;
                }
            }
            env.restore(&snap)?;
            env.set_nominal(false);
        }
        Some(m) => {
            let obs = observation(env, m.images)?;
            let out = m.model.infer(&InferRequest::new(&obs, &env.spec().task, seed))?;
            let chunk = out.actions;
            for i in 0..k.min(chunk.horizon()) {
                let mut a = [0.0; 5];
                a.copy_from_slice(chunk.action(i));
                plan.push(a);
            }
        }
    }
    Ok(plan)
}

fn episode_trials(
    task: &std::sync::Arc<SuiteTask>,
    setting: &Setting,
    seed: u64,
    o: &OpenLoopOptions,
    mut model: Option<PlanModel>,
) -> anyhow::Result<Vec<Trial>> {
    let mut env = BenchEnv::with_task(task.clone(), setting.clone())?;
    let max = env.spec().max_steps;
    // Closed-loop reference, with a snapshot every `stride` steps.
    env.reset(seed)?;
    let mut starts = Vec::new();
    let mut ref_len = None;
    for step in 0..max {
        if step % o.stride == 0 {
            let stage = env.stage();
            starts.push((step, stage.name.to_string(), stage.hard, env.snapshot()));
        }
        let a = env.expert_action();
        let out = env.step(&a)?;
        if out.done {
            ref_len = out.success.then_some(step + 1);
            break;
        }
    }
    let Some(ref_len) = ref_len else { return Ok(Vec::new()) };
    let mut trials = Vec::new();
    let longest = o.ks.iter().copied().max().unwrap_or(0);
    for (step, stage, hard, snap) in &starts {
        env.restore(snap)?;
        // One plan per start, of the longest k: each k runs its prefix (for a WAM, one chunk whose
        // deeper actions are the ones the larger k reach).
        let full = plan(&mut env, model.as_mut(), call_seed(seed, *step), longest)?;
        for &k in &o.ks {
            env.restore(snap)?;
            let plan = &full[..k.min(full.len())];
            let mut t = *step;
            let mut success = false;
            let mut done = false;
            let mut errors = Vec::with_capacity(plan.len());
            for a in plan {
                let closed = env.expert_action();
                let err = a.iter().zip(&closed).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>().sqrt();
                errors.push((env.stage().hard, err));
                let out = env.step(a)?;
                t += 1;
                if out.done {
                    (done, success) = (true, out.success);
                    break;
                }
            }
            while !done && t < max {
                let a = env.expert_action();
                let out = env.step(&a)?;
                t += 1;
                if out.done {
                    (done, success) = (true, out.success);
                }
            }
            let success = success && t <= ref_len + o.slack;
            trials.push(Trial {
                setting: setting.name.clone(),
                stage: stage.clone(),
                hard: *hard,
                through_hard: errors.iter().any(|e| e.0),
                k,
                success,
                errors,
            });
        }
    }
    Ok(trials)
}

/// The name the output files start with: `open_loop_<task>` for the expert, `chunk_reliability_<backbone>`.
pub fn file_stem(o: &OpenLoopOptions) -> String {
    match &o.planner {
        Planner::Expert => format!("open_loop_{}", o.tasks.join("_")),
        Planner::Model { backbone, .. } => format!("chunk_reliability_{}", backbone.replace(['/', '.'], "_")),
    }
}

/// Runs the diagnostic and writes `<stem>.json` and its plots into `o.out`.
pub fn run(o: &OpenLoopOptions) -> anyhow::Result<OpenLoopReport> {
    anyhow::ensure!(
        o.episodes > 0 && o.stride > 0 && !o.ks.is_empty() && !o.tasks.is_empty(),
        "need --episodes, --stride >= 1, at least one task and at least one k"
    );
    anyhow::ensure!(o.ks.iter().all(|&k| k > 0), "every k must be at least 1");
    o.planner.open()?; // fail before any work when the model cannot load
    let tasks = o.tasks.iter().map(|t| SuiteTask::load(t)).collect::<Result<Vec<_>, _>>()?;
    let settings = [Setting::clean(), Setting::randomized()];
    let jobs: Vec<(usize, usize, u64)> = (0..tasks.len())
        .flat_map(|t| {
            (0..settings.len()).flat_map(move |s| (0..o.episodes).map(move |e| (t, s, o.seed + e as u64)))
        })
        .collect();
    let bar = progress_bar(jobs.len(), o.progress, "{pos}/{len} reference episodes  eta {eta}");
    let trials = run_jobs(&jobs, o.threads, |_, &(t, s, seed)| {
        let t = episode_trials(&tasks[t], &settings[s], seed, o, o.planner.open()?)
            .with_context(|| format!("{} {} seed {seed}", o.tasks[t], settings[s].name));
        bar.inc(1);
        t
    })?;
    bar.finish_and_clear();
    let mut by_stage: ByK<Cell> = BTreeMap::new();
    let mut by_difficulty: ByK<Cell> = BTreeMap::new();
    let mut by_segment: ByK<Cell> = BTreeMap::new();
    let mut action_error: ByK<ErrCell> = BTreeMap::new();
    let label = |hard: bool| if hard { "hard" } else { "easy" }.to_string();
    for t in trials.into_iter().flatten() {
        for cell in [
            by_stage
                .entry(t.setting.clone())
                .or_default()
                .entry(t.stage.clone())
                .or_default()
                .entry(t.k)
                .or_default(),
            by_difficulty
                .entry(t.setting.clone())
                .or_default()
                .entry(label(t.hard))
                .or_default()
                .entry(t.k)
                .or_default(),
            by_segment
                .entry(t.setting.clone())
                .or_default()
                .entry(label(t.through_hard))
                .or_default()
                .entry(t.k)
                .or_default(),
        ] {
            cell.n += 1;
            cell.ok += t.success as usize;
            cell.sr = 100.0 * cell.ok as f64 / cell.n as f64;
        }
        for (hard, err) in t.errors {
            let c = action_error
                .entry(t.setting.clone())
                .or_default()
                .entry(label(hard))
                .or_default()
                .entry(t.k)
                .or_default();
            c.mean += (err - c.mean) / (c.n + 1) as f64;
            c.n += 1;
        }
    }
    let report = OpenLoopReport { options: o.clone(), by_stage, by_difficulty, by_segment, action_error };
    let stem = file_stem(o);
    let (who, what) = match &o.planner {
        Planner::Expert => (o.tasks.join(", "), "expert actions"),
        Planner::Model { backbone, .. } => (backbone.clone(), "actions of one chunk"),
    };
    std::fs::create_dir_all(&o.out).with_context(|| format!("cannot create {}", o.out.display()))?;
    let json = o.out.join(format!("{stem}.json"));
    write_json(&json, &report)?;
    let success = curves(&report.by_segment, |c| c.sr);
    line_chart(
        &o.out.join(format!("{stem}.png")),
        &format!("{who}: success after k open-loop {what}, by the stages run open loop"),
        "open-loop actions k",
        "stage success (%)",
        (0.0, 102.0),
        &success,
    )?;
    let errors = curves(&report.action_error, |c| c.mean);
    let top = errors.iter().flat_map(|s| s.points.iter().map(|p| p.1)).fold(0.0f64, f64::max);
    line_chart(
        &o.out.join(format!("{stem}_action_error.png")),
        &format!("{who}: open-loop action error vs the closed-loop expert"),
        "open-loop actions k",
        "mean L2 action error",
        (0.0, top * 1.1 + 1e-6),
        &errors,
    )?;
    Ok(report)
}

/// A markdown table of `table`: rows (setting, easy|hard), columns k, cells by `cell`.
fn markdown_table<T>(ks: &[usize], table: &ByK<T>, cell: impl Fn(&T) -> String) -> String {
    let columns: Vec<String> = ks.iter().map(|k| format!("k={k}")).collect();
    let mut t = Table::left_right(&["setting", "stages"], &columns);
    for (setting, diffs) in table {
        for (diff, cells) in diffs {
            let values = ks.iter().map(|k| cells.get(k).map_or("–".to_string(), &cell));
            t.row([setting.to_string(), diff.to_string()].into_iter().chain(values));
        }
    }
    t.finish()
}

impl OpenLoopReport {
    /// The three tables: success by the stages run open loop, success by the start stage, and the
    /// mean action error by the stage of each step.
    pub fn to_markdown(&self) -> String {
        let ks = &self.options.ks;
        let sr = |c: &Cell| format!("{:.1} (n={})", c.sr, c.n);
        format!(
            "Stage success (%) by the stages the open-loop actions ran through:\n\n{}\n\
             Stage success (%) by the stage the open-loop run started in:\n\n{}\n\
             Mean L2 action error of the open-loop steps, by the stage of each step:\n\n{}",
            markdown_table(ks, &self.by_segment, sr),
            markdown_table(ks, &self.by_difficulty, sr),
            markdown_table(ks, &self.action_error, |c| format!("{:.3}", c.mean)),
        )
    }
}
