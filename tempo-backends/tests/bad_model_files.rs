//! Broken model folders give errors that name the file and say what to do.
//!
//! Each test copies a committed fixture (`tests/fixtures/{fastwam,motus}/`) into its own folder
//! under the system temp dir, breaks it, and checks the error: a missing or truncated weight file,
//! a card whose tensor names are wrong, a model or monitor card with a field no card has, an ONNX
//! graph whose names differ from its card, a runtime that this build does not contain, and (feature
//! `ort`) an ONNX Runtime library that is not there.

use std::fs;
use std::path::{Path, PathBuf};

use tempo_backends::{BurnDevice, ModelCard, MonitorCard, Part, Runtime, RuntimeOptions, open_graph};
use tempo_core::Error;

/// Every runtime, compiled in or not.
const ALL_RUNTIMES: [Runtime; 5] = [
    Runtime::Tch,
    Runtime::Ort,
    Runtime::Burn(BurnDevice::Flex),
    Runtime::Burn(BurnDevice::Ndarray),
    Runtime::Burn(BurnDevice::Wgpu),
];

/// One runtime per weight-file kind (TorchScript, ONNX, safetensors).
const ONE_PER_FILE: [Runtime; 3] = [Runtime::Tch, Runtime::Ort, Runtime::Burn(BurnDevice::Flex)];

fn fixture_dir(family: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(family)
}

/// A copy of a fixture folder in the temp dir, removed on drop.
struct Scratch(tempfile::TempDir);

impl Scratch {
    fn copy_of(family: &str, tag: &str) -> Scratch {
        let dir = tempfile::Builder::new()
            .prefix(&format!("tempowam-bad-model-files-{family}-{tag}-"))
            .tempdir()
            .unwrap();
        for entry in fs::read_dir(fixture_dir(family)).unwrap() {
            let entry = entry.unwrap();
            if entry.file_type().unwrap().is_file() {
                fs::copy(entry.path(), dir.path().join(entry.file_name())).unwrap();
            }
        }
        Scratch(dir)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }

    fn card(&self) -> ModelCard {
        ModelCard::load(self.0.path()).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Edits card.json as JSON.
    fn edit_card(&self, edit: impl FnOnce(&mut serde_json::Value)) {
        let path = self.path("card.json");
        let mut card: serde_json::Value = serde_json::from_slice(&fs::read(&path).unwrap()).unwrap();
        edit(&mut card);
        fs::write(&path, serde_json::to_vec_pretty(&card).unwrap()).unwrap();
    }

    fn truncate(&self, name: &str) {
        let path = self.path(name);
        let len = fs::metadata(&path).unwrap().len();
        fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(len / 2).unwrap();
    }
}

#[cfg(feature = "ort")]
fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Asserts a [`Error::ModelFile`] for `path` whose message holds every one of `needles`.
fn assert_model_file(result: Result<impl Sized, Error>, path: &Path, needles: &[&str]) {
    let Err(err) = result else { panic!("expected a model-file error for {}, got Ok", path.display()) };
    let text = err.to_string();
    match &err {
        Error::ModelFile { path: p, .. } => assert_eq!(p, path, "the error names another file: {text}"),
        other => panic!("expected Error::ModelFile for {}, got {other:?}: {text}", path.display()),
    }
    assert!(text.contains(&path.display().to_string()), "the message does not name the file: {text}");
    for needle in needles {
        assert!(text.contains(needle), "the message lacks {needle:?}: {text}");
    }
}

/// For each (family, part) and each runtime's file: breaks the weight file in a fresh copy of the
/// fixture with `break_file`, then checks that the card and, where compiled in, the runtime refuse
/// it with a model-file error naming the file and holding `needles`.
fn each_broken_file(
    cases: &[(&str, Part)],
    tag: &str,
    break_file: impl Fn(&Scratch, &str),
    needles: &[&str],
) {
    for &(family, part) in cases {
        for runtime in ONE_PER_FILE {
            let dir = Scratch::copy_of(family, tag);
            let card = dir.card();
            let name = card.part(part).unwrap().2.for_runtime(runtime).expect("a model runtime").to_owned();
            break_file(&dir, &name);
            assert_model_file(card.weights(part, runtime), &dir.path(&name), needles);
            if runtime.compiled_in() {
                assert_model_file(
                    open_graph(&card, part, runtime, RuntimeOptions::default()),
                    &dir.path(&name),
                    needles,
                );
            }
        }
    }
}

#[test]
fn a_missing_weight_file_is_named() {
    each_broken_file(
        &[("motus", Part::Model), ("fastwam", Part::Model), ("fastwam", Part::Encoder)],
        "missing",
        |dir, name| fs::remove_file(dir.path(name)).unwrap(),
        &["is missing", "restore it or re-export the model"],
    );
}

#[test]
fn a_truncated_weight_file_fails_its_sha256_check() {
    each_broken_file(
        &[("motus", Part::Model), ("fastwam", Part::Encoder)],
        "truncated",
        |dir, name| dir.truncate(name),
        &["is truncated or was changed since it was written", "sha256", "re-export the model"],
    );
}

#[test]
fn a_truncated_weight_file_without_a_hash_is_rejected_by_the_runtime() {
    for runtime in ONE_PER_FILE.into_iter().filter(|r| r.compiled_in()) {
        let dir = Scratch::copy_of("motus", "unhashed");
        let name = dir.card().files.for_runtime(runtime).expect("a model runtime").to_owned();
        dir.edit_card(|card| {
            card["sha256"].as_object_mut().unwrap().remove(&name);
        });
        dir.truncate(&name);
        let card = dir.card();
        let result = open_graph(&card, Part::Model, runtime, RuntimeOptions::default());
        match runtime {
            Runtime::Tch => assert_model_file(
                result,
                &dir.path(&name),
                &["cannot be loaded by libtorch", "re-export with python/train_wam.py"],
            ),
            Runtime::Ort => assert_model_file(
                result,
                &dir.path(&name),
                &["cannot be loaded by ONNX Runtime", "re-export with python/train_wam.py"],
            ),
            _ => assert!(result.is_err(), "{runtime} opened a truncated {name}"),
        }
    }
}

#[test]
fn a_card_with_wrong_tensor_names_is_rejected_when_loaded() {
    let dir = Scratch::copy_of("fastwam", "names");
    dir.edit_card(|card| card["inputs"] = serde_json::json!(["state", "task", "noize"]));
    assert_model_file(
        ModelCard::load(&dir.0),
        &dir.path("card.json"),
        &["lists inputs", "noize", "docs/ZOO.md"],
    );

    let dir = Scratch::copy_of("motus", "names");
    dir.edit_card(|card| card["outputs"] = serde_json::json!(["actions", "latent", "features"]));
    assert_model_file(ModelCard::load(&dir.0), &dir.path("card.json"), &["outputs", "latent", "docs/ZOO.md"]);

    let dir = Scratch::copy_of("fastwam", "names");
    dir.edit_card(|card| card["encoder"]["outputs"] = serde_json::json!(["feature"]));
    assert_model_file(ModelCard::load(&dir.0), &dir.path("card.json"), &["encoder lists inputs", "feature"]);
}

/// A misspelt or invented field is an error that names it, at the top of a card and inside it: a
/// card the loader half understood would run with defaults its author did not mean. The serde
/// error is kept as the source.
#[test]
fn a_card_with_an_unknown_field_is_rejected_with_its_name() {
    let dir = Scratch::copy_of("motus", "unknown");
    dir.edit_card(|card| card["noise_scal"] = serde_json::json!(0.5));
    let result = ModelCard::load(&dir.0);
    let source = result.as_ref().err().and_then(std::error::Error::source).map(|s| s.to_string());
    assert!(source.is_some_and(|s| s.contains("unknown field `noise_scal`")), "no serde source");
    assert_model_file(
        result,
        &dir.path("card.json"),
        &["is not a valid model card", "unknown field `noise_scal`", "see docs/ZOO.md"],
    );

    type Edit = dyn Fn(&mut serde_json::Value);
    let inner: [(&Edit, &str); 3] = [
        (&|c| c["normalization"]["state"]["median"] = 0.into(), "median"),
        (&|c| c["files"]["tflite"] = "model.tflite".into(), "tflite"),
        (&|c| c["encoder"]["hidden"] = 32.into(), "hidden"),
    ];
    for (edit, field) in inner {
        let dir = Scratch::copy_of("fastwam", field);
        dir.edit_card(edit);
        let needle = format!("unknown field `{field}`");
        assert_model_file(ModelCard::load(&dir.0), &dir.path("card.json"), &[&needle]);
    }

    let dir = Scratch::copy_of("rpm", "unknown");
    let path = dir.path("monitor.json");
    let monitor: [(&Edit, &str); 3] = [
        (&|c| c["n_q"] = 10.into(), "n_q"),
        (&|c| c["features"]["sorce"] = "own".into(), "sorce"),
        (&|c| c["files"]["tflite"] = "rpm.tflite".into(), "tflite"),
    ];
    for (edit, field) in monitor {
        let mut card: serde_json::Value =
            serde_json::from_slice(&fs::read(fixture_dir("rpm").join("monitor.json")).unwrap()).unwrap();
        edit(&mut card);
        fs::write(&path, serde_json::to_vec_pretty(&card).unwrap()).unwrap();
        let needle = format!("unknown field `{field}`");
        assert_model_file(
            MonitorCard::load(&dir.0),
            &path,
            &["is not a valid monitor card", &needle, "see docs/MONITOR.md"],
        );
    }
}

/// An ONNX graph whose output `latent` was renamed `latenz` (a same-length rename of every string
/// field that is exactly `latent`, so the protobuf stays valid), with the card's hash updated so
/// that only the name check can catch it.
#[cfg(feature = "ort")]
#[test]
fn an_onnx_graph_whose_names_differ_from_the_card_is_rejected() {
    let dir = Scratch::copy_of("motus", "onnx-names");
    let name = dir.card().files.onnx.clone();
    let bytes = fs::read(dir.path(&name)).unwrap();
    let (from, to) = (b"\x06latent", b"\x06latenz");
    let mut renamed = bytes.clone();
    let mut count = 0;
    for i in 0..bytes.len().saturating_sub(from.len() - 1) {
        if &bytes[i..i + from.len()] == from {
            renamed[i..i + to.len()].copy_from_slice(to);
            count += 1;
        }
    }
    assert!(
        count >= 2,
        "the fixture's {name} names `latent` {count} times (graph output and node output expected)"
    );
    fs::write(dir.path(&name), &renamed).unwrap();
    let hash = sha256_hex(&renamed);
    dir.edit_card(|card| card["sha256"][name.as_str()] = serde_json::json!(hash));
    let card = dir.card();
    assert_eq!(
        card.weights(Part::Model, Runtime::Ort).unwrap(),
        dir.path(&name),
        "the updated hash must pass"
    );
    assert_model_file(
        open_graph(&card, Part::Model, Runtime::Ort, RuntimeOptions::default()),
        &dir.path(&name),
        &[
            r#"has inputs ["state", "task"] / outputs ["actions", "features", "latenz"]"#,
            r#"but the card lists ["state", "task"] / ["actions", "features", "latent"]"#,
            "re-export the model or fix card.json",
        ],
    );
}

/// A card whose horizon disagrees with its ONNX graph: ORT's refusal names the file, the shapes
/// and card.json.
#[cfg(feature = "ort")]
#[test]
fn a_card_horizon_the_onnx_graph_does_not_take_names_card_json() {
    let dir = Scratch::copy_of("fastwam", "onnx-horizon");
    let horizon = dir.card().horizon;
    dir.edit_card(|card| card["horizon"] = serde_json::json!(horizon + 3));
    let card = dir.card();
    let mut graph = open_graph(&card, Part::Model, Runtime::Ort, RuntimeOptions::default()).unwrap();
    let t = |shape: Vec<usize>| {
        tempo_backends::Tensor::new(shape.clone(), vec![0.1; shape.iter().product()]).unwrap()
    };
    let inputs = [
        t(vec![1, card.state_dim]),
        t(vec![1, card.instructions.len()]),
        t(vec![1, card.horizon, card.action_dim]),
    ];
    assert_model_file(
        graph.run(&inputs),
        &dir.path(&card.files.onnx),
        &["refused the inputs", &format!("noise [1, {}, {}]", horizon + 3, card.action_dim), "card.json"],
    );
}

/// The encoder's ONNX file in place of the full model's: a valid graph with other names.
#[cfg(feature = "ort")]
#[test]
fn an_onnx_file_of_another_part_is_rejected() {
    let dir = Scratch::copy_of("fastwam", "onnx-part");
    dir.edit_card(|card| card["files"]["onnx"] = serde_json::json!("encoder.onnx"));
    let card = dir.card();
    assert_model_file(
        open_graph(&card, Part::Model, Runtime::Ort, RuntimeOptions::default()),
        &dir.path("encoder.onnx"),
        &[
            r#"has inputs ["state", "task"] / outputs ["features"] but the card lists ["state", "task", "noise"]"#,
        ],
    );
}

#[test]
fn a_runtime_not_compiled_in_says_which_feature_to_build_with() {
    let card = ModelCard::load(fixture_dir("motus")).unwrap();
    for runtime in ALL_RUNTIMES.into_iter().filter(|r| !r.compiled_in()) {
        let err = open_graph(&card, Part::Model, runtime, RuntimeOptions::default())
            .err()
            .expect("expected an error");
        let text = err.to_string();
        assert!(
            matches!(err, Error::FeatureDisabled { feature, .. } if feature == runtime.feature()),
            "{runtime}: {err:?}"
        );
        assert!(text.contains(&format!("--features {}", runtime.feature())), "{runtime}: {text}");
    }
}

/// Where the child process below looks for ONNX Runtime.
#[cfg(feature = "ort")]
const NO_SUCH_LIBRARY: &str = "/nonexistent/tempowam/libonnxruntime.so.1.31.1";

/// The ONNX Runtime library is loaded once per process, so a missing one is tried in a child process:
/// this test binary again, running only [`ort_library_child`] with `ORT_DYLIB_PATH` pointing nowhere.
#[cfg(feature = "ort")]
#[test]
fn a_missing_onnx_runtime_library_says_how_to_install_it() {
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["ort_library_child", "--exact", "--nocapture", "--test-threads=1"])
        .env("ORT_DYLIB_PATH", NO_SUCH_LIBRARY)
        .env("TEMPOWAM_ORT_CHILD", "1")
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "the child test failed:\n{text}");
    assert!(text.contains("ort child: checked"), "the child test did not run:\n{text}");
}

/// Runs only in the child process of [`a_missing_onnx_runtime_library_says_how_to_install_it`].
#[cfg(feature = "ort")]
#[test]
fn ort_library_child() {
    if std::env::var_os("TEMPOWAM_ORT_CHILD").is_none()
        || std::env::var_os("ORT_DYLIB_PATH").is_none_or(|p| p != NO_SUCH_LIBRARY)
    {
        return;
    }
    let card = ModelCard::load(fixture_dir("motus")).unwrap();
    let err = open_graph(&card, Part::Model, Runtime::Ort, RuntimeOptions::default())
        .err()
        .expect("expected an error");
    let text = err.to_string();
    assert!(matches!(err, Error::Backend { backend: "ort", .. }), "{err:?}");
    for needle in [NO_SUCH_LIBRARY, "$ORT_DYLIB_PATH", "run ./scripts/setup.sh", "set ORT_DYLIB_PATH"] {
        assert!(text.contains(needle), "the message lacks {needle:?}: {text}");
    }
    println!("ort child: checked: {text}");
}

#[test]
fn a_model_on_the_fused_runtime_is_refused_with_the_runtimes_that_run_it() {
    let dir = Scratch::copy_of("motus", "fused");
    let card = dir.card();
    let e = card.weights(Part::Model, Runtime::Fused).unwrap_err();
    assert!(matches!(&e, Error::Config { field, .. } if field == "runtime"), "{e}");
    let text = e.to_string();
    assert!(text.contains("runs a monitor's step graph only") && text.contains("ort, tch or burn"), "{text}");
    // open_graph says the same, or that fused is not compiled in.
    let e =
        open_graph(&card, Part::Model, Runtime::Fused, RuntimeOptions::default()).map(|_| ()).unwrap_err();
    assert!(matches!(&e, Error::Config { .. } | Error::FeatureDisabled { .. }), "{e}");
}
