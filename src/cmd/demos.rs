//! `tempo demos`: expert demonstrations (or DAgger labels) recorded as a LeRobot v3 dataset.

use std::path::PathBuf;

use anyhow::Context;
use tempo_adapters::suite::Perturbation;
use tempowam::dagger::DaggerOptions;
use tempowam::demos::{self, DemoOptions};
use tempowam::eval::SettingName;
use tempowam::output::Table;

use super::args::{RuntimeName, Tasks, Threads};

/// Records expert demonstrations as a LeRobot v3 dataset.
#[derive(clap::Args)]
pub struct Demos {
    /// Dataset folder.
    #[arg(long)]
    out: PathBuf,
    /// Successful episodes per task.
    #[arg(long, default_value_t = 50)]
    episodes: usize,
    /// Setting.
    #[arg(long, value_enum, default_value_t = SettingName::Clean)]
    setting: SettingName,
    #[command(flatten)]
    tasks: Tasks,
    /// First seed (demonstration seeds are 1000000000..2000000000).
    #[arg(long, default_value_t = 1_000_000_000)]
    seed: u64,
    /// Replace an existing dataset folder.
    #[arg(long)]
    overwrite: bool,
    /// Record a 64x64 RGB image per frame (build with `--features renderer`).
    #[arg(long)]
    images: bool,
    /// DART: add Gaussian noise of this standard deviation to the executed motion values
    /// (dx, dy, dz, dyaw); the recorded actions stay the expert's corrections.
    #[arg(long, default_value_t = 0.0)]
    perturb: f64,
    /// With --perturb: perturb only this many consecutive steps from a random start within
    /// the task's mean length, and record only what follows (recovery demonstrations).
    #[arg(long, default_value_t = 0)]
    perturb_steps: usize,
    /// DAgger: this model folder drives (fixed-k execution) and every episode of the dataset is
    /// one labelled chunk, the expert's nominal-mode actions from a state the model reached
    /// (train on it with `python/train_wam.py --chunks DIR`); --episodes counts rollouts.
    #[arg(long, value_name = "MODEL")]
    dagger: Option<PathBuf>,
    /// With --dagger: the model's runtime.
    #[arg(long, value_enum, default_value_t = RuntimeName::Ort)]
    dagger_runtime: RuntimeName,
    /// With --dagger: actions executed per model call.
    #[arg(long, default_value_t = 24)]
    dagger_k: usize,
    /// With --dagger: a label every this many steps of a rollout.
    #[arg(long, default_value_t = 8)]
    dagger_stride: usize,
    #[command(flatten)]
    threads: Threads,
}

impl Demos {
    /// Records the dataset and prints what it holds per task.
    pub fn run(self) -> anyhow::Result<()> {
        let o = DemoOptions {
            out: self.out,
            episodes: self.episodes,
            setting: self.setting.name().into(),
            tasks: self.tasks.tasks,
            seed: self.seed,
            overwrite: self.overwrite,
            images: self.images,
            perturb: Perturbation { sigma: self.perturb, burst: self.perturb_steps },
            dagger: self.dagger.map(|model| DaggerOptions {
                model,
                runtime: self.dagger_runtime.into(),
                k: self.dagger_k,
                stride: self.dagger_stride,
            }),
            threads: self.threads.get(),
            progress: super::tty(),
        };
        let s = demos::run(&o).context("tempo demos failed")?;
        println!(
            "tempo demos: LeRobot v3 dataset at {} ({} frames, setting {}, seeds from {})\n",
            o.out.display(),
            s.frames,
            o.setting,
            o.seed
        );
        let counts = if o.dagger.is_some() {
            ["labelled chunks", "failed model rollouts"]
        } else {
            ["episodes", "failed expert episodes skipped"]
        };
        let mut t = Table::left_right(&["task"], &counts);
        for (task, kept, failed) in &s.per_task {
            t.row([task.clone(), kept.to_string(), failed.to_string()]);
        }
        print!("{}", t.finish());
        Ok(())
    }
}
