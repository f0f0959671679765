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
