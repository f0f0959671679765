//! One monitor, another backbone: the RPM trained on FastWAM-style features runs beside the
//! Motus-style backbone without retraining, computing its features itself with the FastWAM-style
//! encoder (own encoding), against the Motus-style model's native Fixed-16 (the paper's table
//! "TempoWAM attached to Motus").
//!
//! `cargo run --release --example cross_backbone -- [EPISODES] [TASK]`
//!
//! Uses the shipped `zoo/motus-s2`, `monitors/rpm-fastwam-s2` and its Motus-side calibration
//! `monitors/rpm-fastwam-s2/calibration-motus.json` on ONNX Runtime (the `ort` feature, on by
//! default); `tempo eval --config configs/eval-full.toml` runs the same comparison on every task.

use tempo_adapters::monitor::RpmMonitor;
use tempo_adapters::suite::{BenchEnv, Setting};
use tempo_backends::{Calibration, FeatureSource, Runtime, RuntimeOptions};
use tempo_core::{Config, EpisodeReport, Executor, FixedScheme, SharedDeltaBook, Summary};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let episodes: u64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(20);
    let task = args.next().unwrap_or_else(|| "pick_place".into());
    let runtime: Runtime = "ort".parse()?;
    let opts = RuntimeOptions::default();
    let mut env = BenchEnv::new(&task, Setting::randomized())?;
    let mut reports: Vec<EpisodeReport> = Vec::new();

    let motus = || tempo_adapters::zoo::load("zoo/motus-s2", runtime, opts);
    let mut fixed = Executor::builder(motus()?).scheme(FixedScheme::new(16)).build()?;
    for seed in 0..episodes {
        reports.push(fixed.run_episode(&mut env, seed)?);
    }

    // The FastWAM-trained monitor, computing FastWAM-style features from each observation.
    let monitor = RpmMonitor::open("monitors/rpm-fastwam-s2", runtime, opts, Some(FeatureSource::Own))?;
    let kappa = Calibration::load("monitors/rpm-fastwam-s2/calibration-motus.json".as_ref(), monitor.card())?
        .kappa_table()?;
    let scheme = Config::default().tempo.build(Box::new(monitor), kappa, SharedDeltaBook::in_memory())?;
    let mut tempo =
        Executor::builder(motus()?).scheme(scheme.with_name("motus + tempowam (own encoding)")).build()?;
    for seed in 0..episodes {
        reports.push(tempo.run_episode(&mut env, seed)?);
    }
    println!("{task}, randomized, {episodes} episodes (seeds 0..{episodes}):\n");
    println!("{}", Summary::from_reports(&reports).to_markdown());
    Ok(())
}
