//! `tempo bench remote`: the round trip of one call to a model served over the openpi websocket
//! protocol on loopback (`tempo serve` in this process) against the same model called in-process,
//! and the share of the in-process call that encoding and decoding the messages take.
//!
//! The in-process call, the remote call and the four codec steps (client request encode, server
//! request decode, server response encode, client response decode) are measured call by call,
//! interleaved, in rounds, so drift of the machine's speed touches them alike; the JSON keeps each
//! round's medians beside the totals, with the CPU it ran on.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;
use tempo_adapters::remote::{
    ModelFactory, ObservationKeys, PolicyServer, RemoteConfig, RemoteWam, RequestEncoder, ServerConfig,
    ServerTiming, decode_request, decode_response, encode_response,
};
use tempo_backends::{ModelCard, Runtime, RuntimeOptions};
use tempo_core::quantile::nearest_rank;
use tempo_core::{Error, InferRequest, Observation, Result, ResultExt, TaskInfo, WorldActionModel};

use crate::machine::Machine;
use crate::output::{Table, write_json};

/// Median and tail of one measured quantity, in ms.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Latency {
    /// Median.
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
}

impl Latency {
    fn of(times: &[f64]) -> Latency {
        let mut t = times.to_vec();
        t.sort_by(f64::total_cmp);
        Latency { p50_ms: nearest_rank(&t, 0.5), p99_ms: nearest_rank(&t, 0.99) }
    }
}

/// One round's medians, to show the spread between rounds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Round {
    /// In-process call.
    pub in_process_p50_ms: f64,
    /// Remote round trip.
    pub remote_p50_ms: f64,
    /// The four codec steps together.
    pub codec_p50_ms: f64,
}

/// The benchmark's result.
#[derive(Debug, Clone, Serialize)]
pub struct RemoteBench {
    /// The model folder.
    pub model: PathBuf,
    /// Its name.
    pub name: String,
    /// Runtime (one intra-op thread on both sides).
    pub runtime: String,
    /// The machine: CPU, caches, the instruction sets detected, load before and after.
    pub machine: Machine,
    /// Timed calls of each kind.
    pub calls: usize,
    /// Rounds they were spread over.
    pub rounds: usize,
    /// The model called in-process.
    pub in_process: Latency,
    /// The same call over loopback: request out, inference, response back.
    pub remote: Latency,
    /// Encoding the request (client).
    pub encode_request: Latency,
    /// Decoding the request (server).
    pub decode_request: Latency,
    /// Encoding the response (server).
    pub encode_response: Latency,
    /// Decoding the response (client).
    pub decode_response: Latency,
    /// The four codec steps of one call together.
    pub codec: Latency,
    /// `codec.p50_ms / in_process.p50_ms` (the target is below 0.05).
    pub codec_share: f64,
    /// `remote.p50_ms / in_process.p50_ms`.
    pub remote_ratio: f64,
    /// Bytes of one request and of one response.
    pub bytes: (usize, usize),
    /// Each round's medians.
    pub per_round: Vec<Round>,
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Measures `calls` calls of each kind (after 10 warm-up calls) in `rounds` interleaved rounds.
pub fn run(
    model: &Path,
    runtime: Runtime,
    calls: usize,
    rounds: usize,
    json: Option<&Path>,
) -> Result<RemoteBench> {
    if calls < 10 || rounds == 0 || rounds > calls {
        return Err(Error::config(
            "calls",
            format!("= {calls} in {rounds} rounds: need calls >= 10 and 1 <= rounds <= calls"),
        ));
    }
    runtime.ensure_compiled_in()?;
    let machine = Machine::read();
    let card = ModelCard::load(model)
        .context_with(|| format!("tempo bench remote: no model in {}", model.display()))?;
    let opts = RuntimeOptions { threads: 1 };
    let instruction = card.instructions[0].clone();
    // A typical state: the training data's mean.
    let obs = Observation::new(card.normalization.state.mean.clone(), "bench", instruction.clone());
    let task = TaskInfo::new("bench", instruction.clone(), "clean", 100.0);
    let mut local = tempo_adapters::zoo::open(card.clone(), runtime, opts)?;

    let served = card.clone();
    let factory: ModelFactory = Arc::new(move || tempo_adapters::zoo::open(served.clone(), runtime, opts));
    let server = PolicyServer::bind("127.0.0.1:0", factory, ServerConfig::new(vec![task.clone()]))?
        .with_log(|_| {})
        .spawn()?;
    let mut remote = RemoteWam::connect(&RemoteConfig::new(server.url()))?;
    let spec = local.spec().clone();
    let encoder = RequestEncoder {
        keys: ObservationKeys::default(),
        layout: Default::default(),
        dtype: Default::default(),
        features: false,
        prefix: false,
        action_dim: 0,
    };

    let mut times: [Vec<f64>; 7] = Default::default();
    let mut per_round = Vec::with_capacity(rounds);
    let mut bytes = (0, 0);
    for seed in 0..10 {
        let req = InferRequest::new(&obs, &task, seed);
        local.infer(&req)?;
        remote.infer(&req)?;
    }
    let mut seed = 100;
    for round in 0..rounds {
        let n = calls / rounds + usize::from(round < calls % rounds);
        let mut this: [Vec<f64>; 3] = Default::default();
        for _ in 0..n {
            seed += 1;
            let req = InferRequest::new(&obs, &task, seed);
            let t = Instant::now();
            let out = local.infer(&req)?;
            let in_process = ms_since(t);
            let t = Instant::now();
            remote.infer(&req)?;
            let round_trip = ms_since(t);

            let t = Instant::now();
            let request = encoder.encode(&req, false);
            let enc_req = ms_since(t);
            let t = Instant::now();
            decode_request(&request, &encoder.keys).map_err(|e| Error::remote(server.url(), e))?;
            let dec_req = ms_since(t);
            let t = Instant::now();
            let response = encode_response(
                &out,
                false,
                false,
                ServerTiming { infer_ms: in_process, prev_total_ms: None },
            );
            let enc_resp = ms_since(t);
            let t = Instant::now();
            decode_response(&response, "actions", &spec)
                .map_err(|e| Error::remote(server.url(), e.reason))?;
            let dec_resp = ms_since(t);
            bytes = (request.len(), response.len());

            let codec = enc_req + dec_req + enc_resp + dec_resp;
            for (v, x) in
                times.iter_mut().zip([in_process, round_trip, enc_req, dec_req, enc_resp, dec_resp, codec])
            {
                v.push(x);
            }
            for (v, x) in this.iter_mut().zip([in_process, round_trip, codec]) {
                v.push(x);
            }
        }
        let [a, b, c] = this.map(|t| Latency::of(&t).p50_ms);
        per_round.push(Round { in_process_p50_ms: a, remote_p50_ms: b, codec_p50_ms: c });
    }
    drop(remote);
    server.stop()?;
    let [in_process, remote, encode_request, decode_request, encode_response, decode_response, codec] =
        times.map(|t| Latency::of(&t));
    let bench = RemoteBench {
        model: model.to_path_buf(),
        name: card.name.clone(),
        runtime: runtime.to_string(),
        machine: machine.finish(),
        calls,
        rounds,
        codec_share: codec.p50_ms / in_process.p50_ms,
        remote_ratio: remote.p50_ms / in_process.p50_ms,
        in_process,
        remote,
        encode_request,
        decode_request,
        encode_response,
        decode_response,
        codec,
        bytes,
        per_round,
    };
    if let Some(path) = json {
        write_json(path, &bench)?;
        tempo_core::write_atomic(&path.with_extension("md"), bench.to_markdown().as_bytes())?;
    }
    Ok(bench)
}

impl RemoteBench {
    /// The table of the command's output.
    pub fn to_markdown(&self) -> String {
        let mut t = Table::left_right(&["call"], &["p50 (ms)", "p99 (ms)", "p50 / in-process"]);
        let rows = [
            ("in-process", self.in_process),
            ("remote (loopback round trip)", self.remote),
            ("encode request (client)", self.encode_request),
            ("decode request (server)", self.decode_request),
            ("encode response (server)", self.encode_response),
            ("decode response (client)", self.decode_response),
            ("encode + decode, all four", self.codec),
        ];
        for (name, l) in rows {
            t.row([
                name.to_string(),
                format!("{:.3}", l.p50_ms),
                format!("{:.3}", l.p99_ms),
                format!("{:.3}", l.p50_ms / self.in_process.p50_ms),
            ]);
        }
        let spread = |f: fn(&Round) -> f64| {
            let v: Vec<f64> = self.per_round.iter().map(f).collect();
            (v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(0.0, f64::max))
        };
        let (lo, hi) = spread(|r| r.remote_p50_ms / r.in_process_p50_ms);
        format!(
            "{}\nrequest {} B, response {} B; remote / in-process per round {lo:.3}..{hi:.3}; {}\n",
            t.finish(),
            self.bytes.0,
            self.bytes.1,
            self.machine.summary()
        )
    }
}
