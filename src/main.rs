//! The `tempo` command line.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use tempo_core::Config;
use tempowam::demo::{self, DemoOptions};

#[derive(Parser)]
#[command(name = "tempo", version, about = "Adaptive execution for World Action Models (TempoWAM)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Toy task + mock WAM under fixed-k and TempoWAM (oracle monitor): prints the SR / Calls / Steps table.
    Demo {
        /// Episodes per task, setting and scheme.
        #[arg(long, default_value_t = 500)]
        episodes: usize,
        /// Seed of the first episode (episode i uses seed + i under every scheme).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Core config (TOML) with the scheme constants; defaults are the paper's.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Results folder: episodes.jsonl, summary.{json,md}, config.toml, delta-*.json.
        #[arg(long, default_value = "runs/demo")]
        out: PathBuf,
        /// Write nothing, only print the table.
        #[arg(long)]
        no_out: bool,
    },
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Demo { episodes, seed, threads, config, out, no_out } => {
            let config = match &config {
                Some(p) => Config::load(p)?,
                None => Config::default(),
            };
            let threads =
                threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
            let opts = DemoOptions {
                episodes,
                seed,
                threads,
                out: (!no_out).then_some(out),
                config,
                progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
            };
            let result = demo::run(&opts).context("tempo demo failed")?;
            println!(
                "tempo demo: toy task, mock WAM, oracle monitor; {episodes} episodes per row and scheme, seeds {seed}..{}, {:.1} s on {threads} threads\n",
                seed + episodes as u64,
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
}
