//! `tempo experts`: every task's scripted expert, its success rate and episode length.

use std::path::PathBuf;

use anyhow::Context;
use tempowam::eval::SettingName;
use tempowam::experts::{self, ExpertOptions};

use super::args::{Json, Tasks, Threads};

/// Runs every task's scripted expert.
#[derive(clap::Args)]
pub struct Experts {
    /// Setting.
    #[arg(long, value_enum, default_value_t = SettingName::Clean)]
    setting: SettingName,
    #[command(flatten)]
    tasks: Tasks,
    /// Episodes per task.
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    threads: Threads,
    #[command(flatten)]
    json: Json,
    /// Run the expert as a fixed-K planner: its nominal-mode plan of K actions runs open loop,
    /// then it plans again (the ceiling of an open-loop chunk planner under Fixed-K).
    #[arg(long, value_name = "K")]
    open_loop: Option<usize>,
}

impl Experts {
    /// Runs the experts and prints their table.
    pub fn run(self) -> anyhow::Result<()> {
        let threads = self.threads.get();
        let json: Option<PathBuf> = self.json.json;
        let o = ExpertOptions {
            setting: self.setting.name().into(),
            tasks: self.tasks.tasks,
            episodes: self.episodes,
            seed: self.seed,
            threads,
            json,
            open_loop: self.open_loop,
            progress: super::tty(),
        };
        let r = experts::run(&o).context("tempo experts failed")?;
        println!(
            "tempo experts{}: setting {}, {} episodes per task, seeds {}..{}, {:.1} s on {threads} threads\n",
            r.open_loop.map_or(String::new(), |k| format!(" (nominal plans of {k} actions run open loop)")),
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
