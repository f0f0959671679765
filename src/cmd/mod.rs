//! The `tempo` command line: one module per command, each an argument struct whose `run` does the
//! work through the library and prints the result.

mod args;
mod bench;
#[cfg(feature = "demo")]
mod demo;
#[cfg(feature = "mujoco")]
mod demos;
#[cfg(feature = "mujoco")]
mod diagnose;
mod eval;
#[cfg(feature = "mujoco")]
mod experts;
#[cfg(feature = "burn")]
mod monitor;
mod report;
#[cfg(feature = "remote")]
mod serve;

use clap::{Parser, Subcommand};

/// The command line.
#[derive(Parser)]
#[command(name = "tempo", version, about = "Adaptive execution for World Action Models (TempoWAM)")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

impl Cli {
    /// Runs the command given.
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            #[cfg(feature = "demo")]
            Command::Demo(c) => c.run(),
            Command::Eval(c) => c.run(),
            Command::Report(c) => c.run(),
            #[cfg(feature = "remote")]
            Command::Serve(c) => c.run(),
            #[cfg(feature = "mujoco")]
            Command::Experts(c) => c.run(),
            #[cfg(feature = "mujoco")]
            Command::Demos(c) => c.run(),
            Command::Bench { what } => what.run(),
            #[cfg(feature = "burn")]
            Command::Monitor { what } => what.run(),
            #[cfg(feature = "mujoco")]
            Command::Diagnose { what } => what.run(),
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Toy task + mock WAM under fixed-k and TempoWAM (oracle monitor): prints the SR / Calls / Steps table.
    #[cfg(feature = "demo")]
    Demo(demo::Demo),
    /// Compares execution schemes: backbones x runtimes x schemes x tasks x settings x trials from a
    /// TOML config; resumable; writes results.jsonl, summary.{md,json} and plots.
    Eval(eval::Eval),
    /// Regenerates summary.md, summary.json and the plots of run folders from their results alone.
    Report(report::Report),
    /// Serves a model folder over the openpi websocket protocol (any openpi client can call it).
    #[cfg(feature = "remote")]
    Serve(serve::Serve),
    /// Runs every task's scripted expert and reports its success rate and episode length.
    #[cfg(feature = "mujoco")]
    Experts(experts::Experts),
    /// Records expert demonstrations as a LeRobot v3 dataset.
    #[cfg(feature = "mujoco")]
    Demos(demos::Demos),
    /// Benchmarks (results as JSON).
    Bench {
        #[command(subcommand)]
        what: bench::Bench,
    },
    /// The recurrent progress monitor: train, calibrate, diagnose.
    #[cfg(feature = "burn")]
    Monitor {
        #[command(subcommand)]
        what: monitor::Monitor,
    },
    /// Structural checks of the benchmark.
    #[cfg(feature = "mujoco")]
    Diagnose {
        #[command(subcommand)]
        what: diagnose::Diagnose,
    },
}

/// Whether progress bars are drawn (standard error is a terminal).
fn tty() -> bool {
    std::io::IsTerminal::is_terminal(&std::io::stderr())
}

/// Prints a run folder's report without its leading config block (the TOML the run resolved to,
/// which the file keeps).
fn print_report(md: &str) {
    println!("{}", md.split_once("```\n\n").map_or(md, |(_, rest)| rest));
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_well_formed() {
        super::Cli::command().debug_assert();
    }
}
