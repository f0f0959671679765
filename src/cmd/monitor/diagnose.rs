//! `tempo monitor diagnose`: the palindrome construction, the held-out traces and the reduced
//! precisions' decisions against fp32.

use std::path::PathBuf;

use anyhow::Context;
use tempo_backends::FeatureSource;
use tempo_backends::rpm::{Core, TrainOptions};
use tempowam::monitor::TrainArgs;
use tempowam::output::Table;

use crate::cmd::args::{Cache, Datasets, RuntimeName, SizeName};

/// Which diagnostic.
#[derive(clap::Subcommand)]
pub enum Diagnose {
    /// Trains on each demonstration followed by its time-reversed copy (standard labels) and on the
    /// plain demonstrations, and reports both held-out correlations (JSON + PNG).
    Palindrome(Palindrome),
    /// Progress estimates on the held-out demonstrations against their labels u / T_ep (JSON +
    /// PNG); rollouts get theirs in `tempo report`.
    Traces(Traces),
    /// A reduced-precision step graph (int8, bf16) against fp32 on the TempoWAM rows of an
    /// evaluation config: the share of decisions it makes as fp32 does on fp32's episodes, and its
    /// SR and calls against fp32's 95% intervals (JSON + markdown).
    Precision(PrecisionArgs),
}

impl Diagnose {
    /// Runs the diagnostic chosen.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Diagnose::Palindrome(d) => d.run(),
            Diagnose::Traces(d) => d.run(),
            Diagnose::Precision(d) => d.run(),
        }
    }
}

/// `tempo monitor diagnose palindrome`.
#[derive(clap::Args)]
pub struct Palindrome {
    #[command(flatten)]
    datasets: Datasets,
    /// The model whose encoder gives the features.
    #[arg(long, default_value = "zoo/fastwam-s2")]
    wam: PathBuf,
    /// Network size.
    #[arg(long, value_enum, default_value_t = SizeName::Small)]
    size: SizeName,
    /// Epochs of each run.
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long, default_value = "runs/palindrome")]
    out: PathBuf,
    #[command(flatten)]
    cache: Cache,
}

impl Palindrome {
    fn run(self) -> anyhow::Result<()> {
        let (epochs, seed) = (self.epochs, self.seed);
        let options = TrainOptions { epochs, seed, ..Default::default() };
        let args = TrainArgs {
            datasets: self.datasets.datasets,
            wam: self.wam,
            encoder_runtime: "burn".into(),
            source: FeatureSource::Own,
            horizon: None,
            n_p: 10,
            p_replan: 0.2,
            variants: 1,
            size: self.size.name().into(),
            core: Core::Gru,
            options,
            out: self.out.clone(),
            name: "palindrome".into(),
            cache: self.cache.cache,
            palindrome: false,
            // The diagnostic's own folders: a rerun replaces them.
            overwrite: true,
            progress: crate::cmd::tty(),
        };
        let r =
            tempowam::monitor::palindrome::run(&args).context("tempo monitor diagnose palindrome failed")?;
        println!(
            "tempo monitor diagnose palindrome: {epochs} epochs each, seed {seed}, own-encoding features\n"
        );
        let mut t = Table::left_right::<&str, _>(
            &[],
            &["epoch", "held-out corr (demonstrations)", "held-out corr (palindromes)"],
        );
        for (a, b) in r.normal.iter().zip(&r.palindrome) {
            t.row([a.epoch.to_string(), format!("{:.3}", a.heldout_corr), format!("{:.3}", b.heldout_corr)]);
        }
        println!("{}\nwritten to {}", t.finish(), self.out.display());
        Ok(())
    }
}

/// `tempo monitor diagnose traces`.
#[derive(clap::Args)]
pub struct Traces {
    /// Monitor folder.
    #[arg(long, default_value = "monitors/rpm-fastwam-s2")]
    monitor: PathBuf,
    /// LeRobot dataset (repeat the flag; default: the card's training datasets, in order).
    #[arg(long = "dataset")]
    datasets: Vec<PathBuf>,
    /// Runtime of the feature encoder.
    #[arg(long, value_enum, default_value_t = RuntimeName::Burn)]
    encoder_runtime: RuntimeName,
    /// Output folder.
    #[arg(long, default_value = "runs/traces")]
    out: PathBuf,
    #[command(flatten)]
    cache: Cache,
}

impl Traces {
    fn run(self) -> anyhow::Result<()> {
        let runtime = tempo_backends::Runtime::from(self.encoder_runtime).name();
        let r = tempowam::monitor::traces::run(
            &self.monitor,
            &self.datasets,
            runtime,
            &self.out,
            &self.cache.cache,
            crate::cmd::tty(),
        )
        .context("tempo monitor diagnose traces failed")?;
        println!("tempo monitor diagnose traces: {} on its held-out demonstrations\n", r.monitor);
        let mut table =
            Table::left_right(&["task"], &["demonstrations", "corr(v_t, u / T_ep)", "mean abs error"]);
        for (id, t) in &r.tasks {
            table.row([
                id.clone(),
                t.traces.len().to_string(),
                format!("{:.3}", t.corr),
                format!("{:.3}", t.mean_abs_error),
            ]);
        }
        let all: usize = r.tasks.values().map(|t| t.traces.len()).sum();
        table.row(["all".to_string(), all.to_string(), format!("{:.3}", r.corr), String::new()]);
        println!("{}\nwritten to {}", table.finish(), self.out.display());
        Ok(())
    }
}

/// `tempo monitor diagnose precision`.
#[derive(clap::Args)]
pub struct PrecisionArgs {
    /// The reduced precision: int8 (ort, fused) or bf16 (tch, fused).
    #[arg(long, default_value = "int8")]
    precision: tempo_backends::Precision,
    /// The runtime of the reduced monitor (default: the config's monitor runtime in the
    /// evaluation; ort for int8 and tch for bf16 on the held-out demonstrations).
    #[arg(long)]
    runtime: Option<crate::cmd::args::RuntimeName>,
    /// Evaluation config; only its TempoWAM schemes run.
    #[arg(long, default_value = "configs/eval-full.toml")]
    config: PathBuf,
    /// Override the config's first seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override the config's trials.
    #[arg(long)]
    trials: Option<usize>,
    /// Override the config's tasks (repeat).
    #[arg(long = "task")]
    tasks: Vec<String>,
    /// Output folder (precision.json, precision.md).
    #[arg(long, default_value = "docs/monitor/precision")]
    out: PathBuf,
    /// Also compare on the held-out demonstrations of this monitor's training datasets (which
    /// must exist: docs/MONITOR.md), with this calibration file's kappa_task.
    #[arg(long)]
    heldout_monitor: Option<PathBuf>,
    /// The calibration file of `--heldout-monitor`.
    #[arg(long, requires = "heldout_monitor")]
    heldout_calibration: Option<PathBuf>,
    #[command(flatten)]
    cache: Cache,
    #[command(flatten)]
    threads: crate::cmd::args::Threads,
}

impl PrecisionArgs {
    fn run(self) -> anyhow::Result<()> {
        let mut cfg = tempowam::eval::EvalConfig::load(&self.config)?;
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        if let Some(t) = self.trials {
            cfg.trials = t;
        }
        if !self.tasks.is_empty() {
            cfg.tasks = self.tasks;
        }
        let runtime = self.runtime.map(tempo_backends::Runtime::from);
        let heldout = match &self.heldout_monitor {
            Some(m) => {
                let cal = self.heldout_calibration.clone().unwrap_or_else(|| m.join("calibration.json"));
                Some(
                    tempowam::monitor::precision_traces::run(
                        m,
                        &cal,
                        self.precision,
                        runtime,
                        &self.cache.cache,
                    )
                    .context("tempo monitor diagnose precision: the held-out demonstrations")?,
                )
            }
            None => None,
        };
        let r = tempowam::monitor::precision::run(
            &cfg,
            self.precision,
            runtime,
            self.threads.get(),
            &self.out,
            heldout,
        )
        .context("tempo monitor diagnose precision failed")?;
        println!("{}\nwritten to {}", r.to_markdown(), self.out.display());
        Ok(())
    }
}
