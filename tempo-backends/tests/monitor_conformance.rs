//! The monitor's step graph on every runtime compiled in against PyTorch: the committed fixtures
//! (`tests/fixtures/rpm`, GRU core, and `tests/fixtures/rpm-lstm`, made by
//! `python/make_monitor_fixtures.py`) hold decision sequences and the `v_t` PyTorch computed for
//! them autoregressively. Each runtime runs them one decision per call, carrying only the state
//! the graph returns, and must match within 1e-4. That test is compiled only with a runtime
//! feature (`tch`, `ort`, `burn`, `burn-wgpu`): a build without one has nothing to compare.

// Without a runtime the comparison tests are not compiled, and the helpers they use go unused.
#![cfg_attr(not(any(feature = "tch", feature = "ort", feature = "burn")), allow(dead_code, unused_imports))]

use std::path::PathBuf;

use serde::Deserialize;
use tempo_backends::{MonitorCard, Runtime, RuntimeOptions, StepInput, open_monitor_step};

const TOLERANCE: f32 = 1e-4;

#[derive(Deserialize)]
struct Decision {
    features: Vec<f32>,
    slice: Vec<f32>,
    n_t: usize,
    t: usize,
}

#[derive(Deserialize)]
struct Episode {
    task: usize,
    decisions: Vec<Decision>,
    v: Vec<f32>,
}

#[derive(Deserialize)]
struct Io {
    episodes: Vec<Episode>,
}

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

#[cfg(any(feature = "tch", feature = "ort", feature = "burn"))]
#[test]
fn every_runtime_reproduces_pytorch_decision_by_decision() {
    let runtimes = Runtime::compiled();
    assert!(!runtimes.is_empty(), "built with a runtime feature, yet Runtime::compiled() lists none");
    for name in ["rpm", "rpm-lstm"] {
        let card = MonitorCard::load(fixture(name)).unwrap();
        let io: Io =
            serde_json::from_str(&std::fs::read_to_string(fixture(name).join("io.json")).unwrap()).unwrap();
        let cfg = card.config;
        for &runtime in &runtimes {
            let mut step = open_monitor_step(&card, runtime, RuntimeOptions::default())
                .unwrap_or_else(|e| panic!("{name} on {runtime}: {e}"));
            let mut worst = 0.0f32;
            for (e, ep) in io.episodes.iter().enumerate() {
                let mut state = vec![0.0; card.state_dim()];
                let mut v_prev = 0.0;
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
                    let out = step.run(&inputs).unwrap_or_else(|e| panic!("{name} on {runtime}: {e}"));
                    let v = out[0].data[0];
                    let diff = (v - ep.v[i]).abs();
                    assert!(
                        diff <= TOLERANCE,
                        "{name} on {runtime}: episode {e} decision {i}: v = {v}, PyTorch {} (diff {diff})",
                        ep.v[i]
                    );
                    worst = worst.max(diff);
                    state.clone_from(&out[1].data);
                    v_prev = v;
                }
            }
            eprintln!("{name} on {runtime}: max |v - v_torch| = {worst:.2e}");
        }
    }
}

#[test]
fn a_runtime_without_an_exported_graph_says_how_to_export_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    for f in ["monitor.json", "rpm.safetensors"] {
        std::fs::copy(fixture("rpm").join(f), dir.join(f)).unwrap();
    }
    let card = MonitorCard::load(dir).unwrap();
    let err = card.weights(Runtime::Ort).unwrap_err().to_string();
    assert!(err.contains("is missing") && err.contains("python/export_monitor.py"), "{err}");
}
