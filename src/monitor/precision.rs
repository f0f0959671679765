//! `tempo monitor diagnose precision`: does a reduced-precision step graph (`int8`, `bf16`) decide
//! as the fp32 one does? On the TempoWAM rows of an evaluation config:
//!
//! 1. **Agreement.** Every episode runs with the fp32 monitor deciding and the reduced one as its
//!    shadow ([`ShadowMonitor`]: the same features, slice and `v_prev`, its own recurrent state);
//!    each decision is recomputed with the shadow's estimate from the recorded rates, kappa and
//!    delta' ([`Rule`]), and the two decisions compared.
//! 2. **Outcomes.** The same episodes again with the reduced monitor deciding: SR and calls per
//!    success per (backbone, scheme, setting) over the tasks, against fp32's 95% intervals (Wilson
//!    for SR, bootstrap of the per-task means for calls, as `tempo report` groups them), and per
//!    task.
//!
//! Episodes run one (backbone, scheme, setting) at a time on each thread, its tasks in the plan's
//! order, with a fresh in-memory delta' book, so a run is deterministic whatever the threads.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, ensure};
use serde::Serialize;
use tempo_adapters::monitor::RpmMonitor;
use tempo_backends::{Precision, Runtime, RuntimeOptions};
use tempo_core::interval::{BOOTSTRAP_SEED, bootstrap_mean_of_means, wilson};
use tempo_core::{Decision, EpisodeReport, Executor, ProgressMonitor, SharedDeltaBook};

use super::shadow::{Rule, ShadowMonitor};
use crate::eval::{EvalConfig, EvalPlan, JobKey, SchemeSpec, instance};

/// The normal quantile of a 95% interval.
const Z95: f64 = 1.959_964;
/// Bootstrap resamples of the calls intervals (as `tempo report`).
const RESAMPLES: usize = 2000;

/// Decisions compared, and how many agreed.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Agreement {
    /// Monitored decisions compared.
    pub decisions: usize,
    /// Those where the reduced monitor decided as fp32.
    pub same: usize,
    /// fp32 continued, the reduced monitor would have replanned.
    pub continue_to_replan: usize,
    /// fp32 replanned, the reduced monitor would have continued.
    pub replan_to_continue: usize,
    /// Decisions whose recomputation from the recorded signals differed from what fp32 recorded
    /// (0 when the recomputation is the scheme's rule).
    pub recompute_mismatch: usize,
}

impl Agreement {
    /// Adds `o`'s counts.
    pub fn add(&mut self, o: &Agreement) {
        self.decisions += o.decisions;
        self.same += o.same;
        self.continue_to_replan += o.continue_to_replan;
        self.replan_to_continue += o.replan_to_continue;
        self.recompute_mismatch += o.recompute_mismatch;
    }

    /// `same / decisions` (1 when nothing was compared).
    pub fn fraction(&self) -> f64 {
        if self.decisions == 0 { 1.0 } else { self.same as f64 / self.decisions as f64 }
    }
}

/// SR and calls per success of one set of episodes.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    /// Episodes.
    pub episodes: usize,
    /// Successes.
    pub successes: usize,
    /// SR (%).
    pub sr: f64,
    /// 95% Wilson interval of SR (%).
    pub sr_ci: [f64; 2],
    /// Mean over the tasks with successes of the WAM calls per successful episode.
    pub calls: f64,
    /// 95% bootstrap interval of `calls` (per-task resampling); `None` without successes.
    pub calls_ci: Option<[f64; 2]>,
}

impl Outcome {
    /// The outcome of `tasks` (each a list of episodes).
    fn of(tasks: &[&[EpisodeReport]]) -> Outcome {
        let episodes = tasks.iter().map(|t| t.len()).sum();
        let successes = tasks.iter().flat_map(|t| t.iter()).filter(|r| r.success).count();
        let calls: Vec<Vec<f64>> = tasks
            .iter()
            .map(|t| t.iter().filter(|r| r.success).map(|r| r.calls as f64).collect())
            .filter(|c: &Vec<f64>| !c.is_empty())
            .collect();
        let means: Vec<f64> = calls.iter().map(|c| c.iter().sum::<f64>() / c.len() as f64).collect();
        let groups: Vec<&[f64]> = calls.iter().map(Vec::as_slice).collect();
        let ci = wilson(successes, episodes, Z95);
        Outcome {
            episodes,
            successes,
            sr: 100.0 * successes as f64 / episodes.max(1) as f64,
            sr_ci: [100.0 * ci[0], 100.0 * ci[1]],
            calls: if means.is_empty() { f64::NAN } else { means.iter().sum::<f64>() / means.len() as f64 },
            calls_ci: bootstrap_mean_of_means(&groups, RESAMPLES, BOOTSTRAP_SEED),
        }
    }

    /// Whether `other`'s SR and calls lie inside this outcome's intervals.
    fn holds(&self, other: &Outcome) -> bool {
        let inside = |v: f64, ci: [f64; 2]| v >= ci[0] - 1e-9 && v <= ci[1] + 1e-9;
        inside(other.sr, self.sr_ci)
            && match self.calls_ci {
                Some(ci) => inside(other.calls, ci),
                None => other.calls.is_nan(),
            }
    }
}

/// One (backbone, scheme, setting): agreement, and both precisions' outcomes over its tasks.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Backbone.
    pub backbone: String,
    /// Scheme.
    pub scheme: String,
    /// Setting.
    pub setting: String,
    /// Decisions of the fp32 episodes, fp32 against the reduced monitor.
    pub agreement: Agreement,
    /// fp32 deciding.
    pub fp32: Outcome,
    /// The reduced monitor deciding.
    pub reduced: Outcome,
    /// Whether the reduced SR and calls lie inside fp32's intervals.
    pub inside: bool,
    /// Tasks whose reduced SR and calls lie inside fp32's per-task intervals, of `tasks`.
    pub tasks_inside: usize,
    /// Tasks.
    pub tasks: usize,
    /// The tasks whose reduced SR or calls lie outside fp32's per-task intervals, with both
    /// outcomes.
    pub outside: Vec<TaskOutcome>,
}

/// One task's outcomes at both precisions.
#[derive(Debug, Clone, Serialize)]
pub struct TaskOutcome {
    /// Task.
    pub task: String,
    /// fp32 deciding.
    pub fp32: Outcome,
    /// The reduced monitor deciding.
    pub reduced: Outcome,
}

/// What `precision.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct PrecisionReport {
    /// The command line.
    pub command: String,
    /// The reduced precision compared with fp32.
    pub precision: Precision,
    /// The runtime the reduced monitor ran on, when the command named one (else the config's).
    pub runtime: Option<Runtime>,
    /// The evaluation config, resolved (TempoWAM schemes only), as run.
    pub config: EvalConfig,
    /// Seeds `seed..seed + trials`.
    pub seeds: [u64; 2],
    /// Over every row.
    pub agreement: Agreement,
    /// Rows whose reduced SR and calls lie inside fp32's intervals, of `rows.len()`.
    pub rows_inside: usize,
    /// Per (backbone, scheme, setting).
    pub rows: Vec<Row>,
    /// The same comparison on the held-out demonstrations, when it was run.
    #[cfg(feature = "burn")]
    pub heldout: Option<super::precision_traces::HeldoutAgreement>,
    /// Wall time (s).
    pub wall_seconds: f64,
}

/// The reduced monitor that shadows fp32's decisions.
#[derive(Debug, Clone, Copy)]
struct Shadow {
    precision: Precision,
    /// Its runtime when the command names one.
    runtime: Option<Runtime>,
}

/// `cfg` with only its TempoWAM schemes, every monitor at `precision` (on `runtime` when given).
fn tempo_only(cfg: &EvalConfig, precision: Precision, runtime: Option<Runtime>) -> EvalConfig {
    let mut cfg = cfg.clone();
    cfg.schemes.retain(SchemeSpec::is_tempo);
    for list in cfg.backbone_schemes.values_mut() {
        list.retain(SchemeSpec::is_tempo);
    }
    for m in cfg.monitors.values_mut() {
        m.precision = Some(precision);
        m.runtime = runtime.or(m.runtime);
    }
    cfg
}

/// The episodes of one group of jobs (a backbone, scheme and setting over its tasks) with the
/// monitor at the plan's precision deciding, and `shadow`'s agreement when given.
fn run_group(
    plan: &EvalPlan,
    jobs: &[JobKey],
    shadow: Option<Shadow>,
) -> anyhow::Result<(Vec<Vec<EpisodeReport>>, Agreement)> {
    let cfg = plan.config();
    let book = SharedDeltaBook::in_memory();
    let (mut per_task, mut agreement) = (Vec::new(), Agreement::default());
    for &key in jobs {
        let spec = plan.scheme(key);
        let backbone = plan.backbone(key);
        let mut inst = instance(&plan.build(key))?;
        let monitor = inst.monitor.take().context("a TempoWAM job without a monitor")?;
        let (monitor, log): (Box<dyn ProgressMonitor>, _) = match shadow {
            Some(Shadow { precision: p, runtime }) => {
                let m = backbone.monitor.as_ref().context("a TempoWAM backbone without a monitor spec")?;
                // Unless given, the runtime open_monitor gives the deciding monitor: its spec's,
                // else the job's.
                let runtime = match runtime.or(m.runtime) {
                    Some(r) => r,
                    None => crate::eval::model_runtime(plan.runtime(key))?,
                };
                let opts = RuntimeOptions { threads: cfg.intra_threads };
                let reduced = RpmMonitor::open_at(&m.dir, runtime, opts, m.source, Some(p))?;
                let (s, log) = ShadowMonitor::new(monitor, Box::new(reduced));
                (Box::new(s), Some(log))
            }
            None => (monitor, None),
        };
        let tempo = spec.tempo_config(&cfg.core.tempo);
        let rule = Rule { span: tempo.rate_span, threshold: tempo.threshold };
        let scheme = tempo.build(monitor, std::mem::take(&mut inst.kappa), book.clone())?;
        let mut builder = Executor::builder(inst.model).scheme(Box::new(scheme.with_name(spec.to_string())));
        if let Some(m) = cfg.core.executor.max_steps {
            builder = builder.max_steps(m);
        }
        let mut exec = builder.build()?;
        let mut env = inst.env;
        let mut reports = Vec::with_capacity(cfg.trials);
        for i in 0..cfg.trials {
            let seed = cfg.seed + i as u64;
            let report = exec.run_episode(&mut env, seed).with_context(|| {
                format!("{} / {} / seed {seed}", plan.task(key), plan.setting(key).name())
            })?;
            if let Some(log) = &log {
                let estimates = std::mem::take(&mut *log.lock().unwrap_or_else(|e| e.into_inner()));
                let pairs = rule.pairs(&report.decisions, &estimates).with_context(|| {
                    format!("seed {seed}: the shadow monitor's estimates do not pair with the decisions")
                })?;
                for ((mine, theirs), d) in pairs.iter().zip(report.decisions.iter().filter(|d| !d.fallback)) {
                    agreement.decisions += 1;
                    agreement.recompute_mismatch += (*mine != d.decision) as usize;
                    match (d.decision, *theirs) {
                        (a, b) if a == b => agreement.same += 1,
                        (Decision::Continue, _) => agreement.continue_to_replan += 1,
                        _ => agreement.replan_to_continue += 1,
                    }
                }
            }
            reports.push(report);
        }
        per_task.push(reports);
    }
    Ok((per_task, agreement))
}

/// The plan's TempoWAM jobs grouped by (backbone, runtime, scheme, setting), tasks in plan order.
fn groups(plan: &EvalPlan) -> Vec<Vec<JobKey>> {
    let mut by: BTreeMap<(usize, usize, usize, usize), Vec<JobKey>> = BTreeMap::new();
    for &k in plan.jobs() {
        by.entry((k.backbone, k.runtime, k.scheme, k.setting)).or_default().push(k);
    }
    by.into_values().collect()
}

/// Runs every group of `plan` on `threads` threads (groups taken in turn), in group order.
fn run_all(
    plan: &EvalPlan,
    shadow: Option<Shadow>,
    threads: usize,
) -> anyhow::Result<Vec<(Vec<Vec<EpisodeReport>>, Agreement)>> {
    let groups = groups(plan);
    let threads = threads.clamp(1, groups.len().max(1));
    let results: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|w| {
                let groups = &groups;
                s.spawn(move || {
                    (w..groups.len())
                        .step_by(threads)
                        .map(|g| (g, run_group(plan, &groups[g], shadow)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("a worker panicked")).collect()
    });
    let mut results = results;
    results.sort_by_key(|(g, _)| *g);
    results.into_iter().map(|(_, r)| r).collect()
}

/// Runs the diagnostic on `cfg`'s TempoWAM rows and writes `out/precision.json` and
/// `out/precision.md`, with the held-out demonstrations' comparison when given.
pub fn run(
    cfg: &EvalConfig,
    precision: Precision,
    runtime: Option<Runtime>,
    threads: usize,
    out: &Path,
    #[cfg(feature = "burn")] heldout: Option<super::precision_traces::HeldoutAgreement>,
) -> anyhow::Result<PrecisionReport> {
    ensure!(precision != Precision::Fp32, "--precision must be a reduced one (bf16 or int8), not fp32");
    let start = std::time::Instant::now();
    let fp32_plan = EvalPlan::resolve(&tempo_only(cfg, Precision::Fp32, None))?;
    ensure!(!fp32_plan.jobs().is_empty(), "the config has no TempoWAM scheme (tempowam, tempowam:slice)");
    let reduced_plan = EvalPlan::resolve(&tempo_only(cfg, precision, runtime))?;
    let fp32 = run_all(&fp32_plan, Some(Shadow { precision, runtime }), threads)?;
    let reduced = run_all(&reduced_plan, None, threads)?;
    let mut rows = Vec::new();
    let mut total = Agreement::default();
    for ((jobs, (a_eps, agreement)), (b_eps, _)) in groups(&fp32_plan).iter().zip(&fp32).zip(&reduced) {
        let key = jobs[0];
        let a: Vec<&[EpisodeReport]> = a_eps.iter().map(Vec::as_slice).collect();
        let b: Vec<&[EpisodeReport]> = b_eps.iter().map(Vec::as_slice).collect();
        let (fa, fb) = (Outcome::of(&a), Outcome::of(&b));
        let outside: Vec<TaskOutcome> = jobs
            .iter()
            .zip(a.iter().zip(&b))
            .map(|(&k, (x, y))| TaskOutcome {
                task: fp32_plan.task(k).to_string(),
                fp32: Outcome::of(&[x]),
                reduced: Outcome::of(&[y]),
            })
            .filter(|t| !t.fp32.holds(&t.reduced))
            .collect();
        let tasks_inside = a.len() - outside.len();
        total.add(agreement);
        rows.push(Row {
            backbone: fp32_plan.backbone(key).name.clone(),
            scheme: fp32_plan.scheme(key).to_string(),
            setting: fp32_plan.setting(key).name().to_string(),
            agreement: *agreement,
            inside: fa.holds(&fb),
            fp32: fa,
            reduced: fb,
            tasks_inside,
            tasks: a.len(),
            outside,
        });
    }
    let resolved = fp32_plan.config().clone();
    let report = PrecisionReport {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        precision,
        runtime,
        seeds: [resolved.seed, resolved.seed + resolved.trials as u64 - 1],
        config: resolved,
        agreement: total,
        rows_inside: rows.iter().filter(|r| r.inside).count(),
        rows,
        #[cfg(feature = "burn")]
        heldout,
        wall_seconds: start.elapsed().as_secs_f64(),
    };
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    crate::output::write_json(&out.join("precision.json"), &report)?;
    tempo_core::write_atomic(&out.join("precision.md"), report.to_markdown().as_bytes())?;
    Ok(report)
}

/// Where [`run`] writes by default.
pub fn default_out() -> PathBuf {
    PathBuf::from("docs/monitor/precision")
}

impl PrecisionReport {
    /// The markdown page: the command, the agreement and the outcomes per row.
    pub fn to_markdown(&self) -> String {
        let mut t = crate::output::Table::left_right(
            &["backbone", "scheme", "setting"],
            &[
                "decisions",
                "same",
                "C->R",
                "R->C",
                "SR fp32",
                "SR reduced",
                "calls fp32",
                "calls reduced",
                "inside",
                "tasks inside",
                "outside: task (successes, calls fp32 -> reduced)",
            ],
        );
        let ci = |c: Option<[f64; 2]>| {
            c.map_or_else(|| "-".to_string(), |c| format!(" [{:.2}, {:.2}]", c[0], c[1]))
        };
        for r in &self.rows {
            t.row([
                r.backbone.clone(),
                r.scheme.clone(),
                r.setting.clone(),
                r.agreement.decisions.to_string(),
                format!("{:.2}%", 100.0 * r.agreement.fraction()),
                r.agreement.continue_to_replan.to_string(),
                r.agreement.replan_to_continue.to_string(),
                format!("{:.1} [{:.1}, {:.1}]", r.fp32.sr, r.fp32.sr_ci[0], r.fp32.sr_ci[1]),
                format!("{:.1}", r.reduced.sr),
                format!("{:.2}{}", r.fp32.calls, ci(r.fp32.calls_ci)),
                format!("{:.2}", r.reduced.calls),
                if r.inside { "yes" } else { "no" }.to_string(),
                format!("{} / {}", r.tasks_inside, r.tasks),
                r.outside
                    .iter()
                    .map(|t| {
                        format!(
                            "{} ({} -> {}, {:.2} -> {:.2})",
                            t.task, t.fp32.successes, t.reduced.successes, t.fp32.calls, t.reduced.calls
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("; "),
            ]);
        }
        #[cfg(feature = "burn")]
        let heldout = self.heldout.as_ref().map_or_else(String::new, |h| {
            format!(
                "On the {} held-out demonstrations of {:?} (decision points of calibration, kappa_task and T_bar of the calibration file, delta' = 1): {} of {} decisions the same ({:.2}%), max |v - v_fp32| {:.4}; {:.1}% of the decisions have fp32's calibrated ratio within {} of the threshold, and those decided differently lie within {:.3} of it (median {:.3}).\n\n",
                h.episodes,
                h.datasets,
                h.agreement.same,
                h.agreement.decisions,
                100.0 * h.agreement.fraction(),
                h.max_abs_diff,
                100.0 * h.near_threshold as f64 / h.agreement.decisions.max(1) as f64,
                super::precision_traces::NEAR,
                h.flipped_margin_max,
                h.flipped_margin_p50
            )
        });
        #[cfg(not(feature = "burn"))]
        let heldout = String::new();
        format!(
            "`{}`\n\n{heldout}{} against fp32 on the TempoWAM rows, seeds {}..={}: {} of {} decisions the same ({:.2}%; recomputation mismatches {}); {} of {} rows with SR and calls inside fp32's 95% intervals; {:.0} s.\n\nsame = the reduced monitor, asked the fp32 run's queries, decides as fp32 did; C->R / R->C = fp32 continued and it would replan / the reverse. SR in % with fp32's 95% Wilson interval; calls = WAM calls per success, mean over tasks, with fp32's 95% bootstrap interval; inside = both reduced figures inside fp32's intervals.\n\n{}",
            self.command,
            self.precision,
            self.seeds[0],
            self.seeds[1],
            self.agreement.same,
            self.agreement.decisions,
            100.0 * self.agreement.fraction(),
            self.agreement.recompute_mismatch,
            self.rows_inside,
            self.rows.len(),
            self.wall_seconds,
            t.finish()
        )
    }
}
