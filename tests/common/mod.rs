//! Helpers shared by the command-line tests (each test crate uses the ones it needs).
#![allow(dead_code)]

use std::process::{Command, Output};

/// A fresh scratch folder for test `name` of `suite`, removed when the guard drops (also when
/// the test fails).
pub fn scratch_dir(suite: &str, name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("tempo-{suite}-{name}-")).tempdir().expect("a scratch folder")
}

/// Runs the `tempo` binary with `args` from the repository root.
pub fn tempo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tempo"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .expect("tempo runs")
}

/// Stdout of a run that must succeed.
pub fn ok(out: &Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Stderr of a run that must fail.
pub fn err(out: &Output) -> String {
    assert!(!out.status.success(), "should fail: {}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `value` without what differs between two runs of the same episodes, at every depth: timings
/// (`*_ms`, `*_seconds`, a chunk's `timing`) and each results line's checksum, which covers them.
pub fn without_timings(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Object(o) => {
            o.retain(|k, _| !(k.contains("_ms") || k.ends_with("_seconds") || k == "check" || k == "timing"));
            o.values_mut().for_each(without_timings);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(without_timings),
        _ => {}
    }
}

/// The episodes of a run folder's `results.jsonl`, in file order, [`without_timings`].
pub fn episodes(dir: &std::path::Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("results.jsonl")).expect("a run folder's results");
    text.lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).expect("an episode line");
            without_timings(&mut v);
            v
        })
        .collect()
}
