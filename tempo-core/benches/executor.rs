//! Executor overhead per environment step and the cost of one TempoWAM decision.
//!
//! `cargo bench -p tempo-core` prints a table and writes `target/bench/tempo-core.json` and its
//! `.md` (or the path in `TEMPO_BENCH_OUT`), with the machine it ran on. Every number is the median
//! over 7 rounds that each time every measure in turn, so the ratios hold even on a loaded machine.

use std::hint::black_box;
use std::time::Instant;

use tempo_core::machine::Machine;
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

/// Rounds: each times every measure once, in turn, so that a drift of the machine's speed touches
/// them alike; each figure is the median over the rounds.
const ROUNDS: usize = 7;

/// A measure: the units of work it did (its time is divided by them).
type Measure<'a> = Box<dyn FnMut() -> usize + 'a>;

/// Median nanoseconds per unit of each measure over [`ROUNDS`] interleaved rounds, with the
/// spread (min, max) of the rounds.
fn interleaved(measures: &mut [Measure<'_>]) -> Vec<(f64, f64, f64)> {
    let mut times = vec![Vec::with_capacity(ROUNDS); measures.len()];
    for _ in 0..ROUNDS {
        for (f, t) in measures.iter_mut().zip(&mut times) {
            let start = Instant::now();
            let n = f();
            t.push(start.elapsed().as_nanos() as f64 / n as f64);
        }
    }
    times
        .into_iter()
        .map(|mut v| {
            v.sort_by(f64::total_cmp);
            (v[ROUNDS / 2], v[0], v[ROUNDS - 1])
        })
        .collect()
}

/// 50 whole episodes under `scheme` on the no-op model and environment, per executed step.
fn episodes<S: ExecutionScheme + 'static>(scheme: S) -> Measure<'static> {
    let (model, mut env) = parts();
    let mut exec = Executor::builder(model).scheme(scheme).build().expect("builds");
    let mut report = tempo_core::EpisodeReport::default();
    Box::new(move || {
        let mut n = 0;
        for seed in 0..50 {
            exec.run_episode_into(&mut env, seed, &mut report).expect("episode");
            n += report.steps;
        }
        n
    })
}

fn main() {
    let machine = Machine::read();
    let (model, mut env) = parts();
    let chunk = model.out.actions.clone();
    // One decision alone: the scheme's decide() on a prepared context.
    let mut scheme = TempoConfig::default()
        .build(ConstantMonitor(0.5), KappaTable::default(), SharedDeltaBook::in_memory())
        .expect("valid");
    let task = TaskInfo::new("noop", "do nothing", "clean", EPISODE as f32);
    let obs = Observation::new(vec![0.0; 4], "noop", "do nothing");
    let out = ChunkOutput::new(chunk.clone());
    scheme.on_episode_start(&task).expect("start");
    let mut measures: Vec<Measure<'_>> = vec![
        // Baseline: the environment stepped directly over the same chunk, no executor.
        Box::new(|| {
            let mut n = 0;
            for _ in 0..50 {
                env.reset(0).expect("reset");
                for i in 0..EPISODE {
                    black_box(env.step(chunk.action(i % H)).expect("step"));
                    n += 1;
                }
            }
            n
        }),
        episodes(FixedScheme::new(32)),
        episodes(FixedScheme::new(10)),
        // TempoWAM with a constant monitor, whole episodes: 10 steps + one decision per chunk.
        episodes(
            TempoConfig::default()
                .build(ConstantMonitor(0.5), KappaTable::default(), SharedDeltaBook::in_memory())
                .expect("valid"),
        ),
        Box::new(|| {
            for t in 0..200_000 {
                let cx =
                    DecisionContext::new(&obs, &task, &out, out.actions.steps(10, H), 10, 10 + t % 1000, t);
                black_box(scheme.decide(&cx).expect("decide"));
            }
            200_000
        }),
    ];
    let figures = interleaved(&mut measures);
    drop(measures);
    let [raw, fixed_32, fixed_10, tempo_episode, decision] = [0, 1, 2, 3, 4].map(|i| figures[i].0);

    let names = [
        "env.step alone (baseline)",
        "executor, fixed-32, per step",
        "executor, fixed-10, per step",
        "executor, tempowam (constant monitor), per step",
        "one tempowam decision (constant monitor)",
    ];
    let mut md = format!(
        "`cargo bench -p tempo-core`: median [min, max] over {ROUNDS} interleaved rounds; {}\n\n| measure | ns | rounds min | rounds max |\n|---|---:|---:|---:|\n",
        machine.clone().finish().summary()
    );
    for (name, (ns, lo, hi)) in names.iter().zip(&figures) {
        md.push_str(&format!("| {name} | {ns:.1} | {lo:.1} | {hi:.1} |\n"));
    }
    print!("{md}");
    let overhead_32 = fixed_32 - raw;
    let overhead_10 = fixed_10 - raw;
    println!(
        "executor overhead per step: fixed-32 {overhead_32:.1} ns, fixed-10 {overhead_10:.1} ns (target < 1000 ns)"
    );
    println!("ratio executor(fixed-32) / env.step alone: {:.2}", fixed_32 / raw);
    md.push_str(&format!(
        "\nexecutor overhead per step: fixed-32 {overhead_32:.1} ns, fixed-10 {overhead_10:.1} ns (target < 1000 ns); executor(fixed-32) / env.step alone {:.2}\n",
        fixed_32 / raw
    ));

    let json = serde_json::json!({
        "bench": "tempo-core executor",
        "unit": "ns (median over the interleaved rounds)",
        "rounds": ROUNDS,
        "machine": machine.finish(),
        "spread_ns": names.iter().zip(&figures).map(|(n, (_, lo, hi))| serde_json::json!({"measure": n, "min": lo, "max": hi})).collect::<Vec<_>>(),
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
    tempo_core::write_atomic(&path.with_extension("md"), md.as_bytes()).expect("write");
    println!("wrote {} and its .md", path.display());
}
