//! Bring your own WAM: implement `WorldActionModel` in a few lines and run it under fixed-k and
//! TempoWAM on TempoBench's `reach` task.
//!
//! `cargo run --release --example custom_wam -- [EPISODES]`
//!
//! The "model" here plans a straight line at full speed from the observed tool point to the observed
//! goal, for the whole chunk. The monitor is time-based (where the episode would be after the slice,
//! on the demonstrations' clock); a trained RPM replaces it in real use. Swap in your own model and
//! monitor and the rest stays as it is.

use tempo_adapters::suite::{BenchEnv, Setting};
use tempo_core::{
    ActionChunk, ChunkOutput, Config, EpisodeReport, Executor, FixedScheme, InferRequest, KappaTable,
    ModelSpec, Result, SharedDeltaBook, Summary, WorldActionModel, fn_monitor,
};

/// Straight to the goal: state[0..3] is the tool point, state[13..16] the goal.
struct StraightLine(ModelSpec);

impl WorldActionModel for StraightLine {
    fn spec(&self) -> &ModelSpec {
        &self.0
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let s = &req.obs.state;
        let d: Vec<f32> = (0..3).map(|i| s[13 + i] - s[i]).collect();
        let n = d.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-6);
        let step = [d[0] / n, d[1] / n, d[2] / n, 0.0, 1.0]; // unit speed toward the goal, gripper open
        let h = self.0.horizon;
        Ok(ChunkOutput::new(ActionChunk::new(step.repeat(h), h, 5)?))
    }
}

fn main() -> anyhow::Result<()> {
    let episodes: u64 = std::env::args().nth(1).map(|a| a.parse()).transpose()?.unwrap_or(30);
    let mut env = BenchEnv::new("reach", Setting::clean())?;
    let model = || StraightLine(ModelSpec::new("straight-line", 5, 32, 24));
    let mut reports: Vec<EpisodeReport> = Vec::new();

    let mut fixed = Executor::builder(model()).scheme(FixedScheme::new(24)).build()?;
    let monitor = fn_monitor(|q| Ok(((q.u + q.n_t) as f32 / q.task.t_bar).min(1.0)));
    let tempo =
        Config::default().tempo.build(monitor, KappaTable::default(), SharedDeltaBook::in_memory())?;
    let mut adaptive = Executor::builder(model()).scheme(tempo.with_n_p(4)).build()?;

    for seed in 0..episodes {
        reports.push(fixed.run_episode(&mut env, seed)?);
        reports.push(adaptive.run_episode(&mut env, seed)?);
    }
    println!("{}", Summary::from_reports(&reports).to_markdown());
    Ok(())
}
