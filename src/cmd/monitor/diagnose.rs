//! `tempo monitor diagnose`: the palindrome construction and the held-out traces.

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
}

impl Diagnose {
    /// Runs the diagnostic chosen.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Diagnose::Palindrome(d) => d.run(),
            Diagnose::Traces(d) => d.run(),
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
