//! `tempo bench overlap`: its flags.

use anyhow::Context;
use tempo_backends::Runtime;
use tempo_core::overlap::{BlendShape, LeRobotParams, OverlapParams};
use tempowam::bench_overlap::{OverlapScheme, OverlapSetup};
use tempowam::eval::{EvalConfig, SettingName};

use crate::cmd::args::{Json, RuntimeName, Tasks, Threads};

/// `tempo bench overlap`.
#[derive(clap::Args)]
pub struct OverlapBench {
    /// Backbone: `fastwam` (zoo/fastwam-s2 with monitors/rpm-fastwam-s2), `fastwam-rtc`
    /// (zoo/fastwam-s2-rtc, trained to continue committed actions, with the same monitor; its
    /// inpainting schemes need `--runtime burn`), `mock` (the toy), or a server's URL
    /// (`ws://HOST:PORT`, serving zoo/fastwam-s2: `tempo serve --model fastwam --delay-ms 50`), run
    /// in real time with monitors/rpm-fastwam-s2 here.
    #[arg(long, default_value = "fastwam")]
    backbone: String,
    /// The zoo model's runtime (default ort); the inpainting schemes need burn.
    #[arg(long)]
    runtime: Option<RuntimeName>,
    #[command(flatten)]
    tasks: Tasks,
    /// Settings (repeat); default both.
    #[arg(long = "setting", value_enum)]
    settings: Vec<SettingName>,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Episodes per task, setting, latency and scheme (seeds `seed..seed + episodes`).
    #[arg(long, default_value_t = 50)]
    episodes: usize,
    /// Simulated call latencies in ms (repeat); default 0, 50 and 200 (none with a remote backbone,
    /// whose latency is measured).
    #[arg(long = "latency")]
    latencies: Vec<f64>,
    /// Schemes (repeat); default every one the model runs (the inpainting ones when it honours a
    /// committed prefix: the FastWAM-style models on burn, a server that says `inpainting`).
    #[arg(long = "scheme", value_enum)]
    schemes: Vec<OverlapScheme>,
    /// Control period (ms).
    #[arg(long, default_value_t = OverlapParams::default().period_ms)]
    period: f64,
    /// Overlapped mode: decisions whose ratios give the trend.
    #[arg(long, default_value_t = OverlapParams::default().trend_window)]
    trend_window: usize,
    /// Overlapped mode: spare ticks before an answer is due.
    #[arg(long, default_value_t = OverlapParams::default().margin)]
    margin: usize,
    /// Overlapped mode: actions a new chunk blends in over.
    #[arg(long, default_value_t = OverlapParams::default().blend)]
    blend: usize,
    /// Overlapped mode: how the new chunk's weight rises over the blend, `linear` or `smooth`
    /// (smootherstep).
    #[arg(long, default_value = "linear")]
    blend_shape: BlendShape,
    /// tempowam-overlap: hold after a replan instead of running the discarded actions meanwhile
    /// (what tempowam-overlap-hold always does).
    #[arg(long)]
    no_bridge: bool,
    /// Write the table here as well (markdown).
    #[arg(long)]
    markdown: Option<std::path::PathBuf>,
    #[command(flatten)]
    threads: Threads,
    #[command(flatten)]
    json: Json,
}

impl OverlapBench {
    /// Runs the benchmark and prints its table.
    pub fn run(self) -> anyhow::Result<()> {
        let or = |v: Vec<SettingName>| {
            if v.is_empty() { vec![SettingName::Clean, SettingName::Randomized] } else { v }
        };
        let remote = EvalConfig::default().is_remote(&self.backbone);
        let runtime: Option<Runtime> = self.runtime.map(Into::into);
        let setup = OverlapSetup {
            backbone: self.backbone,
            runtime,
            tasks: self.tasks.tasks,
            settings: or(self.settings),
            seed: self.seed,
            episodes: self.episodes,
            latencies_ms: match (self.latencies.is_empty(), remote) {
                // A remote backbone's latency is its own, measured.
                (true, true) => vec![0.0],
                (true, false) => vec![0.0, 50.0, 200.0],
                (false, _) => self.latencies,
            },
            schemes: self.schemes,
            overlap: OverlapParams {
                period_ms: self.period,
                trend_window: self.trend_window,
                margin: self.margin,
                blend: self.blend,
                blend_shape: self.blend_shape,
                bridge: !self.no_bridge,
                ..OverlapParams::overlapped()
            },
            lerobot: LeRobotParams { period_ms: self.period, ..LeRobotParams::default() },
            threads: self.threads.get(),
        };
        let b = tempowam::bench_overlap::run(&setup, crate::cmd::tty(), self.json.json.as_deref())
            .context("tempo bench overlap failed")?;
        let last = setup.seed + setup.episodes as u64 - 1;
        println!(
            "tempo bench overlap: backbone {} on {}, {} tasks x {} settings x {} episodes (seeds {}..={last}), control period {} ms, {:.0} s on {} threads ({})\n",
            b.setup.backbone,
            b.runtime,
            b.setup.tasks.len(),
            b.setup.settings.len(),
            b.setup.episodes,
            b.setup.seed,
            setup.overlap.period_ms,
            b.wall_seconds,
            setup.threads,
            b.machine.summary()
        );
        let md = b.to_markdown();
        println!("{md}");
        if let Some(p) = &self.markdown {
            tempo_core::write_atomic(p, md.as_bytes())?;
        }
        Ok(())
    }
}
