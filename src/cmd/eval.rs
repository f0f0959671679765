//! `tempo eval`: backbones x runtimes x schemes x tasks x settings x trials from a TOML config.

use std::path::PathBuf;

use anyhow::Context;
use tempowam::eval::{self, EvalConfig, EvalPlan, EvalRuntime, MonitorSpec, SchemeSpec, SettingName, Shard};

use super::args::Threads;

/// Compares execution schemes over an evaluation config; resumable.
#[derive(clap::Args)]
pub struct Eval {
    /// Evaluation config (TOML); defaults: the toy with the mock WAM, fixed-24 / fixed-12 / tempowam.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run folder (an existing one resumes, if its config is the same).
    #[arg(long, default_value = "runs/eval")]
    out: PathBuf,
    /// Override the config's trials (episodes per combination).
    #[arg(long, visible_alias = "episodes")]
    trials: Option<usize>,
    /// Override the config's first seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override the config's backbones (repeat the flag): `mock`, `fastwam`, `motus`, a model folder,
    /// or a remote model's URL (`ws://HOST:PORT`: an openpi server, or `tempo serve`).
    #[arg(long = "backbone")]
    backbones: Vec<String>,
    /// The progress monitor TempoWAM uses beside every `--backbone` given (a monitor folder),
    /// instead of the config's.
    #[arg(long, requires = "backbones")]
    monitor: Option<PathBuf>,
    /// The calibration file of `--monitor` (`kappa_task` per task; without one, kappa = 1).
    #[arg(long, requires = "monitor")]
    calibration: Option<PathBuf>,
    /// The precision of every monitor's step graph (fp32, bf16: tch only, int8: ort only),
    /// instead of each monitor card's own.
    #[arg(long)]
    monitor_precision: Option<tempo_backends::Precision>,
    /// Override the config's runtimes (repeat): native (mock), ort, tch, burn, burn-ndarray, burn-wgpu.
    #[arg(long = "runtime")]
    runtimes: Vec<EvalRuntime>,
    /// Override the config's schemes (repeat): fixed, fixed:K, tempowam, aac, auto-horizon, each
    /// optionally with parameters, NAME(key=value, ...): `--scheme 'tempowam(n_p=8, threshold=0.8)'`
    /// (quote it for the shell; keys in `configs/eval-toy.toml`).
    #[arg(long = "scheme")]
    schemes: Vec<SchemeSpec>,
    /// Override the config's tasks (repeat); with a model backbone and no config: every TempoBench task
    #[arg(long = "task")]
    tasks: Vec<String>,
    /// Override the config's settings (repeat): clean, randomized.
    #[arg(long = "setting", value_enum, hide_possible_values = true)]
    settings: Vec<SettingName>,
    /// Run one shard of the grid, `I/N` (1-based): every N-th job, whole (all trials of a cell, in
    /// seed order); `tempo report SHARDS... --merge OUT` puts the shards' folders together.
    #[arg(long)]
    shard: Option<Shard>,
    #[command(flatten)]
    threads: Threads,
}

impl Eval {
    /// The config with the command line's overrides (checked when it is resolved into a plan).
    fn config(self) -> anyhow::Result<EvalConfig> {
        let mut cfg = match &self.config {
            Some(p) => EvalConfig::load(p)?,
            None => EvalConfig::default(),
        };
        if let Some(t) = self.trials {
            cfg.trials = t;
        }
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        let model_backbone = self.backbones.iter().any(|b| b != "mock");
        if let Some(dir) = &self.monitor {
            for b in &self.backbones {
                let spec = MonitorSpec {
                    dir: dir.clone(),
                    calibration: self.calibration.clone(),
                    source: None,
                    runtime: None,
                    precision: None,
                };
                cfg.monitors.insert(b.clone(), spec);
            }
        }
        if let Some(p) = self.monitor_precision {
            for m in cfg.monitors.values_mut() {
                m.precision = Some(p);
            }
        }
        replace(&mut cfg.backbones, self.backbones);
        replace(&mut cfg.runtimes, self.runtimes);
        replace(&mut cfg.schemes, self.schemes);
        replace(&mut cfg.tasks, self.tasks);
        replace(&mut cfg.settings, self.settings);
        if self.config.is_none() && model_backbone {
            eval::default_model_lists(&mut cfg);
        }
        Ok(cfg)
    }

    /// Runs (or resumes) the evaluation, writes its report and prints it.
    pub fn run(self) -> anyhow::Result<()> {
        let threads = self.threads.get();
        let (out, shard) = (self.out.clone(), self.shard);
        let cfg = self.config()?;
        let mut plan = EvalPlan::resolve(&cfg).context("tempo eval failed")?;
        if let Some(s) = shard {
            plan = plan.sharded(s);
        }
        let stats = eval::run(&plan, &out, threads, super::tty()).context("tempo eval failed")?;
        let (md, results) = eval::write_report_with_results(&out)?;
        println!(
            "tempo eval: {} episodes run, {} found done (resumed), {:.1} s on {threads} threads; seeds {}..{}\n",
            stats.ran,
            stats.resumed,
            stats.wall_seconds,
            cfg.seed,
            cfg.seed + cfg.trials as u64
        );
        super::print_report(&md);
        let fixed: std::collections::BTreeSet<&str> = results
            .iter()
            .flat_map(|b| &b.frontier)
            .filter(|r| r.k.is_some())
            .map(|r| r.scheme.as_str())
            .collect();
        if fixed.len() >= 2 {
            println!("Against the fixed-k frontier:");
            for line in eval::verdict_lines(&results) {
                println!("  {line}");
            }
            println!();
        }
        println!("written to {}", out.display());
        Ok(())
    }
}

/// A list the command line gave replaces the config's.
fn replace<T>(list: &mut Vec<T>, over: Vec<T>) {
    if !over.is_empty() {
        *list = over;
    }
}
