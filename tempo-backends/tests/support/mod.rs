//! What the monitor's conformance tests share: the committed fixtures (`tests/fixtures/rpm`,
//! `rpm-lstm`: a card, its graphs and `io.json`, PyTorch's decision sequences and their `v_t`) and
//! the replay of one fixture's episodes through a step graph, one decision per call, carrying only
//! the state the graph returns.

#![allow(dead_code)]

use std::path::PathBuf;

use serde::Deserialize;
use tempo_backends::{MonitorCard, Runtime, RuntimeOptions, StepInput, open_monitor_step};

#[derive(Deserialize)]
pub struct Decision {
    pub features: Vec<f32>,
    pub slice: Vec<f32>,
    pub n_t: usize,
    pub t: usize,
}

#[derive(Deserialize)]
pub struct Episode {
    pub task: usize,
    pub decisions: Vec<Decision>,
    pub v: Vec<f32>,
}

/// A fixture's `io.json`.
#[derive(Deserialize)]
pub struct Io {
    pub episodes: Vec<Episode>,
}

pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// The fixture `name`'s `io.json`.
pub fn io(name: &str) -> Io {
    serde_json::from_str(&std::fs::read_to_string(fixture(name).join("io.json")).unwrap()).unwrap()
}

/// Replays `io` through `card`'s step graph on `runtime` and asserts every `v` within `tolerance`
/// of PyTorch's (`label` names the case in a failure); returns the largest difference.
pub fn replay(card: &MonitorCard, runtime: Runtime, io: &Io, tolerance: f32, label: &str) -> f32 {
    let cfg = card.config;
    let mut step = open_monitor_step(card, runtime, RuntimeOptions::default())
        .unwrap_or_else(|e| panic!("{label} on {runtime}: {e}"));
    let mut worst = 0.0f32;
    for (e, ep) in io.episodes.iter().enumerate() {
        let (mut state, mut v_prev) = (vec![0.0; card.state_dim()], 0.0);
        for (i, d) in ep.decisions.iter().enumerate() {
            let inputs = StepInput {
                features: d.features.clone(),
                slice: d.slice.clone(),
                n_t: d.n_t,
                v_prev: (i > 0).then_some(v_prev),
                t: d.t,
                task: ep.task,
                state: state.clone(),
            }
            .tensors(&cfg);
            let out = step.run(&inputs).unwrap_or_else(|e| panic!("{label} on {runtime}: {e}"));
            let (v, diff) = (out[0].data[0], (out[0].data[0] - ep.v[i]).abs());
            assert!(
                diff <= tolerance,
                "{label} on {runtime}: episode {e} decision {i}: v = {v}, PyTorch fp32 {} (diff {diff}, tolerance {tolerance})",
                ep.v[i]
            );
            worst = worst.max(diff);
            state.clone_from(&out[1].data);
            v_prev = v;
        }
    }
    worst
}
