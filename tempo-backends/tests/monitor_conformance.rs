//! The monitor's step graph on every runtime compiled in against PyTorch: the committed fixtures
//! (`tests/fixtures/rpm`, GRU core, and `tests/fixtures/rpm-lstm`, made by
//! `python/make_monitor_fixtures.py`) hold decision sequences and the `v_t` PyTorch computed for
//! them autoregressively. Each runtime runs them one decision per call, carrying only the state
//! the graph returns, and must match within 1e-4. That test is compiled only with a runtime
//! feature (`tch`, `ort`, `burn`, `burn-wgpu`, `fused`): a build without one has nothing to compare.

// Without a runtime the comparison tests are not compiled, and the helpers they use go unused.
#![cfg_attr(
    not(any(feature = "tch", feature = "ort", feature = "burn", feature = "fused")),
    allow(dead_code, unused_imports)
)]

mod support;

use support::{fixture, io, replay};
use tempo_backends::{MonitorCard, Runtime};

const TOLERANCE: f32 = 1e-4;

#[cfg(any(feature = "tch", feature = "ort", feature = "burn", feature = "fused"))]
#[test]
fn every_runtime_reproduces_pytorch_decision_by_decision() {
    let runtimes = Runtime::compiled();
    assert!(!runtimes.is_empty(), "built with a runtime feature, yet Runtime::compiled() lists none");
    for name in ["rpm", "rpm-lstm"] {
        let card = MonitorCard::load(fixture(name)).unwrap();
        let io = io(name);
        for &runtime in &runtimes {
            let worst = replay(&card, runtime, &io, TOLERANCE, name);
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
