//! `tempo diagnose`: structural checks of the benchmark (open-loop stage success of the expert and
//! of a WAM's chunks, AAC's motion floor).

use std::path::PathBuf;

use anyhow::Context;
use tempowam::diagnose::{OpenLoopOptions, Planner};
use tempowam::eval::EvalConfig;

use super::args::{Datasets, RuntimeName, Tasks, Threads};

/// Which check.
#[derive(clap::Subcommand)]
pub enum Diagnose {
    /// Stage success after k open-loop expert actions, by stage and setting (JSON + PNG).
    OpenLoop(OpenLoop),
    /// Stage success after the first k actions of one WAM chunk, by easy / hard stage and setting,
    /// over every task (the paper's Fig. 1 for a backbone; JSON + PNG).
    ChunkReliability(ChunkReliability),
    /// AAC's motion threshold move_th in TempoBench's action units, from expert demonstrations:
    /// the median motion the expert makes in the first fraction of a chunk (JSON + table).
    AacFloor(AacFloor),
}

impl Diagnose {
    /// Runs the check chosen.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Diagnose::OpenLoop(d) => d.common.run("open-loop", vec![d.task], Planner::Expert),
            Diagnose::ChunkReliability(d) => d.run(),
            Diagnose::AacFloor(d) => d.run(),
        }
    }
}

/// `tempo diagnose open-loop`.
#[derive(clap::Args)]
pub struct OpenLoop {
    /// Task id.
    #[arg(long)]
    task: String,
    #[command(flatten)]
    common: OpenLoopArgs,
}

/// `tempo diagnose chunk-reliability`.
#[derive(clap::Args)]
pub struct ChunkReliability {
    /// Backbone: `fastwam`, `motus` or a model card's folder.
    #[arg(long)]
    backbone: String,
    /// Runtime.
    #[arg(long, value_enum, default_value_t = RuntimeName::Ort)]
    runtime: RuntimeName,
    #[command(flatten)]
    tasks: Tasks,
    #[command(flatten)]
    common: OpenLoopArgs,
}

impl ChunkReliability {
    fn run(self) -> anyhow::Result<()> {
        let dir = EvalConfig::default()
            .model_dir(&self.backbone)
            .context("the mock has no TempoBench chunks: pick fastwam, motus or a model folder")?;
        let tasks = if self.tasks.tasks.is_empty() {
            let card = tempo_backends::ModelCard::load(&dir)?;
            tempo_adapters::suite::known_by(&card.instructions).iter().map(|t| t.id.to_string()).collect()
        } else {
            self.tasks.tasks
        };
        let runtime = tempo_backends::Runtime::from(self.runtime).name().to_string();
        let planner = Planner::Model { backbone: self.backbone, dir, runtime };
        self.common.run("chunk-reliability", tasks, planner)
    }
}

/// What both open-loop diagnostics take.
#[derive(clap::Args)]
pub struct OpenLoopArgs {
    /// Reference expert episodes per task and setting.
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Open-loop lengths.
    #[arg(long, value_delimiter = ',', default_value = "4,8,16,24,32")]
    k: Vec<usize>,
    /// Steps between start states along each reference episode.
    #[arg(long, default_value_t = 4)]
    stride: usize,
    /// Extra steps a recovery may take before the stage counts as failed.
    #[arg(long, default_value_t = 10)]
    slack: usize,
    #[command(flatten)]
    threads: Threads,
    /// Output folder.
    #[arg(long, default_value = "runs/diagnose")]
    out: PathBuf,
}

impl OpenLoopArgs {
    fn run(self, name: &str, tasks: Vec<String>, planner: Planner) -> anyhow::Result<()> {
        let o = OpenLoopOptions {
            tasks,
            planner,
            episodes: self.episodes,
            seed: self.seed,
            ks: self.k,
            stride: self.stride,
            slack: self.slack,
            threads: self.threads.get(),
            out: self.out,
            progress: super::tty(),
        };
        let r = tempowam::diagnose::run(&o).with_context(|| format!("tempo diagnose {name} failed"))?;
        println!(
            "tempo diagnose {name}: {}, {} reference episodes per task and setting (seeds {}..{}), start every {} steps, slack {}\n",
            o.tasks.join(", "),
            o.episodes,
            o.seed,
            o.seed + o.episodes as u64,
            o.stride,
            o.slack
        );
        println!("{}", r.to_markdown());
        println!("stage success in %; written to {}", o.out.display());
        Ok(())
    }
}

/// `tempo diagnose aac-floor`.
#[derive(clap::Args)]
pub struct AacFloor {
    #[command(flatten)]
    datasets: Datasets,
    /// Chunk size of the backbone AAC runs on.
    #[arg(long, default_value_t = 32)]
    horizon: usize,
    /// k* / H: where in the chunk the expert's motion is read.
    #[arg(long, default_value_t = 0.25)]
    fraction: f64,
    /// A window starts every this many frames.
    #[arg(long, default_value_t = 4)]
    stride: usize,
    /// Also report the floor at these thresholds (repeat the flag).
    #[arg(long)]
    compare: Vec<f32>,
    /// Eval config whose [core.aac] gives the action groups.
    #[arg(long, default_value = "configs/eval-full.toml")]
    config: PathBuf,
    /// Output JSON.
    #[arg(long, default_value = "runs/aac_floor.json")]
    out: PathBuf,
}

impl AacFloor {
    fn run(self) -> anyhow::Result<()> {
        let cfg = EvalConfig::load(&self.config)?;
        cfg.validate()?;
        let args = tempowam::aac_floor::FloorArgs {
            datasets: self.datasets.datasets,
            horizon: self.horizon,
            fraction: self.fraction,
            stride: self.stride,
            compare: self.compare,
            params: cfg.core.aac.clone(),
        };
        let r = tempowam::aac_floor::run(&args, &self.out).context("tempo diagnose aac-floor failed")?;
        println!("tempo diagnose aac-floor: action groups from {}\n", self.config.display());
        println!("{}", r.to_markdown());
        println!("written to {}", self.out.display());
        Ok(())
    }
}
