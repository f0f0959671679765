//! `tempo bench eval`: evaluation throughput (episodes per second on 1 and 2 workers) for fixed
//! execution and TempoWAM on the same tasks, and where an episode's wall time goes.

use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;
use tempo_core::{EnvSpec, Environment, Executor, Observation, Result, StepOutcome};

use crate::eval::{EvalConfig, EvalPlan, JobKey, SchemeSpec, instance};
use crate::machine::Machine;
use crate::output::{Table, write_json};
use anyhow::Context;

/// Times the environment it wraps.
struct TimedEnv {
    inner: Box<dyn Environment>,
    spent: Duration,
}

impl Environment for TimedEnv {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }
    fn reset(&mut self, seed: u64) -> Result<()> {
        let t = Instant::now();
        let r = self.inner.reset(seed);
        self.spent += t.elapsed();
        r
    }
    fn observation(&self) -> &Observation {
        self.inner.observation()
    }
    fn step(&mut self, action: &[f32]) -> Result<StepOutcome> {
        let t = Instant::now();
        let r = self.inner.step(action);
        self.spent += t.elapsed();
        r
    }
}

/// One scheme's figures.
#[derive(Debug, Clone, Serialize)]
pub struct EvalRate {
    /// Scheme.
    pub scheme: String,
    /// Episodes per second, one worker.
    pub episodes_per_s_1_worker: f64,
    /// Episodes per second, two workers together.
    pub episodes_per_s_2_workers: f64,
    /// Two-worker over one-worker throughput (ideal: 2).
    pub scaling: f64,
    /// Share of episode wall time inside the model.
    pub model_share: f64,
    /// Share inside the environment.
    pub env_share: f64,
    /// Share inside the scheme's decisions, monitor included.
    pub scheme_share: f64,
    /// The executor's own share (the rest).
    pub executor_share: f64,
    /// One-worker episodes per second in each round, to show the spread between rounds.
    pub per_round_1_worker: Vec<f64>,
}

/// The benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct EvalBench {
    /// Backbone.
    pub backbone: String,
    /// Tasks, settings.
    pub tasks: Vec<String>,
    /// Episodes per scheme and worker count.
    pub episodes: usize,
    /// Rounds: each runs a share of every scheme's episodes in turn, on one worker and then two.
    pub rounds: usize,
    /// The machine: CPU, caches, the instruction sets detected, load before and after.
    pub machine: Machine,
    /// Per scheme.
    pub schemes: Vec<EvalRate>,
}

/// Runs `episodes` episodes (spread over the tasks and settings) of the plan's one scheme; returns
/// wall seconds and (model, env, scheme) seconds.
fn episodes(plan: &EvalPlan, seeds: std::ops::Range<u64>) -> anyhow::Result<(f64, [f64; 3])> {
    let cfg = plan.config();
    let mut parts = [0.0; 3];
    let combos: Vec<JobKey> = (0..cfg.tasks.len())
        .flat_map(|task| {
            (0..cfg.settings.len()).map(move |setting| JobKey {
                backbone: 0,
                runtime: 0,
                scheme: 0,
                task,
                setting,
            })
        })
        .collect();
    let per = (seeds.end - seeds.start).div_ceil(combos.len() as u64);
    // Build every environment, model and scheme first: construction is not what is measured.
    let mut runs = Vec::new();
    for (i, &key) in combos.iter().enumerate() {
        let spec = plan.scheme(key);
        let inst = instance(&plan.build(key))?;
        let scheme: tempo_core::BoxScheme = match spec {
            SchemeSpec::Tempo(_) => Box::new(
                spec.tempo_config(&cfg.core.tempo)
                    .build(
                        inst.monitor.context("tempo bench eval needs a backbone with a progress monitor")?,
                        tempo_core::KappaTable::default(),
                        tempo_core::SharedDeltaBook::in_memory(),
                    )?
                    .with_name(spec.to_string()),
            ),
            SchemeSpec::Fixed(k) => Box::new(tempo_core::FixedScheme::new(k.unwrap_or(cfg.core.fixed.k))),
            SchemeSpec::Aac(_) => Box::new(tempo_core::AacScheme::new(spec.aac_params(&cfg.core.aac))),
            SchemeSpec::AutoHorizon(_) => {
                Box::new(tempo_core::AutoHorizonScheme::new(spec.auto_horizon_params(&cfg.core.auto_horizon)))
            }
        };
        let exec = Executor::builder(inst.model).scheme(scheme).build()?;
        let env = TimedEnv { inner: inst.env, spent: Duration::ZERO };
        let from = seeds.start + i as u64 * per;
        runs.push((exec, env, from..(from + per).min(seeds.end)));
    }
    let start = Instant::now();
    for (exec, env, range) in &mut runs {
        for seed in range.clone() {
            let r = exec.run_episode(env, seed)?;
            parts[0] += r.model_seconds;
            parts[2] += r.decide_seconds;
        }
        parts[1] += env.spent.as_secs_f64();
    }
    Ok((start.elapsed().as_secs_f64(), parts))
}

/// Runs the benchmark on the default eval config's backbone, tasks and settings: `n` episodes per
/// scheme and worker count in `rounds` rounds, each running its share of both schemes' seeds in
/// turn (the order alternating), so that a drift of the machine's speed touches both alike. The
/// shares come from `Instant` readings around every environment call, model call and decision,
/// whose own cost (tens of ns) lands in the executor's share: on the toy, where a step costs
/// little more, that share is an upper bound.
pub fn run(n: usize, rounds: usize, json: Option<&Path>) -> anyhow::Result<EvalBench> {
    anyhow::ensure!(rounds >= 1, "--rounds must be at least 1");
    anyhow::ensure!(
        n >= 2 * rounds,
        "--episodes must be at least 2 per round ({} for {rounds} rounds)",
        2 * rounds
    );
    let machine = Machine::read();
    let cfg = EvalConfig::default();
    let schemes = [SchemeSpec::Fixed(Some(24)), SchemeSpec::TEMPOWAM];
    let mut plans = Vec::new();
    for scheme in schemes {
        let plan = EvalPlan::resolve(&EvalConfig { schemes: vec![scheme], ..cfg.clone() })?;
        episodes(&plan, 0..(n as u64 / 10).max(1))?; // warm-up
        plans.push(plan);
    }
    // Per scheme: one-worker wall, (model, env, scheme) seconds, two-worker wall, per-round rates.
    let mut acc = vec![(0.0, [0.0; 3], 0.0, Vec::new()); schemes.len()];
    for round in 0..rounds {
        let (from, to) = ((n * round / rounds) as u64, (n * (round + 1) / rounds) as u64);
        let order: Vec<usize> =
            if round % 2 == 0 { (0..plans.len()).collect() } else { (0..plans.len()).rev().collect() };
        for i in order {
            let plan = &plans[i];
            let (wall, parts) = episodes(plan, from..to)?;
            let half = from + (to - from) / 2;
            let results: Vec<anyhow::Result<(f64, [f64; 3])>> = std::thread::scope(|s| {
                let a = s.spawn(|| episodes(plan, from..half));
                let b = s.spawn(|| episodes(plan, half..to));
                vec![a.join().expect("worker panicked"), b.join().expect("worker panicked")]
            });
            // The two workers run side by side: the slower one's wall time is the pair's.
            let mut slowest: f64 = 0.0;
            for r in results {
                slowest = slowest.max(r?.0);
            }
            let a = &mut acc[i];
            a.0 += wall;
            for (sum, x) in a.1.iter_mut().zip(parts) {
                *sum += x;
            }
            a.2 += slowest;
            a.3.push((to - from) as f64 / wall);
        }
    }
    let out = schemes
        .iter()
        .zip(acc)
        .map(|(scheme, (wall, parts, two_wall, per_round))| {
            let (one, two) = (n as f64 / wall, n as f64 / two_wall);
            let share = |x: f64| x / wall;
            EvalRate {
                scheme: scheme.to_string(),
                episodes_per_s_1_worker: one,
                episodes_per_s_2_workers: two,
                scaling: two / one,
                model_share: share(parts[0]),
                env_share: share(parts[1]),
                scheme_share: share(parts[2]),
                executor_share: 1.0 - share(parts[0] + parts[1] + parts[2]),
                per_round_1_worker: per_round,
            }
        })
        .collect();
    let bench = EvalBench {
        backbone: cfg.backbones[0].clone(),
        tasks: cfg
            .tasks
            .iter()
            .flat_map(|t| cfg.settings.iter().map(move |s| format!("{t}/{}", s.name())))
            .collect(),
        episodes: n,
        rounds,
        machine: machine.finish(),
        schemes: out,
    };
    if let Some(p) = json {
        write_json(p, &bench)?;
        tempo_core::write_atomic(&p.with_extension("md"), bench.to_markdown().as_bytes())?;
    }
    Ok(bench)
}

impl EvalBench {
    /// A markdown table.
    pub fn to_markdown(&self) -> String {
        let mut t = Table::left_right(
            &["scheme"],
            &[
                "episodes/s, 1 worker",
                "1 worker, rounds min-max",
                "episodes/s, 2 workers",
                "scaling",
                "model",
                "env",
                "scheme + monitor",
                "executor",
            ],
        );
        let pct = |share: f64| format!("{:.1} %", 100.0 * share);
        for r in &self.schemes {
            t.row([
                r.scheme.clone(),
                format!("{:.0}", r.episodes_per_s_1_worker),
                format!(
                    "{:.0}-{:.0}",
                    r.per_round_1_worker.iter().copied().fold(f64::INFINITY, f64::min),
                    r.per_round_1_worker.iter().copied().fold(0.0, f64::max)
                ),
                format!("{:.0}", r.episodes_per_s_2_workers),
                format!("{:.2}", r.scaling),
                pct(r.model_share),
                pct(r.env_share),
                pct(r.scheme_share),
                pct(r.executor_share),
            ]);
        }
        format!(
            "{}\n{} episodes per scheme and worker count in {} interleaved rounds; {}\n",
            t.finish(),
            self.episodes,
            self.rounds,
            self.machine.summary()
        )
    }
}
