//! The monitor card's `precision` and the reduced-precision step graphs against PyTorch's fp32
//! outputs: the committed fixtures (`tests/fixtures/rpm`, `rpm-lstm`) carry `rpm_step_int8.onnx`
//! and `rpm_step_bf16.pt` (written by `python/export_monitor.py --variants-only`). Each runtime
//! that runs a precision replays io.json's episodes one decision per call, carrying its own state
//! and estimates, and must stay within that precision's tolerance of PyTorch's fp32 `v`
//! (`python/quantize_monitor.py` checks the same bound at export).

#![cfg_attr(not(any(feature = "tch", feature = "ort", feature = "fused")), allow(dead_code, unused_imports))]

mod support;

use support::{fixture, io, replay};
use tempo_backends::{BurnDevice, MonitorCard, Precision, Runtime};
use tempo_core::Error;

/// Max |v - v_fp32| per decision, by precision and runtime (v in [0, 1]). The fused kernels keep
/// activations and arithmetic in f32 (int8: 16-bit inputs, exact integer sums), so only the weights'
/// rounding is left; ort's int8 also quantises activations to 8 bits and tch's bf16 computes in
/// bfloat16. On an x86 CPU without VNNI, ONNX Runtime's uint8 x int8 kernel adds pairs of products
/// in 16 bits with saturation (`vpmaddubsw`; ONNX Runtime's quantisation guide names it), which
/// the graphs' full-range weights reach: measured 2.45e-2 / 9.6e-3 on the GRU / LSTM fixtures on
/// an AVX2-only EPYC, against 5.3e-4 / 4.6e-4 with AVX-512 VNNI.
fn tolerance(p: Precision, runtime: Runtime) -> f32 {
    match (p, runtime) {
        (Precision::Fp32, _) => 1e-4,
        (Precision::Bf16, Runtime::Fused) => 1e-3,
        (Precision::Int8, Runtime::Fused) => 2e-3,
        (Precision::Int8, Runtime::Ort) if ort_int8_saturates() => 4e-2,
        (Precision::Bf16 | Precision::Int8, _) => 2e-2,
    }
}

/// Whether ONNX Runtime's int8 matrix products saturate on this CPU: x86 without AVX-512 VNNI or
/// AVX-VNNI (ARM's dot-product kernels sum in 32 bits).
fn ort_int8_saturates() -> bool {
    let isa = tempo_core::machine::isa();
    cfg!(target_arch = "x86_64") && !isa.contains(&"avx512vnni") && !isa.contains(&"avxvnni")
}

/// A copy of the GRU fixture's card and weights in a temporary folder, with `edit` applied to
/// its JSON and the files in `files` copied beside it.
fn edited_fixture(files: &[&str], edit: impl FnOnce(&mut serde_json::Value)) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    for f in files {
        std::fs::copy(fixture("rpm").join(f), tmp.path().join(f)).unwrap();
    }
    let text = std::fs::read_to_string(fixture("rpm").join("monitor.json")).unwrap();
    let mut card: serde_json::Value = serde_json::from_str(&text).unwrap();
    edit(&mut card);
    std::fs::write(tmp.path().join("monitor.json"), serde_json::to_string(&card).unwrap()).unwrap();
    tmp
}

#[cfg(any(feature = "tch", feature = "ort", feature = "fused"))]
#[test]
fn reduced_precision_graphs_follow_pytorch_within_their_tolerance() {
    let mut ran = 0;
    for name in ["rpm", "rpm-lstm"] {
        let io = io(name);
        for precision in [Precision::Int8, Precision::Bf16] {
            for runtime in Runtime::compiled().into_iter().filter(|&r| precision.runs_on(r)) {
                let card = MonitorCard::load(fixture(name)).unwrap().with_precision(precision);
                let tol = tolerance(precision, runtime);
                let worst = replay(&card, runtime, &io, tol, &format!("{name} {precision}"));
                eprintln!("{name} {precision} on {runtime}: max |v - v_torch_fp32| = {worst:.2e}");
                ran += 1;
            }
        }
    }
    assert!(ran > 0, "no runtime of this build runs int8 or bf16");
}

#[test]
fn a_card_without_precision_is_fp32_and_an_unknown_one_lists_the_valid_ones() {
    let card = MonitorCard::load(fixture("rpm")).unwrap();
    assert_eq!(card.precision, Precision::Fp32);
    let tmp = edited_fixture(&["rpm.safetensors"], |c| c["precision"] = "fp16".into());
    let e = MonitorCard::load(tmp.path()).unwrap_err();
    let chain = tempo_core::Error::chain(&e);
    assert!(chain.contains("fp16") && chain.contains("fp32") && chain.contains("int8"), "{chain}");
    let tmp = edited_fixture(&["rpm.safetensors"], |c| c["precision"] = "int8".into());
    assert_eq!(MonitorCard::load(tmp.path()).unwrap().precision, Precision::Int8);
}

#[test]
fn a_precision_a_runtime_cannot_run_names_the_runtimes_that_can() {
    let card = MonitorCard::load(fixture("rpm")).unwrap();
    let cases = [
        (Precision::Int8, Runtime::Burn(BurnDevice::Flex), "int8 runs on ort, fused only"),
        (Precision::Int8, Runtime::Tch, "int8 runs on ort, fused only"),
        (Precision::Bf16, Runtime::Ort, "bf16 runs on tch, fused only"),
    ];
    for (p, r, says) in cases {
        let e = card.clone().with_precision(p).weights(r).unwrap_err();
        assert!(matches!(&e, Error::Config { field, .. } if field == "precision"), "{p} on {r}: {e}");
        assert!(e.to_string().contains(says), "{p} on {r}: {e}");
    }
    assert!(card.clone().with_precision(Precision::Int8).weights(Runtime::Ort).is_ok());
}

#[test]
fn a_missing_or_unlisted_reduced_precision_file_says_how_to_export_it() {
    // Listed but absent: the card names the file, it is not there.
    let tmp = edited_fixture(&["rpm.safetensors", "rpm_step.onnx"], |_| {});
    let card = MonitorCard::load(tmp.path()).unwrap().with_precision(Precision::Int8);
    let e = card.weights(Runtime::Ort).unwrap_err().to_string();
    assert!(e.contains("is missing") && e.contains("ort at precision int8"), "{e}");
    assert!(e.contains("python/export_monitor.py"), "{e}");
    // Not listed at all (a card exported before precisions existed).
    let tmp = edited_fixture(&["rpm.safetensors"], |c| {
        c["files"].as_object_mut().unwrap().remove("onnx_int8");
    });
    let card = MonitorCard::load(tmp.path()).unwrap().with_precision(Precision::Int8);
    let e = card.weights(Runtime::Ort).unwrap_err().to_string();
    assert!(e.contains("lists no weight file for the ort at precision int8 runtime"), "{e}");
}
