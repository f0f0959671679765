//! `tempo bench overlap`: overlapped inference in simulated time. TempoWAM run synchronously (the
//! robot holds during each call), TempoWAM overlapped ([`OverlapExecutor`] with early starts,
//! step-index alignment and a blend; with or without inpainting the actions committed while a
//! call is out) and LeRobot's async client ([`LeRobotAsync`]) on the same
//! tasks, seeds and simulated call latencies, at one control period; SR, wall time per successful
//! episode against its floor, executed / predicted actions, starved ticks and jerk.

use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use tempo_core::interval::{Z95, format_ci, wilson};
use tempo_core::overlap::{
    JerkSums, LeRobotAsync, LeRobotParams, OverlapExecutor, OverlapParams, OverlapReport, PipelinedModel,
    SimulatedLatency,
};
use tempo_core::{Environment, SharedDeltaBook, TempoConfig};

use crate::bar::progress_bar;
use crate::eval::{EvalConfig, EvalPlan, JobKey, SettingName, default_model_lists, instance};
use crate::machine::Machine;
use crate::output::{Table, write_json};
use crate::pool::run_jobs;

/// Which seeds chose the overlapped mode's knobs (the defaults of [`OverlapParams`]); written into
/// every result file.
pub const TUNING: &str = "bridge, blend, margin and trend_window of the overlapped mode were chosen on seeds \
    200..=219 (all 11 tasks, both settings, latencies 50 and 200 ms; a grid of bridge on/off x blend 0/2 x margin 0/1 x \
    trend_window 2/3, the highest SR averaged over the two latencies): trend_window 3, margin 0, blend 0, and both \
    bridge settings kept as the two ends of the trade-off (tempowam-overlap bridges, tempowam-overlap-hold holds); \
    evaluation seeds 0..=49 and 100000..=100049 were not used";

/// The backbone name of the model trained for inpainting, and its folder.
pub const RTC_BACKBONE: &str = "fastwam-rtc";
/// See [`RTC_BACKBONE`].
pub const RTC_MODEL: &str = "zoo/fastwam-s2-rtc";

/// An execution mode of the benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum OverlapScheme {
    /// TempoWAM; the robot holds while each call is out.
    TempowamSync,
    /// TempoWAM overlapped: early starts, alignment by step index, a blend; after a replan the
    /// robot runs the discarded actions until the new chunk is there (unless `--no-bridge`).
    TempowamOverlap,
    /// TempoWAM overlapped as above, but the robot holds after a replan until the new chunk is there.
    TempowamOverlapHold,
    /// `tempowam-overlap` whose calls inpaint the actions that run while they are out (a model
    /// that honours a committed prefix: the FastWAM-style model on burn).
    TempowamOverlapInpaint,
    /// `tempowam-overlap-hold` with inpainting.
    TempowamOverlapHoldInpaint,
    /// LeRobot's async client: a request at half a queue, overlaps merged 0.3 old / 0.7 new.
    LerobotAsync,
}

impl OverlapScheme {
    /// Every scheme, in table order.
    pub const ALL: [OverlapScheme; 6] = [
        OverlapScheme::TempowamSync,
        OverlapScheme::TempowamOverlap,
        OverlapScheme::TempowamOverlapHold,
        OverlapScheme::TempowamOverlapInpaint,
        OverlapScheme::TempowamOverlapHoldInpaint,
        OverlapScheme::LerobotAsync,
    ];

    /// The schemes a model runs when `inpainting` says whether its calls honour a committed
    /// prefix: all of them, or all but the inpainting ones.
    pub fn runnable(inpainting: bool) -> Vec<OverlapScheme> {
        Self::ALL.into_iter().filter(|s| inpainting || !s.inpaints()).collect()
    }

    /// Whether its calls inpaint.
    pub fn inpaints(self) -> bool {
        matches!(self, OverlapScheme::TempowamOverlapInpaint | OverlapScheme::TempowamOverlapHoldInpaint)
    }

    /// The name in tables.
    pub fn name(self) -> &'static str {
        match self {
            OverlapScheme::TempowamSync => "tempowam-sync",
            OverlapScheme::TempowamOverlap => "tempowam-overlap",
            OverlapScheme::TempowamOverlapHold => "tempowam-overlap-hold",
            OverlapScheme::TempowamOverlapInpaint => "tempowam-overlap-inpaint",
            OverlapScheme::TempowamOverlapHoldInpaint => "tempowam-overlap-hold-inpaint",
            OverlapScheme::LerobotAsync => "lerobot-async",
        }
    }
}

/// What the benchmark runs.
#[derive(Debug, Clone, Serialize)]
pub struct OverlapSetup {
    /// Backbone: `fastwam` (the shipped `zoo/fastwam-s2` with `monitors/rpm-fastwam-s2`),
    /// `fastwam-rtc` (`zoo/fastwam-s2-rtc` with the same monitor) or `mock` (the toy's mock WAM
    /// with the oracle monitor).
    pub backbone: String,
    /// The zoo model's runtime (`None`: ort); a remote backbone runs where it is served.
    pub runtime: Option<tempo_backends::Runtime>,
    /// Tasks; empty: every task the backbone knows.
    pub tasks: Vec<String>,
    /// Settings.
    pub settings: Vec<SettingName>,
    /// First seed; episode `i` of every (task, setting, latency, scheme) uses `seed + i`.
    pub seed: u64,
    /// Episodes per (task, setting, latency, scheme).
    pub episodes: usize,
    /// Simulated call latencies (ms); `[0.0]` against a remote backbone, whose latency is
    /// measured.
    pub latencies_ms: Vec<f64>,
    /// Schemes; empty: every one the model runs ([`OverlapScheme::runnable`] by its
    /// `ModelSpec::inpainting`), resolved when the run starts.
    pub schemes: Vec<OverlapScheme>,
    /// The overlapped mode's knobs (its control period is the benchmark's).
    pub overlap: OverlapParams,
    /// LeRobot's knobs (its control period is the benchmark's).
    pub lerobot: LeRobotParams,
    /// Worker threads.
    pub threads: usize,
}

/// Sums over the episodes of one group, so groups pool by adding.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Sums {
    /// Episodes.
    pub episodes: usize,
    /// Successful ones.
    pub successes: usize,
    /// Executed steps, all episodes.
    pub steps: usize,
    /// Executed steps of the successful episodes.
    pub steps_success: usize,
    /// Virtual wall time of the successful episodes (ms).
    pub wall_ms_success: f64,
    /// Calls, all episodes.
    pub calls: usize,
    /// Predicted actions, all episodes.
    pub predicted: usize,
    /// Starved ticks, all episodes.
    pub starved: usize,
    /// Starved ticks after the first action (the first call's are in the floor).
    pub starved_after_start: usize,
    /// Early starts, all episodes.
    pub early_starts: usize,
    /// Chunks that came back too late to use.
    pub dropped: usize,
    /// Jerk at switches and inside chunks, all episodes.
    pub jerk: JerkSums,
    /// Against a remote backbone: calls answered and their summed latency as measured (ms).
    pub answered: usize,
    /// See `answered`.
    pub call_ms: f64,
    /// Against a remote backbone: control periods whose work ran past their end.
    pub overruns: usize,
}

impl Sums {
    fn add(&mut self, r: &OverlapReport) {
        let ep = &r.episode;
        self.episodes += 1;
        self.steps += ep.steps;
        self.calls += ep.calls;
        self.predicted += r.predicted_actions;
        self.starved += r.starved_ticks;
        self.starved_after_start += r.starved_ticks - r.startup_ticks;
        self.early_starts += r.early_starts;
        self.dropped += r.dropped_chunks;
        self.jerk.add(&r.jerk());
        if ep.success {
            self.successes += 1;
            self.steps_success += ep.steps;
            self.wall_ms_success += r.wall_ms();
        }
    }

    fn merge(&mut self, o: &Sums) {
        self.episodes += o.episodes;
        self.successes += o.successes;
        self.steps += o.steps;
        self.steps_success += o.steps_success;
        self.wall_ms_success += o.wall_ms_success;
        self.calls += o.calls;
        self.predicted += o.predicted;
        self.starved += o.starved;
        self.starved_after_start += o.starved_after_start;
        self.early_starts += o.early_starts;
        self.dropped += o.dropped;
        self.jerk.add(&o.jerk);
        self.answered += o.answered;
        self.call_ms += o.call_ms;
        self.overruns += o.overruns;
    }
}

/// One (latency, scheme, task, setting) group.
#[derive(Debug, Clone, Serialize)]
pub struct Group {
    /// Simulated latency (ms); 0 against a remote backbone (its measured latency: `sums.call_ms`).
    pub latency_ms: f64,
    /// Scheme.
    pub scheme: OverlapScheme,
    /// Task.
    pub task: String,
    /// Setting.
    pub setting: SettingName,
    /// Its sums.
    pub sums: Sums,
}

/// One (latency, scheme) row, pooled over tasks and settings.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Simulated latency (ms); against a remote backbone, the mean measured one.
    pub latency_ms: f64,
    /// Scheme.
    pub scheme: OverlapScheme,
    /// Success rate (%).
    pub sr: f64,
    /// Its 95% Wilson score interval (%).
    pub sr_ci: [f64; 2],
    /// Mean executed steps per successful episode.
    pub steps_success: Option<f64>,
    /// Mean calls per episode.
    pub calls: f64,
    /// Mean virtual wall time per successful episode (ms).
    pub wall_ms_success: Option<f64>,
    /// Its floor: mean executed steps x period + one call's latency (ms).
    pub floor_ms_success: Option<f64>,
    /// Wall time over floor.
    pub wall_over_floor: Option<f64>,
    /// Executed over predicted actions, all episodes.
    pub executed_over_predicted: f64,
    /// Mean starved ticks per episode.
    pub starved_per_episode: f64,
    /// Mean starved ticks per episode after its first action.
    pub starved_after_start_per_episode: f64,
    /// Mean early starts per episode.
    pub early_starts_per_episode: f64,
    /// Mean |jerk| over windows at a chunk switch.
    pub jerk_switch: Option<f64>,
    /// Mean |jerk| over the other windows.
    pub jerk_inside: Option<f64>,
    /// `jerk_switch / jerk_inside`.
    pub jerk_ratio: Option<f64>,
    /// The pooled sums.
    pub sums: Sums,
}

impl Row {
    fn new(latency_ms: f64, scheme: OverlapScheme, s: Sums, period_ms: f64) -> Row {
        // Against a remote backbone the latency is the calls' own, as measured.
        let latency_ms = if s.answered > 0 { s.call_ms / s.answered as f64 } else { latency_ms };
        let per_success = |x: f64| (s.successes > 0).then(|| x / s.successes as f64);
        let wall = per_success(s.wall_ms_success);
        let floor = per_success(s.steps_success as f64 * period_ms + s.successes as f64 * latency_ms);
        let per_episode = |x: usize| x as f64 / s.episodes.max(1) as f64;
        let ci = wilson(s.successes, s.episodes, Z95);
        let (js, ji) = (s.jerk.at_switch(), s.jerk.inside());
        Row {
            latency_ms,
            scheme,
            sr: 100.0 * per_episode(s.successes),
            sr_ci: [100.0 * ci[0], 100.0 * ci[1]],
            steps_success: per_success(s.steps_success as f64),
            calls: per_episode(s.calls),
            wall_ms_success: wall,
            floor_ms_success: floor,
            wall_over_floor: wall.zip(floor).map(|(w, f)| w / f),
            executed_over_predicted: s.steps as f64 / s.predicted.max(1) as f64,
            starved_per_episode: per_episode(s.starved),
            starved_after_start_per_episode: per_episode(s.starved_after_start),
            early_starts_per_episode: per_episode(s.early_starts),
            jerk_switch: js,
            jerk_inside: ji,
            jerk_ratio: js.zip(ji).filter(|(_, i)| *i > 0.0).map(|(s, i)| s / i),
            sums: s,
        }
    }
}

/// The benchmark's results.
#[derive(Debug, Clone, Serialize)]
pub struct OverlapBench {
    /// The command line.
    pub command: String,
    /// What ran (tasks resolved).
    pub setup: OverlapSetup,
    /// The backbone's model folder (`None` for the mock).
    pub model: Option<String>,
    /// Its monitor folder and calibration.
    pub monitor: Option<String>,
    /// Runtime.
    pub runtime: String,
    /// TempoWAM's constants.
    pub tempo: TempoConfig,
    /// Which seeds chose the overlapped mode's knobs.
    pub tuning: &'static str,
    /// The machine: CPU, caches, the instruction sets detected, load before and after (with a zoo
    /// backbone the figures are in simulated time; the wall seconds are the machine's).
    pub machine: Machine,
    /// Wall seconds of the run.
    pub wall_seconds: f64,
    /// Rows per latency and scheme.
    pub rows: Vec<Row>,
    /// Every group.
    pub groups: Vec<Group>,
}

/// The evaluation config the backbone's instances are built from.
fn eval_config(setup: &OverlapSetup) -> EvalConfig {
    let mut cfg = EvalConfig {
        seed: setup.seed,
        trials: setup.episodes,
        backbones: vec![setup.backbone.clone()],
        schemes: vec![crate::eval::SchemeSpec::TEMPOWAM],
        settings: setup.settings.clone(),
        ..EvalConfig::default()
    };
    if let Some(r) = setup.runtime {
        cfg.runtimes = vec![crate::eval::EvalRuntime::Model(r)];
    }
    // `fastwam-rtc` is `fastwam-s2` trained on to continue committed actions with its encoder
    // frozen: the same features, so the same monitor. (Named here, not in the default config,
    // whose resolved bytes decide whether an evaluation folder may resume.)
    if setup.backbone == RTC_BACKBONE {
        cfg.models.insert(RTC_BACKBONE.into(), RTC_MODEL.into());
        if let Some(m) = cfg.monitors.get("fastwam").cloned() {
            cfg.monitors.insert(RTC_BACKBONE.into(), m);
        }
    }
    if setup.backbone != "mock" {
        default_model_lists(&mut cfg);
    }
    // A remote backbone is expected to serve the shipped FastWAM-style model (`tempo serve --model
    // fastwam`): it gets that model's monitor and calibration.
    if cfg.is_remote(&setup.backbone)
        && let Some(m) = cfg.monitors.get("fastwam").cloned()
    {
        cfg.monitors.entry(setup.backbone.clone()).or_insert(m);
    }
    if !setup.tasks.is_empty() {
        cfg.tasks = setup.tasks.clone();
    }
    cfg
}

/// Runs every (latency, scheme, task, setting) group of `setup`; writes `json` when given.
pub fn run(
    setup: &OverlapSetup,
    progress: bool,
    json: Option<&std::path::Path>,
) -> anyhow::Result<OverlapBench> {
    anyhow::ensure!(setup.episodes >= 1, "--episodes must be at least 1");
    anyhow::ensure!(!setup.latencies_ms.is_empty(), "list at least one latency");
    setup.overlap.validate()?;
    setup.lerobot.validate()?;
    let period = setup.overlap.period_ms;
    let cfg = eval_config(setup);
    anyhow::ensure!(
        !cfg.is_remote(&setup.backbone) || setup.latencies_ms == [0.0],
        "against a remote backbone the latency is the server's own, measured: give no --latency (a \
         `tempo serve --delay-ms MS` server adds a simulated one)"
    );
    anyhow::ensure!(
        !cfg.is_remote(&setup.backbone) || setup.runtime.is_none(),
        "a remote backbone runs on the server's runtime: give no --runtime (pick it with `tempo serve --runtime`)"
    );
    let plan = EvalPlan::resolve(&cfg)?;
    let setup = &OverlapSetup { schemes: schemes(&plan, setup)?, ..setup.clone() };
    let mut jobs = Vec::new();
    for &latency in &setup.latencies_ms {
        for &scheme in &setup.schemes {
            for setting in 0..cfg.settings.len() {
                for task in 0..cfg.tasks.len() {
                    jobs.push((
                        latency,
                        scheme,
                        JobKey { backbone: 0, runtime: 0, scheme: 0, task, setting },
                    ));
                }
            }
        }
    }
    let bar = progress_bar(jobs.len() * setup.episodes, progress, "{pos}/{len} episodes  eta {eta}");
    let start = Instant::now();
    let machine = Machine::read();
    let groups = run_jobs(&jobs, setup.threads, |_, &(latency, scheme, key)| -> anyhow::Result<Group> {
        let (task, setting) = (plan.task(key), plan.setting(key));
        let sums = run_group(&plan, setup, latency, scheme, key, &bar)
            .with_context(|| format!("{} at {latency} ms on {task} / {}", scheme.name(), setting.name()))?;
        Ok(Group { latency_ms: latency, scheme, task: task.to_string(), setting, sums })
    })?;
    bar.finish_and_clear();
    let mut rows = Vec::new();
    for &latency in &setup.latencies_ms {
        for &scheme in &setup.schemes {
            let mut s = Sums::default();
            for g in groups.iter().filter(|g| g.latency_ms == latency && g.scheme == scheme) {
                s.merge(&g.sums);
            }
            rows.push(Row::new(latency, scheme, s, period));
        }
    }
    let backbone = &plan.backbones()[0];
    let monitor = backbone.monitor.as_ref().map(|m| match &m.calibration {
        Some(c) => format!("{} (calibration {})", m.dir.display(), c.display()),
        None => m.dir.display().to_string(),
    });
    let bench = OverlapBench {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        setup: OverlapSetup { tasks: cfg.tasks.clone(), ..setup.clone() },
        model: cfg.model_dir(&backbone.name).map(|d| d.display().to_string()),
        monitor,
        runtime: cfg.runtimes[0].to_string(),
        tempo: cfg.core.tempo.clone(),
        tuning: TUNING,
        machine: machine.finish(),
        wall_seconds: start.elapsed().as_secs_f64(),
        rows,
        groups,
    };
    if let Some(p) = json {
        write_json(p, &bench)?;
    }
    Ok(bench)
}

/// The setup's schemes, or when it lists none every scheme the backbone's model runs: the
/// inpainting ones only when its spec says it honours a committed prefix (a FastWAM-style model
/// on burn, or a server whose metadata says `inpainting`).
fn schemes(plan: &EvalPlan, setup: &OverlapSetup) -> anyhow::Result<Vec<OverlapScheme>> {
    if !setup.schemes.is_empty() {
        return Ok(setup.schemes.clone());
    }
    let first = JobKey { backbone: 0, runtime: 0, scheme: 0, task: 0, setting: 0 };
    let model = pipelined(plan, first, 0.0, setup.overlap.period_ms)?.model;
    Ok(OverlapScheme::runnable(model.spec().inpainting))
}

/// One episode of a loop, on an environment, from a seed.
type Episodes = dyn FnMut(&mut dyn Environment, u64) -> tempo_core::Result<OverlapReport>;

/// Runs one group's episodes, in seed order, on a fresh instance of the backbone.
fn run_group(
    plan: &EvalPlan,
    setup: &OverlapSetup,
    latency: f64,
    scheme: OverlapScheme,
    key: JobKey,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<Sums> {
    let cfg = plan.config();
    let period = setup.overlap.period_ms;
    let Pipelined { mut env, monitor, kappa, model, paced } = pipelined(plan, key, latency, period)?;
    let max_steps = cfg.core.executor.max_steps;
    let mut run: Box<Episodes> = match scheme {
        OverlapScheme::LerobotAsync => {
            let params = LeRobotParams { period_ms: period, ..setup.lerobot.clone() };
            let mut lr = LeRobotAsync::new(model, params)?;
            if let Some(m) = max_steps {
                lr = lr.with_max_steps(m)?;
            }
            Box::new(move |env, seed| lr.run_episode(env, seed))
        }
        _ => {
            let monitor = monitor.context("TempoWAM needs a backbone with a progress monitor")?;
            let tempo = cfg.core.tempo.build(monitor, kappa, SharedDeltaBook::in_memory())?;
            let base = match scheme {
                OverlapScheme::TempowamSync => OverlapParams::synchronous(),
                OverlapScheme::TempowamOverlapHold | OverlapScheme::TempowamOverlapHoldInpaint => {
                    OverlapParams { bridge: false, ..setup.overlap.clone() }
                }
                _ => setup.overlap.clone(),
            };
            let base = OverlapParams { inpaint: scheme.inpaints(), ..base };
            let params = OverlapParams { period_ms: period, threshold: cfg.core.tempo.threshold, ..base };
            let mut exec = OverlapExecutor::new(model, tempo, params)?;
            if let Some(m) = max_steps {
                exec = exec.with_max_steps(m)?;
            }
            Box::new(move |env, seed| exec.run_episode(env, seed))
        }
    };
    let mut sums = Sums::default();
    for i in 0..setup.episodes {
        let seed = setup.seed + i as u64;
        let r = run(&mut *env, seed).with_context(|| format!("seed {seed}"))?;
        sums.add(&r);
        bar.inc(1);
    }
    if let Some(stats) = paced {
        let stats = stats.lock().unwrap_or_else(|e| e.into_inner());
        sums.answered = stats.call_ms.len();
        sums.call_ms = stats.call_ms.iter().sum();
        sums.overruns = stats.overruns;
    }
    Ok(sums)
}

/// A job's environment, monitor and calibration, and its model as the overlapped loops call it.
struct Pipelined {
    env: Box<dyn Environment>,
    monitor: Option<Box<dyn tempo_core::ProgressMonitor>>,
    kappa: tempo_core::KappaTable,
    model: Box<dyn PipelinedModel>,
    /// What the model measured, against a remote backbone.
    paced: Option<std::sync::Arc<std::sync::Mutex<crate::paced::PaceStats>>>,
}

/// The job's parts: a zoo model (or the mock) behind `latency_ms` of simulated latency, or a
/// remote backbone's connection in real time ([`crate::paced::Paced`]).
fn pipelined(plan: &EvalPlan, key: JobKey, latency_ms: f64, period_ms: f64) -> anyhow::Result<Pipelined> {
    let build = plan.build(key);
    #[cfg(all(feature = "remote", feature = "mujoco"))]
    if let Some(r) = crate::eval::remote_instance(&build)? {
        let model = crate::paced::Paced::new(r.model, period_ms);
        let paced = Some(model.stats());
        return Ok(Pipelined {
            env: r.env,
            monitor: r.monitor,
            kappa: r.kappa,
            model: Box::new(model),
            paced,
        });
    }
    let inst = instance(&build)?;
    let model = Box::new(SimulatedLatency::new(inst.model, latency_ms, period_ms)?);
    Ok(Pipelined { env: inst.env, monitor: inst.monitor, kappa: inst.kappa, model, paced: None })
}

impl OverlapBench {
    /// The table: one row per latency and scheme, pooled over tasks and settings.
    pub fn to_markdown(&self) -> String {
        let mut t = Table::left_right(
            &["latency", "scheme"],
            &[
                "SR (%) [95% CI]",
                "steps / success",
                "calls / episode",
                "wall (s) / success",
                "x floor",
                "executed / predicted",
                "starved / episode",
                "after 1st action",
                "early starts / episode",
                "jerk at switch",
                "jerk inside",
                "switch / inside",
            ],
        );
        let opt = |v: Option<f64>, prec: usize| v.map_or("–".to_string(), |v| format!("{v:.prec$}"));
        for r in &self.rows {
            t.row([
                format!("{:.0} ms", r.latency_ms),
                r.scheme.name().to_string(),
                format!("{:.1}{}", r.sr, format_ci(r.sr_ci, 1)),
                opt(r.steps_success, 1),
                format!("{:.2}", r.calls),
                opt(r.wall_ms_success.map(|w| w / 1000.0), 2),
                opt(r.wall_over_floor, 3),
                format!("{:.1} %", 100.0 * r.executed_over_predicted),
                format!("{:.2}", r.starved_per_episode),
                format!("{:.2}", r.starved_after_start_per_episode),
                format!("{:.2}", r.early_starts_per_episode),
                opt(r.jerk_switch, 3),
                opt(r.jerk_inside, 3),
                opt(r.jerk_ratio, 2),
            ]);
        }
        let mut md = t.finish();
        for r in self.rows.iter().filter(|r| r.sums.answered > 0) {
            md.push_str(&format!(
                "\n{}: in real time against {}, {} calls answered at a mean {:.1} ms (the latency above and in the floor), {} control periods ran over",
                r.scheme.name(),
                self.setup.backbone,
                r.sums.answered,
                r.latency_ms,
                r.sums.overruns
            ));
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup(episodes: usize) -> OverlapSetup {
        OverlapSetup {
            backbone: "mock".into(),
            runtime: None,
            tasks: vec!["traverse".into()],
            settings: vec![SettingName::Clean],
            seed: 0,
            episodes,
            latencies_ms: vec![0.0, 50.0],
            schemes: Vec::new(),
            overlap: OverlapParams::overlapped(),
            lerobot: LeRobotParams::default(),
            threads: 2,
        }
    }

    #[test]
    fn the_table_has_a_row_per_latency_and_scheme_and_sync_only_waits_longer() {
        let dir = tempfile::tempdir().unwrap();
        let json = dir.path().join("overlap.json");
        let b = run(&setup(3), false, Some(&json)).unwrap();
        // No schemes listed: every one the mock runs, which does not inpaint.
        assert_eq!(b.setup.schemes, OverlapScheme::runnable(false));
        assert_eq!(b.rows.len(), 8);
        let (sync0, sync50) = (&b.rows[0], &b.rows[4]);
        // Holding changes nothing but time: the same episodes, each call 2 ticks longer.
        assert_eq!((sync0.sums.steps, sync0.sums.calls), (sync50.sums.steps, sync50.sums.calls));
        assert_eq!(sync0.sums.starved, 0);
        assert_eq!(sync50.sums.starved, 2 * sync50.sums.calls);
        assert_eq!(sync0.wall_over_floor.map(|r| (r * 1e9).round()), Some(1e9));
        let lerobot = &b.rows[7];
        assert!(lerobot.executed_over_predicted <= 0.5 + 1e-9, "{}", lerobot.executed_over_predicted);
        let md = b.to_markdown();
        assert_eq!(md.lines().count(), 2 + 8);
        // At latency 0 there is nothing to bridge: holding or not is the same episode.
        assert_eq!(b.rows[1].sums.steps, b.rows[2].sums.steps);
        assert!(md.contains("| 50 ms | tempowam-overlap |"), "{md}");
        let text = std::fs::read_to_string(&json).unwrap();
        assert!(text.contains("\"tuning\"") && text.contains("\"cpu\""), "{text}");
        assert_eq!(b.setup.tasks, ["traverse"]);
    }
}
