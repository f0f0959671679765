//! Every runtime compiled in against PyTorch, on the committed fixtures of every family.
//!
//! `tests/fixtures/{fastwam,fastwam-image,motus}/` hold tiny random-init models exported by
//! `python/make_fixtures.py` (card, TorchScript, ONNX, safetensors) and `io.json`, one batch of 3
//! inputs with the outputs PyTorch computed for them. For each runtime, family and part (the model,
//! and the encoder where the card has one) this checks, within [`TOL`] on every value:
//! (a) the batch of 3 gives PyTorch's outputs;
//! (b) each row run alone (batch 1) gives the matching row of the batch output;
//! (c) running the same inputs twice gives identical outputs.
//!
//! The runtimes are those of the features this test is built with (`tch`, `ort`, `burn`,
//! `burn-wgpu`); the tests that run a graph are compiled only with at least one of them (a build
//! without a runtime has nothing to compare, and lists no such test rather than passing it).

// Without a runtime the comparison tests are not compiled, and the helpers they use go unused.
#![cfg_attr(not(any(feature = "tch", feature = "ort", feature = "burn")), allow(dead_code, unused_imports))]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use tempo_backends::{ModelCard, Part, Runtime, RuntimeOptions, Tensor, open_graph};

/// Largest absolute difference allowed between two runtimes' values.
const TOL: f32 = 1e-4;
/// The fixtures, and the family each belongs to (`fastwam-image` reads 32x32 images through the
/// encoder's CNN).
const FIXTURES: [(&str, &str); 3] =
    [("fastwam", "fastwam"), ("fastwam-image", "fastwam"), ("motus", "motus")];
/// At most this many failure lines per (runtime, family, part, check) are reported.
const MAX_REPORTED: usize = 8;

/// Every runtime this build contains that runs models (`fused` runs monitors only).
fn runtimes_compiled_in() -> Vec<Runtime> {
    Runtime::compiled().into_iter().filter(|r| r.runs_models()).collect()
}

fn fixture_dir(family: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(family)
}

#[derive(Debug, Deserialize)]
struct JsonTensor {
    shape: Vec<usize>,
    data: Vec<f32>,
}

#[derive(Debug, Deserialize)]
struct IoBlock {
    inputs: BTreeMap<String, JsonTensor>,
    outputs: BTreeMap<String, JsonTensor>,
}

/// The fixture's inputs and PyTorch's outputs for one part, in the card's order.
struct Case {
    inputs: Vec<Tensor>,
    expected: Vec<Tensor>,
    output_names: Vec<String>,
}

fn load_case(family: &str, card: &ModelCard, part: Part, io: &BTreeMap<String, IoBlock>) -> Case {
    let key = match part {
        Part::Model => "model",
        Part::Encoder => "encoder",
    };
    let block = io.get(key).unwrap_or_else(|| {
        panic!("{family}/io.json has no `{key}` block; regenerate it with python/make_fixtures.py")
    });
    let (input_names, output_names, _) = card.part(part).unwrap();
    let take = |map: &BTreeMap<String, JsonTensor>, name: &str, what: &str| {
        let t = map.get(name).unwrap_or_else(|| {
            panic!(
                "{family}/io.json `{key}` has no {what} `{name}`; regenerate it with python/make_fixtures.py"
            )
        });
        Tensor::new(t.shape.clone(), t.data.clone())
            .unwrap_or_else(|e| panic!("{family}/io.json `{key}` {what} `{name}`: {e}"))
    };
    Case {
        inputs: input_names.iter().map(|n| take(&block.inputs, n, "input")).collect(),
        expected: output_names.iter().map(|n| take(&block.outputs, n, "output")).collect(),
        output_names: output_names.to_vec(),
    }
}

/// Row `i` of a batch-major tensor, as a batch of 1.
fn row(t: &Tensor, i: usize) -> Tensor {
    let per_row: usize = t.shape[1..].iter().product();
    let mut shape = t.shape.clone();
    shape[0] = 1;
    Tensor { shape, data: t.data[i * per_row..(i + 1) * per_row].to_vec() }
}

/// Failure lines of one comparison, and the largest difference seen.
#[derive(Default)]
struct Report {
    failures: Vec<String>,
    max_diff: f32,
}

impl Report {
    /// Compares `got` with `want` value by value; `tol = 0` asks for identical values.
    fn compare(&mut self, context: &str, name: &str, got: &Tensor, want: &Tensor, tol: f32) {
        if got.shape != want.shape {
            self.failures
                .push(format!("{context}: `{name}` has shape {:?}, want {:?}", got.shape, want.shape));
            return;
        }
        let mut reported = 0;
        for (index, (&g, &w)) in got.data.iter().zip(&want.data).enumerate() {
            let diff = (g - w).abs();
            // A NaN on either side fails.
            let bad = if tol == 0.0 { g.to_bits() != w.to_bits() } else { diff.is_nan() || diff > tol };
            if diff.is_finite() {
                self.max_diff = self.max_diff.max(diff);
            }
            if bad {
                if reported < MAX_REPORTED {
                    self.failures.push(format!(
                        "{context}: `{name}`[{index}] (of shape {:?}) is {g:e}, want {w:e} (|diff| {diff:e} > {tol:e})",
                        got.shape
                    ));
                }
                reported += 1;
            }
        }
        if reported > MAX_REPORTED {
            self.failures
                .push(format!("{context}: `{name}`: {} more values differ", reported - MAX_REPORTED));
        }
    }
}

/// Runs checks (a), (b) and (c) of one runtime on one part of one family; returns the failures.
fn check(runtime: Runtime, family: &str, card: &ModelCard, part: Part, case: &Case) -> Vec<String> {
    let label = format!("{runtime} / {family} / {part:?}");
    let mut graph = match open_graph(card, part, runtime, RuntimeOptions::default()) {
        Ok(g) => g,
        Err(e) => return vec![format!("{label}: cannot open: {e}")],
    };
    assert_eq!(graph.runtime(), runtime, "{label}: open_graph returned a graph of another runtime");
    let mut run = |inputs: &[Tensor], what: &str| -> Result<Vec<Tensor>, String> {
        let out = graph.run(inputs).map_err(|e| format!("{label}: {what}: run failed: {e}"))?;
        if out.len() != case.output_names.len() {
            return Err(format!(
                "{label}: {what}: {} outputs, want {} ({:?})",
                out.len(),
                case.output_names.len(),
                case.output_names
            ));
        }
        Ok(out)
    };
    let mut report = Report::default();

    // (a) the batch of 3 against PyTorch.
    let batch = match run(&case.inputs, "batch of 3") {
        Ok(out) => out,
        Err(e) => return vec![e],
    };
    for ((name, got), want) in case.output_names.iter().zip(&batch).zip(&case.expected) {
        report.compare(&format!("{label}: (a) batch of 3 vs PyTorch"), name, got, want, TOL);
    }
    let vs_pytorch = report.max_diff;

    // (b) each row alone against its row of the batch output.
    let rows = case.inputs[0].shape[0];
    for i in 0..rows {
        let inputs: Vec<Tensor> = case.inputs.iter().map(|t| row(t, i)).collect();
        match run(&inputs, &format!("row {i} alone")) {
            Ok(out) => {
                for ((name, got), whole) in case.output_names.iter().zip(&out).zip(&batch) {
                    report.compare(
                        &format!("{label}: (b) row {i} alone vs row {i} of the batch"),
                        name,
                        got,
                        &row(whole, i),
                        TOL,
                    );
                }
            }
            Err(e) => report.failures.push(e),
        }
    }

    // (c) the same inputs again give the same values.
    match run(&case.inputs, "batch of 3, again") {
        Ok(again) => {
            for ((name, got), first) in case.output_names.iter().zip(&again).zip(&batch) {
                report.compare(&format!("{label}: (c) second run vs first run"), name, got, first, 0.0);
            }
        }
        Err(e) => report.failures.push(e),
    }
    println!("{label}: max |diff| vs PyTorch {vs_pytorch:e}, {} failures", report.failures.len());
    report.failures
}

#[cfg(any(feature = "tch", feature = "ort", feature = "burn"))]
#[test]
fn every_runtime_matches_pytorch_on_every_family() {
    let runtimes = runtimes_compiled_in();
    assert!(!runtimes.is_empty(), "built with a runtime feature, yet Runtime::compiled() lists none");
    let mut failures = Vec::new();
    for (family, card_family) in FIXTURES {
        let dir = fixture_dir(family);
        let card = ModelCard::load(&dir)
            .unwrap_or_else(|e| panic!("fixture {family}: {e}; regenerate with python/make_fixtures.py"));
        assert_eq!(card.family.to_string(), card_family, "fixture {family} holds a {} card", card.family);
        let io_path = dir.join("io.json");
        let text = std::fs::read_to_string(&io_path).unwrap_or_else(|e| {
            panic!("cannot read {}: {e}; regenerate with python/make_fixtures.py", io_path.display())
        });
        let io: BTreeMap<String, IoBlock> =
            serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", io_path.display()));
        let mut parts = vec![Part::Model];
        if card.encoder.is_some() {
            parts.push(Part::Encoder);
        }
        for part in parts {
            let case = load_case(family, &card, part, &io);
            for &runtime in &runtimes {
                failures.extend(check(runtime, family, &card, part, &case));
            }
        }
    }
    assert!(failures.is_empty(), "{} conformance failures:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn the_fastwam_fixtures_have_an_encoder_and_motus_has_none() {
    // The conformance test covers the encoder only where the card lists one: make sure it does.
    let fastwam = ModelCard::load(fixture_dir("fastwam")).unwrap();
    let image = ModelCard::load(fixture_dir("fastwam-image")).unwrap();
    let motus = ModelCard::load(fixture_dir("motus")).unwrap();
    assert!(fastwam.encoder.is_some() && image.encoder.is_some());
    assert!(motus.encoder.is_none());
    // The image fixture feeds its image to the model and to the encoder; the state-only card
    // (written before cards had `arch.image`) reads as state-only.
    assert_eq!(image.image_side(), Some(32));
    assert_eq!(image.inputs, ["state", "task", "image", "noise"]);
    assert_eq!(image.encoder.as_ref().unwrap().inputs, ["state", "task", "image"]);
    assert_eq!(fastwam.image_side(), None);
    assert_eq!(fastwam.model_inputs(), ["state", "task", "noise"]);
}

#[test]
fn runtimes_compiled_in_follow_the_features() {
    let names: Vec<&str> = runtimes_compiled_in().iter().map(|r| r.name()).collect();
    assert_eq!(names.contains(&"tch"), cfg!(feature = "tch"));
    assert_eq!(names.contains(&"ort"), cfg!(feature = "ort"));
    assert_eq!(names.contains(&"burn"), cfg!(feature = "burn"));
    assert_eq!(names.contains(&"burn-wgpu"), cfg!(feature = "burn-wgpu"));
}

#[cfg(any(feature = "tch", feature = "ort", feature = "burn"))]
#[test]
fn wrong_inputs_are_errors_not_panics() {
    let dir = fixture_dir("motus");
    let card = ModelCard::load(&dir).unwrap();
    let runtimes = runtimes_compiled_in();
    assert!(!runtimes.is_empty(), "built with a runtime feature, yet Runtime::compiled() lists none");
    for runtime in runtimes {
        let mut graph = open_graph(&card, Part::Model, runtime, RuntimeOptions::default()).unwrap();
        let state = Tensor::new(vec![1, 16], vec![0.0; 16]).unwrap();
        let task = Tensor::new(vec![1, 3], vec![1.0, 0.0, 0.0]).unwrap();
        let err = graph.run(std::slice::from_ref(&state)).expect_err("one input of two");
        assert!(matches!(err, tempo_core::Error::Shape { expected: 2, got: 1, .. }), "{runtime}: {err}");
        let narrow = Tensor::new(vec![1, 15], vec![0.0; 15]).unwrap();
        let err = graph.run(&[narrow, task.clone()]).expect_err("a state of 15 values");
        println!("{runtime}: {err}");
        let out = graph
            .run(&[state, task])
            .unwrap_or_else(|e| panic!("{runtime}: the graph fails after a bad call: {e}"));
        assert_eq!(out.len(), 3, "{runtime}");
    }
}
