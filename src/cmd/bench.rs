//! `tempo bench`: evaluation throughput, model latency, monitor latency and environment speed, each
//! written as JSON with the machine it ran on.

use std::path::PathBuf;

use anyhow::Context;
use tempo_backends::Runtime;
#[cfg(feature = "mujoco")]
use tempowam::eval::SettingName;

use super::args::{Json, RuntimeName};

#[path = "overlap.rs"]
mod overlap;
#[cfg(feature = "remote")]
#[path = "bench_remote.rs"]
mod remote;

/// What to benchmark.
#[derive(clap::Subcommand)]
pub enum Bench {
    /// Evaluation throughput on 1 and 2 workers for fixed and TempoWAM, and the share of wall time
    /// spent in model, environment, scheme + monitor and executor.
    Eval(EvalBench),
    /// Per-call latency p50 / p99 of every zoo model on every runtime compiled in, batch 1 and 5,
    /// one intra-op thread, side by side in one run.
    Model(ModelBench),
    /// Per-decision latency of the trained monitor on every runtime, shared features and own
    /// encoding, against one WAM call and the weight-streaming floor of this machine.
    Monitor(MonitorBench),
    /// TempoBench environment steps per second, per task, on 1 and 2 threads.
    #[cfg(feature = "mujoco")]
    Env(EnvBench),
    /// Overlapped inference in simulated time: TempoWAM synchronous and overlapped, and LeRobot's
    /// async client, per call latency; SR, wall time against its floor, starved ticks, jerk.
    Overlap(overlap::OverlapBench),
    /// Round trip of one call to a model served over the openpi protocol on loopback, against the
    /// same model in-process, and the share taken by encoding and decoding.
    #[cfg(feature = "remote")]
    Remote(remote::RemoteBench),
}

impl Bench {
    /// Runs the benchmark chosen.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Bench::Eval(b) => b.run(),
            Bench::Model(b) => b.run(),
            Bench::Monitor(b) => b.run(),
            #[cfg(feature = "mujoco")]
            Bench::Env(b) => b.run(),
            Bench::Overlap(b) => b.run(),
            #[cfg(feature = "remote")]
            Bench::Remote(b) => b.run(),
        }
    }
}

/// `tempo bench eval`.
#[derive(clap::Args)]
pub struct EvalBench {
    /// Episodes per scheme and worker count (on the toy a round of fewer than a few hundred is
    /// timed in under a millisecond, where starting the two workers shows).
    #[arg(long, default_value_t = 4000)]
    episodes: usize,
    /// Rounds, each over both schemes in turn.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    #[command(flatten)]
    json: Json,
}

impl EvalBench {
    fn run(self) -> anyhow::Result<()> {
        let b = tempowam::bench_eval::run(self.episodes, self.rounds, self.json.json.as_deref())
            .context("tempo bench eval failed")?;
        println!(
            "tempo bench eval: backbone {}, {} episodes per scheme over {}\n",
            b.backbone,
            b.episodes,
            b.tasks.join(", ")
        );
        println!("{}", b.to_markdown());
        Ok(())
    }
}

/// `tempo bench model`.
#[derive(clap::Args)]
pub struct ModelBench {
    /// Model folders (repeat the flag); default the shipped zoo.
    #[arg(long = "model")]
    models: Vec<PathBuf>,
    /// Runtimes (repeat); default every runtime compiled in.
    #[arg(long = "runtime", value_enum)]
    runtimes: Vec<RuntimeName>,
    /// Timed calls per (model, runtime, batch).
    #[arg(long, default_value_t = 300)]
    calls: usize,
    #[command(flatten)]
    json: Json,
}

impl ModelBench {
    fn run(self) -> anyhow::Result<()> {
        let models = if self.models.is_empty() {
            tempowam::eval::EvalConfig::default().models.into_values().collect()
        } else {
            self.models
        };
        let runtimes: Vec<Runtime> = if self.runtimes.is_empty() {
            tempowam::bench_model::compiled_runtimes()
        } else {
            self.runtimes.into_iter().map(Runtime::from).collect()
        };
        let b = tempowam::bench_model::run(&models, &runtimes, self.calls, self.json.json.as_deref())
            .context("tempo bench model failed")?;
        println!(
            "tempo bench model: {} calls per cell, {} intra-op thread, interleaved in 10 rounds\n",
            self.calls, b.threads
        );
        println!("{}", b.to_markdown());
        Ok(())
    }
}

/// `tempo bench monitor`.
#[derive(clap::Args)]
pub struct MonitorBench {
    /// Monitor folder.
    #[arg(long, default_value = "monitors/rpm-fastwam-s2")]
    monitor: PathBuf,
    /// The FastWAM-style model it is compared with.
    #[arg(long, default_value = "zoo/fastwam-s2")]
    wam: PathBuf,
    /// Decisions timed per cell.
    #[arg(long, default_value_t = 500)]
    decisions: usize,
    /// Rounds, each over every cell in turn (with a floor round after each cell).
    #[arg(long, default_value_t = tempowam::bench_monitor::ROUNDS)]
    rounds: usize,
    #[command(flatten)]
    json: Json,
}

impl MonitorBench {
    fn run(self) -> anyhow::Result<()> {
        let b = tempowam::bench_monitor::run(
            &self.monitor,
            &self.wam,
            self.decisions,
            self.rounds,
            self.json.json.as_deref(),
        )
        .context("tempo bench monitor failed")?;
        println!("tempo bench monitor: one intra-op thread, batch 1\n\n{}", b.to_markdown());
        Ok(())
    }
}

/// `tempo bench env`.
#[cfg(feature = "mujoco")]
#[derive(clap::Args)]
pub struct EnvBench {
    /// Setting.
    #[arg(long, value_enum, default_value_t = SettingName::Clean)]
    setting: SettingName,
    /// Steps timed per task, thread and round.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
    /// Rounds, each over every task and the reference scene in turn.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    #[command(flatten)]
    json: Json,
}

#[cfg(feature = "mujoco")]
impl EnvBench {
    fn run(self) -> anyhow::Result<()> {
        let b =
            tempowam::bench_env::run(self.setting.name(), self.steps, self.rounds, self.json.json.as_ref())
                .context("tempo bench env failed")?;
        println!(
            "tempo bench env: setting {}, {} steps per task, thread and round (expert actions replayed)\n",
            b.setting, b.steps
        );
        println!("{}", b.to_markdown());
        Ok(())
    }
}
