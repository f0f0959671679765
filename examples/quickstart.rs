//! Quick start: run the toy task with the mock WAM under fixed-24 and TempoWAM (oracle monitor) and
//! print the SR / Calls / Steps table.
//!
//! `cargo run --example quickstart -- [EPISODES]`

use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
use tempo_core::{Config, EpisodeReport, Executor, FixedScheme, KappaTable, SharedDeltaBook, Summary};

fn main() -> anyhow::Result<()> {
    let episodes: u64 = std::env::args().nth(1).map(|a| a.parse()).transpose()?.unwrap_or(50);
    let mut reports: Vec<EpisodeReport> = Vec::new();
    for task in [ToyTask::Traverse, ToyTask::Thread] {
        let mut env = ToyEnv::new(task, "randomized");

        // The usual execution layer: 24 of every 32 actions, then a new WAM call.
        let mut fixed = Executor::builder(MockWam::for_env(&env)).scheme(FixedScheme::new(24)).build()?;
        // TempoWAM: 10 actions, then one monitored decision per slice of up to 10.
        let tempo = Config::default().tempo.build(
            env.oracle(),
            KappaTable::default(),
            SharedDeltaBook::in_memory(),
        )?;
        let mut adaptive = Executor::builder(MockWam::for_env(&env)).scheme(tempo).build()?;

        for seed in 0..episodes {
            reports.push(fixed.run_episode(&mut env, seed)?);
            reports.push(adaptive.run_episode(&mut env, seed)?);
        }
    }
    println!("{}", Summary::from_reports(&reports).to_markdown());
    Ok(())
}
