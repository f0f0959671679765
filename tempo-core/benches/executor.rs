//! Executor overhead per environment step and the cost of one TempoWAM decision.
//!
//! `cargo bench -p tempo-core` prints a table and writes `target/bench/tempo-core.json`
//! (or the path in `TEMPO_BENCH_OUT`). Every number is the median of 7 repeats, measured side by
//! side in one run, so the ratios hold even on a loaded machine.

use std::hint::black_box;
use std::time::Instant;

use tempo_core::{
    ActionChunk, ChunkOutput, ConstantMonitor, DecisionContext, EnvSpec, Environment, ExecutionScheme,
    Executor, FixedScheme, InferRequest, KappaTable, ModelSpec, Observation, Result, SharedDeltaBook, Stage,
    StepOutcome, TaskInfo, TempoConfig, WorldActionModel,
};

const H: usize = 32;
const DIM: usize = 7;
const EPISODE: usize = 3200;

/// Returns the same prebuilt chunk (one clone per call).
struct NoopModel {
    spec: ModelSpec,
    out: ChunkOutput,
}

impl WorldActionModel for NoopModel {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }
    fn infer(&mut self, _req: &InferRequest<'_>) -> Result<ChunkOutput> {
        Ok(self.out.clone())
    }
}

/// Never ends by itself; the executor's step limit ends the episode.
struct NoopEnv {
    spec: EnvSpec,
    obs: Observation,
    steps: usize,
}

impl Environment for NoopEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, _seed: u64) -> Result<()> {
        self.steps = 0;
        Ok(())
    }
    fn observation(&self) -> &Observation {
        &self.obs
    }
    fn step(&mut self, action: &[f32]) -> Result<StepOutcome> {
        self.steps += 1;
        black_box(action);
        Ok(StepOutcome { reward: 0.0, done: false, success: false, stage: Stage::easy("noop") })
    }
}

fn parts() -> (NoopModel, NoopEnv) {
    let task = TaskInfo::new("noop", "do nothing", "clean", EPISODE as f32);
    let chunk = ActionChunk::new(vec![0.01; H * DIM], H, DIM).expect("valid chunk");
    let model = NoopModel { spec: ModelSpec::new("noop", DIM, H, 24), out: ChunkOutput::new(chunk) };
    let env = NoopEnv {
        spec: EnvSpec::new(task, 4, DIM, EPISODE),
        obs: Observation::new(vec![0.0; 4], "noop", "do nothing"),
        steps: 0,
    };
    (model, env)
}

/// Median nanoseconds per unit over 7 repeats of `f`, which returns the units it did.
fn median_ns(mut f: impl FnMut() -> usize) -> f64 {
    let mut v: Vec<f64> = (0..7)
        .map(|_| {
            let t = Instant::now();
            let n = f();
            t.elapsed().as_nanos() as f64 / n as f64
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[3]
}

fn main() {
    let (model, mut env) = parts();
    let chunk = model.out.actions.clone();

    // Baseline: the environment stepped directly over the same chunk, no executor.
    let raw = median_ns(|| {
        let mut n = 0;
        for _ in 0..50 {
            env.reset(0).expect("reset");
            for i in 0..EPISODE {
                black_box(env.step(chunk.action(i % H)).expect("step"));
                n += 1;
            }
        }
        n
    });

    let per_step = |scheme_k: usize| {
        let (model, mut env) = parts();
        let mut exec = Executor::builder(model).scheme(FixedScheme::new(scheme_k)).build().expect("builds");
        let mut report = tempo_core::EpisodeReport::default();
        median_ns(|| {
            let mut n = 0;
            for seed in 0..50 {
                exec.run_episode_into(&mut env, seed, &mut report).expect("episode");
                n += report.steps;
            }
            n
        })
    };
    let fixed_32 = per_step(32);
    let fixed_10 = per_step(10);

    // TempoWAM with a constant monitor, whole episodes: 10 steps + one decision per chunk.
    let tempo_episode = {
        let (model, mut env) = parts();
        let scheme = TempoConfig::default()
            .build(ConstantMonitor(0.5), KappaTable::default(), SharedDeltaBook::in_memory())
            .expect("valid");
        let mut exec = Executor::builder(model).scheme(scheme).build().expect("builds");
        let mut report = tempo_core::EpisodeReport::default();
        median_ns(|| {
            let mut n = 0;
            for seed in 0..50 {
                exec.run_episode_into(&mut env, seed, &mut report).expect("episode");
                n += report.steps;
            }
            n
        })
    };

    // One decision alone: the scheme's decide() on a prepared context.
    let decision = {
        let mut scheme = TempoConfig::default()
            .build(ConstantMonitor(0.5), KappaTable::default(), SharedDeltaBook::in_memory())
            .expect("valid");
        let task = TaskInfo::new("noop", "do nothing", "clean", EPISODE as f32);
        let obs = Observation::new(vec![0.0; 4], "noop", "do nothing");
        let out = ChunkOutput::new(chunk.clone());
        scheme.on_episode_start(&task).expect("start");
        median_ns(|| {
            for t in 0..200_000 {
                let cx =
                    DecisionContext::new(&obs, &task, &out, out.actions.steps(10, H), 10, 10 + t % 1000, t);
                black_box(scheme.decide(&cx).expect("decide"));
            }
            200_000
        })
    };

    let rows = [
        ("env.step alone (baseline)", raw),
        ("executor, fixed-32, per step", fixed_32),
        ("executor, fixed-10, per step", fixed_10),
        ("executor, tempowam (constant monitor), per step", tempo_episode),
        ("one tempowam decision (constant monitor)", decision),
    ];
    println!("{:<52} {:>10}", "measure", "ns");
    for (name, ns) in rows {
        println!("{name:<52} {ns:>10.1}");
    }
    let overhead_32 = fixed_32 - raw;
    let overhead_10 = fixed_10 - raw;
    println!(
        "executor overhead per step: fixed-32 {overhead_32:.1} ns, fixed-10 {overhead_10:.1} ns (target < 1000 ns)"
    );
    println!("ratio executor(fixed-32) / env.step alone: {:.2}", fixed_32 / raw);

    let json = serde_json::json!({
        "bench": "tempo-core executor",
        "unit": "ns (median of 7 repeats)",
        "chunk": {"horizon": H, "action_dim": DIM},
        "episode_steps": EPISODE,
        "env_step_alone_ns": raw,
        "executor_fixed32_per_step_ns": fixed_32,
        "executor_fixed10_per_step_ns": fixed_10,
        "executor_tempo_constant_monitor_per_step_ns": tempo_episode,
        "tempo_decision_ns": decision,
        "executor_overhead_fixed32_ns": overhead_32,
        "executor_overhead_fixed10_ns": overhead_10,
        "ratio_fixed32_over_env": fixed_32 / raw,
    });
    let path = std::env::var("TEMPO_BENCH_OUT").unwrap_or_else(|_| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root");
        root.join("target/bench/tempo-core.json").display().to_string()
    });
    let path = std::path::PathBuf::from(path);
    tempo_core::write_atomic(&path, serde_json::to_string_pretty(&json).expect("json").as_bytes())
        .expect("write");
    println!("wrote {}", path.display());
}
