//! `tempo bench monitor`: per-decision latency (p50 / p99, batch 1, one thread) of the trained RPM on
//! every runtime compiled in, at every precision its card has a step graph for (fp32 also with own
//! encoding), as a share of one FastWAM-style call on the same runtime, and against the machine's
//! physical floor: the time one core takes to read the monitor's fp32 weight bytes once (a batch-1
//! decision streams every weight). The cells are timed in interleaved rounds, each followed by a
//! round of the floor, so that a drift of the machine's speed falls on every cell alike.

use std::path::Path;
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tempo_adapters::monitor::RpmMonitor;
use tempo_backends::{FeatureSource, MonitorCard, Precision, Runtime, RuntimeOptions};
use tempo_core::quantile::nearest_rank;
use tempo_core::{InferRequest, MonitorQuery, Observation, ProgressMonitor, TaskInfo, write_atomic};

use crate::floor::Streams;
use crate::machine::Machine;
use crate::output::{Table, write_json};

/// One (runtime, precision, feature source) cell.
#[derive(Debug, Clone, Serialize)]
pub struct MonitorRow {
    /// Runtime.
    pub runtime: String,
    /// Precision of the step graph (`fp32`, `bf16`, `int8`).
    pub precision: String,
    /// `shared` or `own`.
    pub source: String,
    /// Median per-decision latency (ms).
    pub p50_ms: f64,
    /// 99th percentile (ms).
    pub p99_ms: f64,
    /// p50 over one FastWAM-style call's p50 on the same runtime, or on the fastest one for a
    /// runtime that runs no model (`fused`) (%).
    pub pct_of_wam_call: f64,
    /// p50 over the one-read floor (median round).
    pub p50_over_floor: f64,
    /// p99 over the one-read floor.
    pub p99_over_floor: f64,
    /// p50 over the floor with the recurrent weights' re-reads.
    pub p50_over_reread_floor: f64,
    /// Median latency with a one-action slice (ms): the decision without the action encoder's
    /// recurrence, which runs `n_t` sequential GRU steps over the same weights.
    pub p50_n1_ms: f64,
    /// `(p50 - p50_n1) / (n_p - 1)`: the cost of one more action-encoder step (ms).
    pub act_step_ms: f64,
}

/// The benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct MonitorBench {
    /// The command line that made it.
    pub command: String,
    /// Monitor name.
    pub monitor: String,
    /// Its parameters.
    pub parameters: usize,
    /// Decisions timed per cell and slice length.
    pub decisions: usize,
    /// Rounds: each times a share of every cell's decisions in turn, with a floor round after each.
    pub rounds: usize,
    /// The machine: CPU, caches, the instruction sets detected, load before and after.
    pub machine: Machine,
    /// The floor of one decision here, measured between the decisions.
    pub floor: Floor,
    /// FastWAM-style call p50 per runtime (ms).
    pub wam_call_ms: Vec<(String, f64)>,
    /// Rows.
    pub rows: Vec<MonitorRow>,
}

/// p50 and p99 (nearest rank) of `t`.
fn quantiles(mut t: Vec<f64>) -> (f64, f64) {
    t.sort_by(f64::total_cmp);
    (nearest_rank(&t, 0.5), nearest_rank(&t, 0.99))
}

/// The floor of one decision on this machine: a buffer the size of the monitor's weights read once,
/// and with the action encoder's recurrent weights read again by each of the slice's further
/// actions ([`crate::floor::Streams`], measured in rounds between the decisions).
#[derive(Debug, Clone, Serialize)]
pub struct Floor {
    /// Bytes of the monitor's fp32 weights (what one decision reads at least once).
    pub weight_bytes: usize,
    /// Bytes of the action encoder's recurrent weights (read again by each further action).
    pub recurrent_bytes: usize,
    /// Rounds it was measured in, between the decisions.
    pub rounds: usize,
    /// One read of the weights: the median round (ms).
    pub one_read_ms: f64,
    /// One read: the best round (ms).
    pub one_read_best_ms: f64,
    /// One read plus `n_t - 1` reads of the recurrent weights: the median round (ms).
    pub rereads_ms: f64,
    /// The same, best round (ms).
    pub rereads_best_ms: f64,
    /// The bandwidth of the one read, median round (GB/s).
    pub gb_per_s: f64,
}

impl Floor {
    fn of(s: &Streams, n_t: usize) -> Floor {
        let (one_read_ms, one_read_best_ms) = s.floor(&[1.0, 0.0]);
        let (rereads_ms, rereads_best_ms) = s.floor(&[1.0, (n_t.max(1) - 1) as f64]);
        Floor {
            weight_bytes: s.bytes(0),
            recurrent_bytes: s.bytes(1),
            rounds: s.rounds(),
            one_read_ms,
            one_read_best_ms,
            rereads_ms,
            rereads_best_ms,
            gb_per_s: s.bytes(0) as f64 / (one_read_ms * 1e-3) / 1e9,
        }
    }
}

/// The weights the action encoder's recurrence reads on every action: its hidden-to-hidden matrix
/// (`gates x d x d`) and bias.
fn recurrent_weights(cfg: &tempo_backends::rpm::RpmConfig) -> usize {
    3 * cfg.d * (cfg.d + 1)
}

/// One cell while it is timed: its monitor and the latencies of its decisions so far.
struct Cell {
    runtime: Runtime,
    precision: Precision,
    source: FeatureSource,
    monitor: RpmMonitor,
    at_n_p: Vec<f64>,
    at_one: Vec<f64>,
}

/// Rounds of [`run`] by default: each times a tenth of every cell's decisions, the cells one after
/// another.
pub const ROUNDS: usize = 10;

/// Runs the benchmark for the monitor at `dir` beside the model at `wam`: `decisions` per cell and
/// slice length, spread over `rounds` rounds that visit every cell in turn. With `json`, writes
/// it there and its markdown beside it (`.md`).
pub fn run(
    dir: &Path,
    wam: &Path,
    decisions: usize,
    rounds: usize,
    json: Option<&Path>,
) -> anyhow::Result<MonitorBench> {
    anyhow::ensure!(rounds >= 1, "--rounds must be at least 1");
    anyhow::ensure!(
        decisions >= 10 * rounds,
        "--decisions must be at least 10 per round ({} for {rounds} rounds)",
        10 * rounds
    );
    let machine = Machine::read();
    let card = MonitorCard::load(dir)?;
    let cfg = card.config;
    let opts = RuntimeOptions { threads: 1 };
    let mut streams = Streams::new(&[card.parameters, recurrent_weights(&cfg)]);
    streams.round(100);
    let instruction = card.instructions[0].clone();
    let task = TaskInfo::new("bench", instruction.clone(), "clean", 100.0);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut cells, mut wam_calls) = (Vec::new(), Vec::new());
    let mean = tempo_backends::ModelCard::load(wam)?.normalization.state.mean;
    let obs = Observation::new(mean, "bench", instruction.clone());
    for runtime in
        Runtime::compiled().into_iter().filter(|r| *r != Runtime::Burn(tempo_backends::BurnDevice::Wgpu))
    {
        let precisions: Vec<Precision> = Precision::ALL
            .into_iter()
            .filter(|&p| card.clone().with_precision(p).weights(runtime).is_ok())
            .collect();
        if precisions.is_empty() {
            continue; // no exported step graph for this runtime
        }
        // `fused` runs no model: its cells have no WAM call (and no own encoding) of their own.
        if runtime.runs_models() {
            let mut model = tempo_adapters::zoo::load(wam, runtime, opts)?;
            let mut t = Vec::new();
            for seed in 0..60 {
                let s = Instant::now();
                model.infer(&InferRequest::new(&obs, &task, seed))?;
                if seed >= 10 {
                    t.push(s.elapsed().as_secs_f64() * 1e3);
                }
            }
            wam_calls.push((runtime.to_string(), quantiles(t).0));
        }
        for precision in precisions {
            let sources: &[FeatureSource] = match precision {
                Precision::Fp32 if runtime.runs_models() => &[FeatureSource::Shared, FeatureSource::Own],
                _ => &[FeatureSource::Shared],
            };
            for &source in sources {
                let monitor = RpmMonitor::open_at(dir, runtime, opts, Some(source), Some(precision))?;
                cells.push(Cell {
                    runtime,
                    precision,
                    source,
                    monitor,
                    at_n_p: Vec::new(),
                    at_one: Vec::new(),
                });
            }
        }
    }
    let features: Vec<f32> = (0..cfg.feature_dim).map(|_| rng.random::<f32>()).collect();
    let slice: Vec<f32> = (0..card.n_p * cfg.action_dim).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
    let per_round = decisions / rounds;
    for _ in 0..rounds {
        for cell in &mut cells {
            for n_t in [card.n_p, 1] {
                // Episodes of 10 decisions on slices of n_t actions; the first 10 decisions warm up.
                let mut v_prev = None;
                for i in 0..per_round + 10 {
                    if i % 10 == 0 {
                        cell.monitor.reset();
                        v_prev = None;
                    }
                    let q = MonitorQuery::new(
                        &obs,
                        &task,
                        &slice[..n_t * cfg.action_dim],
                        cfg.action_dim,
                        n_t,
                        v_prev,
                        i % 10,
                        10 * (i % 10),
                    )
                    .with_features(Some(&features));
                    let s = Instant::now();
                    v_prev = Some(cell.monitor.estimate(&q)?);
                    if i >= 10 {
                        let ms = s.elapsed().as_secs_f64() * 1e3;
                        if n_t == 1 { cell.at_one.push(ms) } else { cell.at_n_p.push(ms) }
                    }
                }
                streams.round(50);
            }
        }
    }
    let floor = Floor::of(&streams, card.n_p);
    // A runtime that runs no model (`fused`) is set against the fastest WAM call measured.
    let fastest = wam_calls.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
    let wam_ms = |r: Runtime| wam_calls.iter().find(|(n, _)| *n == r.name()).map_or(fastest, |c| c.1);
    let rows = cells
        .into_iter()
        .map(|c| {
            let ((p50, p99), (p50_n1, _)) = (quantiles(c.at_n_p), quantiles(c.at_one));
            MonitorRow {
                runtime: c.runtime.to_string(),
                precision: c.precision.to_string(),
                source: format!("{:?}", c.source).to_lowercase(),
                p50_ms: p50,
                p99_ms: p99,
                pct_of_wam_call: 100.0 * p50 / wam_ms(c.runtime),
                p50_over_floor: p50 / floor.one_read_ms,
                p99_over_floor: p99 / floor.one_read_ms,
                p50_over_reread_floor: p50 / floor.rereads_ms,
                p50_n1_ms: p50_n1,
                act_step_ms: (p50 - p50_n1) / (card.n_p.max(2) - 1) as f64,
            }
        })
        .collect();
    let bench = MonitorBench {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        monitor: card.name.clone(),
        parameters: card.parameters,
        decisions,
        rounds,
        machine: machine.finish(),
        floor,
        wam_call_ms: wam_calls,
        rows,
    };
    if let Some(path) = json {
        write_json(path, &bench)?;
        write_atomic(&path.with_extension("md"), bench.to_markdown().as_bytes())?;
    }
    Ok(bench)
}

impl MonitorBench {
    /// A markdown table.
    pub fn to_markdown(&self) -> String {
        let mut t = Table::left_right(
            &["runtime", "precision", "features"],
            &[
                "p50 (ms)",
                "p99 (ms)",
                "% of a WAM call",
                "p50 / floor",
                "p99 / floor",
                "p50 / floor with re-reads",
                "p50 at n_t = 1 (ms)",
                "per extra action (ms)",
            ],
        );
        for r in &self.rows {
            t.row([
                r.runtime.clone(),
                r.precision.clone(),
                r.source.clone(),
                format!("{:.3}", r.p50_ms),
                format!("{:.3}", r.p99_ms),
                format!("{:.2}", r.pct_of_wam_call),
                format!("{:.2}", r.p50_over_floor),
                format!("{:.2}", r.p99_over_floor),
                format!("{:.2}", r.p50_over_reread_floor),
                format!("{:.3}", r.p50_n1_ms),
                format!("{:.4}", r.act_step_ms),
            ]);
        }
        let f = &self.floor;
        format!(
            "`{}`\n\nmonitor {} ({} parameters), {} decisions per cell and slice length over {} interleaved rounds, n_t = n_p; {}\n\nfloor of one decision (fp32 weights), measured in {} rounds between the decisions: one read of the {:.1} MB of weights {:.3} ms (best round {:.3}; {:.1} GB/s), with the {:.1} MB of recurrent weights read again by each further action {:.3} ms (best {:.3})\n\n{}",
            self.command,
            self.monitor,
            self.parameters,
            self.decisions,
            self.rounds,
            self.machine.summary(),
            f.rounds,
            f.weight_bytes as f64 / 1e6,
            f.one_read_ms,
            f.one_read_best_ms,
            f.gb_per_s,
            f.recurrent_bytes as f64 / 1e6,
            f.rereads_ms,
            f.rereads_best_ms,
            t.finish()
        )
    }
}
