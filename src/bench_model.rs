//! `tempo bench model`: per-call latency (p50 / p99) of every zoo model on every runtime compiled
//! in, at batch 1 and at the batch AAC draws (5 samples, FastWAM-style only), one intra-op thread.
//!
//! All (model, runtime, batch) cells are measured in one process, interleaved in rounds, so that
//! drift of the machine's speed over the run touches every cell alike and the ratios between cells
//! are comparable.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use tempo_backends::{BurnDevice, Family, ModelCard, Part, Runtime, RuntimeOptions};
use tempo_core::quantile::nearest_rank;
use tempo_core::{BoxModel, Image, InferRequest, Observation, TaskInfo, write_atomic};

use crate::floor::Streams;
use crate::machine::Machine;
use crate::output::{Table, write_json};
use crate::peak::Peak;

/// The batch sizes measured: one chunk, and AAC's five samples in one batched forward.
pub const BATCHES: [usize; 2] = [1, 5];

/// Every runtime of this build that runs models (all but `fused`, which runs monitors only).
pub fn compiled_runtimes() -> Vec<Runtime> {
    Runtime::compiled().into_iter().filter(|r| r.runs_models()).collect()
}

/// One (model, runtime, batch) cell.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyRow {
    /// Model name (from its card).
    pub model: String,
    /// Family.
    pub family: String,
    /// Runtime.
    pub runtime: String,
    /// Samples per call.
    pub batch: usize,
    /// Timed calls.
    pub calls: usize,
    /// Median latency (ms).
    pub p50_ms: f64,
    /// 99th percentile latency (ms).
    pub p99_ms: f64,
    /// Mean latency (ms).
    pub mean_ms: f64,
    /// p50 over the model's floor on this machine ([`ModelFloor`]).
    pub p50_over_floor: f64,
    /// p50 over the batch's compute floor: `batch x` the model's multiply-adds per call at the
    /// core's peak rate ([`ModelFloor::compute_floor_ms`]).
    pub p50_over_compute_floor: f64,
}

/// The floor of one batch-1 call of a model on this machine: its weights streamed once per pass
/// they take in a call (FastWAM-style: the encoder once and the flow head once per flow step;
/// Motus-style: once), each as a buffer of its size read again and again between the calls
/// ([`crate::floor::Streams`]).
#[derive(Debug, Clone, Serialize)]
pub struct ModelFloor {
    /// Model name.
    pub model: String,
    /// Bytes of its fp32 weights (the safetensors file).
    pub weight_bytes: usize,
    /// Bytes read again by each further flow step (the weights without the encoder's).
    pub per_step_bytes: usize,
    /// Passes over those per call beyond the first (FastWAM-style: flow steps - 1).
    pub extra_steps: usize,
    /// The floor, median round (ms).
    pub floor_ms: f64,
    /// The floor, best round (ms).
    pub best_ms: f64,
    /// Multiply-adds of one batch-1 call ([`tempo_backends::macs_per_call`]).
    pub macs_per_call: u64,
    /// Those at the core's peak multiply-add rate (median round; ms): the least time a batch-1
    /// call can take in arithmetic, as `floor_ms` is in bytes.
    pub compute_floor_ms: f64,
}

/// The benchmark's result.
#[derive(Debug, Clone, Serialize)]
pub struct ModelBench {
    /// Intra-op threads per model.
    pub threads: usize,
    /// Model folders measured.
    pub models: Vec<PathBuf>,
    /// Runtimes measured.
    pub runtimes: Vec<String>,
    /// One row per cell.
    pub rows: Vec<LatencyRow>,
    /// The machine: CPU, caches, the instruction sets detected, load before and after.
    pub machine: Machine,
    /// Each model's floor, measured in rounds between the calls.
    pub floors: Vec<ModelFloor>,
    /// One core's fp32 multiply-adds per second, median round, measured between the calls
    /// ([`crate::peak`]).
    pub peak_macs_per_s: f64,
    /// The best round.
    pub peak_best_macs_per_s: f64,
    /// The instructions the peak was measured with.
    pub peak_isa: String,
}

/// A model's weight buffers: `(all weights, the part each further flow step reads again, steps
/// beyond the first)`, in f32 values.
fn weight_split(card: &ModelCard) -> anyhow::Result<(usize, usize, usize)> {
    let size = |part: Part| -> anyhow::Result<usize> {
        let path = card.weights(part, Runtime::Burn(BurnDevice::Flex))?;
        Ok(std::fs::metadata(&path).with_context(|| format!("cannot read {}", path.display()))?.len()
            as usize
            / 4)
    };
    let all = size(Part::Model)?;
    Ok(match card.family {
        Family::Fastwam => {
            let steps = card.fastwam_arch()?.flow_steps;
            let encoder = if card.encoder.is_some() { size(Part::Encoder)? } else { 0 };
            (all, all.saturating_sub(encoder), steps.saturating_sub(1))
        }
        Family::Motus => (all, 0, 0),
    })
}

struct Cell {
    model: BoxModel,
    card: ModelCard,
    runtime: Runtime,
    batch: usize,
    obs: Observation,
    task: TaskInfo,
    times: Vec<f64>,
}

/// Measures `calls` calls per cell (after 10 warm-up calls), in 10 interleaved rounds.
pub fn run(
    models: &[PathBuf],
    runtimes: &[Runtime],
    calls: usize,
    json: Option<&Path>,
) -> anyhow::Result<ModelBench> {
    anyhow::ensure!(calls >= 10, "--calls must be at least 10");
    anyhow::ensure!(
        !runtimes.is_empty(),
        "no runtime is compiled in: rebuild with `--features ort,tch,burn`"
    );
    let machine = Machine::read();
    let opts = RuntimeOptions { threads: 1 };
    let mut cells = Vec::new();
    let mut streams = Vec::new();
    for dir in models {
        let card = ModelCard::load(dir)?;
        let split = weight_split(&card)?;
        let macs = tempo_backends::macs_per_call(&card)?;
        streams.push((card.name.clone(), split, macs, Streams::new(&[split.0, split.1.max(16)])));
        let instruction = card.instructions[0].clone();
        // A typical state: the training data's mean.
        let mut obs = Observation::new(card.normalization.state.mean.clone(), "bench", instruction.clone());
        // An image model sees a mid-grey frame (the CNN costs the same for any picture).
        obs.image = card.image_side().map(|side| Image {
            width: side,
            height: side,
            channels: 3,
            data: vec![128; side * side * 3],
        });
        let task = TaskInfo::new("bench", instruction, "clean", 100.0);
        for &runtime in runtimes {
            for batch in BATCHES {
                let model = tempo_adapters::zoo::load(dir, runtime, opts)
                    .with_context(|| format!("cannot load {} on {runtime}", dir.display()))?;
                if batch > model.spec().max_samples {
                    continue;
                }
                let (obs, task) = (obs.clone(), task.clone());
                cells.push(Cell {
                    model,
                    card: card.clone(),
                    runtime,
                    batch,
                    obs,
                    task,
                    times: Vec::with_capacity(calls),
                });
            }
        }
    }
    let call = |c: &mut Cell, seed: u64| -> anyhow::Result<f64> {
        let req = InferRequest::new(&c.obs, &c.task, seed).with_samples(c.batch);
        let t = Instant::now();
        c.model.infer(&req)?;
        Ok(t.elapsed().as_secs_f64() * 1e3)
    };
    for c in &mut cells {
        for seed in 0..10 {
            call(c, seed)?;
        }
    }
    let rounds = 10;
    let mut seed = 100;
    let mut peak = Peak::default();
    for round in 0..rounds {
        let n = calls / rounds + usize::from(round < calls % rounds);
        for c in &mut cells {
            for _ in 0..n {
                seed += 1;
                let ms = call(c, seed)?;
                c.times.push(ms);
            }
        }
        for (_, _, _, s) in &mut streams {
            s.round(20);
        }
        peak.round(20);
    }
    let (rate, best_rate) = peak.rate();
    let floors: Vec<ModelFloor> = streams
        .iter()
        .map(|(model, (all, step, extra), macs, s)| {
            let (floor_ms, best_ms) = s.floor(&[1.0, *extra as f64]);
            ModelFloor {
                model: model.clone(),
                weight_bytes: all * 4,
                per_step_bytes: step * 4,
                extra_steps: *extra,
                floor_ms,
                best_ms,
                macs_per_call: *macs,
                compute_floor_ms: *macs as f64 / rate * 1e3,
            }
        })
        .collect();
    let floor_of = |name: &str| floors.iter().find(|f| f.model == name);
    let bytes_floor = |name: &str| floor_of(name).map_or(f64::NAN, |f| f.floor_ms);
    let compute_floor = |name: &str| floor_of(name).map_or(f64::NAN, |f| f.compute_floor_ms);
    let rows = cells
        .into_iter()
        .map(|mut c| {
            c.times.sort_by(f64::total_cmp);
            let p50 = nearest_rank(&c.times, 0.5);
            LatencyRow {
                model: c.card.name.clone(),
                family: c.card.family.to_string(),
                runtime: c.runtime.to_string(),
                batch: c.batch,
                calls: c.times.len(),
                p50_ms: p50,
                p99_ms: nearest_rank(&c.times, 0.99),
                mean_ms: c.times.iter().sum::<f64>() / c.times.len() as f64,
                p50_over_floor: p50 / bytes_floor(&c.card.name),
                p50_over_compute_floor: p50 / (c.batch as f64 * compute_floor(&c.card.name)),
            }
        })
        .collect();
    let bench = ModelBench {
        threads: opts.threads,
        models: models.to_vec(),
        runtimes: runtimes.iter().map(|r| r.to_string()).collect(),
        rows,
        machine: machine.finish(),
        floors,
        peak_macs_per_s: rate,
        peak_best_macs_per_s: best_rate,
        peak_isa: Peak::isa().to_string(),
    };
    if let Some(path) = json {
        write_json(path, &bench)?;
        write_atomic(&path.with_extension("md"), bench.to_markdown().as_bytes())?;
    }
    Ok(bench)
}

impl ModelBench {
    /// A markdown table, one row per cell, with each cell's p50 relative to the fastest runtime's
    /// p50 for the same model and batch.
    pub fn to_markdown(&self) -> String {
        let mut t = Table::left_right(
            &["model", "runtime"],
            &[
                "batch",
                "p50 (ms)",
                "p99 (ms)",
                "mean (ms)",
                "p50 / best p50",
                "p50 / floor",
                "p50 / compute floor",
            ],
        );
        for r in &self.rows {
            let best = self
                .rows
                .iter()
                .filter(|x| x.model == r.model && x.batch == r.batch)
                .map(|x| x.p50_ms)
                .fold(f64::INFINITY, f64::min);
            t.row([
                r.model.clone(),
                r.runtime.clone(),
                r.batch.to_string(),
                format!("{:.3}", r.p50_ms),
                format!("{:.3}", r.p99_ms),
                format!("{:.3}", r.mean_ms),
                format!("{:.2}", r.p50_ms / best),
                format!("{:.1}", r.p50_over_floor),
                format!("{:.2}", r.p50_over_compute_floor),
            ]);
        }
        let mut f = Table::left_right(
            &["model"],
            &[
                "weights (MB)",
                "re-read per flow step (MB)",
                "extra steps",
                "floor (ms)",
                "best round (ms)",
                "multiply-adds (M)",
                "compute floor (ms)",
            ],
        );
        for x in &self.floors {
            f.row([
                x.model.clone(),
                format!("{:.2}", x.weight_bytes as f64 / 1e6),
                format!("{:.2}", x.per_step_bytes as f64 / 1e6),
                x.extra_steps.to_string(),
                format!("{:.4}", x.floor_ms),
                format!("{:.4}", x.best_ms),
                format!("{:.1}", x.macs_per_call as f64 / 1e6),
                format!("{:.4}", x.compute_floor_ms),
            ]);
        }
        format!(
            "{}\nEach model's floor on this machine ({}): its weights streamed once per pass a call takes over them, measured between the calls; its compute floor: its multiply-adds at one core's peak rate, {:.1} G/s ({}, best round {:.1}), measured between the calls too (a batch of B: B times it).\n\n{}",
            t.finish(),
            self.machine.summary(),
            self.peak_macs_per_s / 1e9,
            self.peak_isa,
            self.peak_best_macs_per_s / 1e9,
            f.finish()
        )
    }
}
