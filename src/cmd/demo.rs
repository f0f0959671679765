//! `tempo demo`: the toy task and the mock WAM under fixed-k and TempoWAM with an oracle monitor.

use std::path::PathBuf;

use anyhow::Context;
use tempo_core::Config;
use tempowam::demo::{self, DemoOptions};

use super::args::Threads;

/// Toy task + mock WAM under fixed-k and TempoWAM (oracle monitor).
#[derive(clap::Args)]
pub struct Demo {
    /// Episodes per task, setting and scheme.
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// Seed of the first episode (episode i uses seed + i under every scheme).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    threads: Threads,
    /// Core config (TOML) with the scheme constants; defaults are the paper's.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Results folder: episodes.jsonl, summary.{json,md}, config.toml, delta-*.json.
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
    /// Write nothing, only print the table.
    #[arg(long)]
    no_out: bool,
}

impl Demo {
    /// Runs the demo and prints its table.
    pub fn run(self) -> anyhow::Result<()> {
        let config = match &self.config {
            Some(p) => Config::load(p)?,
            None => Config::default(),
        };
        let threads = self.threads.get();
        let opts = DemoOptions {
            episodes: self.episodes,
            seed: self.seed,
            threads,
            out: (!self.no_out).then_some(self.out),
            config,
            progress: super::tty(),
        };
        let result = demo::run(&opts).context("tempo demo failed")?;
        println!(
            "tempo demo: toy task, mock WAM, oracle monitor; {} episodes per row and scheme, seeds {}..{}, {:.1} s on {threads} threads\n",
            opts.episodes,
            opts.seed,
            opts.seed + opts.episodes as u64,
            result.wall_seconds
        );
        println!("{}", result.summary.to_markdown());
        println!(
            "SR in %; Calls = WAM calls per successful episode; Steps = steps per successful episode; (+/-) = difference to the first scheme."
        );
        if let Some(dir) = &opts.out {
            println!("results written to {}", dir.display());
        }
        Ok(())
    }
}
