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
    /// Runs every task's scripted expert and reports its success rate and episode length.
    #[cfg(feature = "mujoco")]
    Experts {
        /// Setting: clean or randomized.
        #[arg(long, default_value = "clean")]
        setting: String,
        /// Only these tasks (repeat the flag); default all.
        #[arg(long = "task")]
        tasks: Vec<String>,
        /// Episodes per task.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// First seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Write the results as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

fn default_threads(threads: Option<usize>) -> usize {
    threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
}

fn tty() -> bool {
    std::io::IsTerminal::is_terminal(&std::io::stderr())
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Demo { episodes, seed, threads, config, out, no_out } => {
            let config = match &config {
                Some(p) => Config::load(p)?,
                None => Config::default(),
            };
            let threads = default_threads(threads);
            let opts = DemoOptions {
                episodes,
                seed,
                threads,
                out: (!no_out).then_some(out),
                config,
                progress: tty(),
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
        #[cfg(feature = "mujoco")]
        Command::Experts { setting, tasks, episodes, seed, threads, json } => {
            let threads = default_threads(threads);
            let o = tempowam::experts::ExpertOptions {
                setting,
                tasks,
                episodes,
                seed,
                threads,
                json,
                progress: tty(),
            };
            let r = tempowam::experts::run(&o).context("tempo experts failed")?;
            println!(
                "tempo experts: setting {}, {} episodes per task, seeds {}..{}, {:.1} s on {threads} threads\n",
                r.setting,
                r.episodes,
                r.seed,
                r.seed + r.episodes as u64,
                r.wall_seconds
            );
            println!("{}", r.to_markdown());
            Ok(())
        }
    }
}
