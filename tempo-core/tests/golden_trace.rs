//! Golden trace: a seeded toy episode under TempoWAM (oracle monitor) must write the same JSONL,
//! byte for byte, as `tests/golden/tempo_thread_randomized_seed3.jsonl`.
//!
//! Regenerate after an intended change of behaviour (and review the diff):
//! `TEMPO_BLESS=1 cargo test --test golden_trace`

use std::path::PathBuf;

use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
use tempo_core::{Config, Executor, KappaTable, ManualClock, SharedDeltaBook, write_trace};

fn golden_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/tempo_thread_randomized_seed3.jsonl")
}

/// The toy's TempoWAM executor (oracle monitor, default config), optionally writing a trace file.
fn executor(trace: Option<tempo_core::TraceWriter>) -> (ToyEnv, Executor<MockWam, tempo_core::TempoScheme>) {
    let env = ToyEnv::new(ToyTask::Thread, "randomized");
    let scheme = Config::default()
        .tempo
        .build(env.oracle(), KappaTable::default(), SharedDeltaBook::in_memory())
        .expect("default config is valid");
    let mut builder = Executor::builder(MockWam::for_env(&env)).scheme(scheme).clock(ManualClock::new());
    if let Some(t) = trace {
        builder = builder.trace(t);
    }
    (env, builder.build().expect("the mock fits the scheme"))
}

/// Two consecutive episodes (seeds 3 and 4), so the cross-episode delta' update shows in the second.
fn trace() -> Vec<u8> {
    let (mut env, mut exec) = executor(None);
    let mut out = Vec::new();
    for seed in [3, 4] {
        let report = exec.run_episode(&mut env, seed).expect("episode runs");
        write_trace(&report, &mut out).expect("writing to a Vec cannot fail");
    }
    out
}

#[test]
fn tempo_trace_matches_golden() {
    let got = trace();
    let path = golden_path();
    if std::env::var_os("TEMPO_BLESS").is_some() {
        std::fs::write(&path, &got).expect("write golden");
        return;
    }
    let want = std::fs::read(&path).expect("golden file exists; create it with TEMPO_BLESS=1");
    if got != want {
        let got = String::from_utf8_lossy(&got);
        let want = String::from_utf8_lossy(&want);
        for (i, (g, w)) in got.lines().zip(want.lines()).enumerate() {
            assert_eq!(g, w, "first difference at line {}", i + 1);
        }
        assert_eq!(got.lines().count(), want.lines().count(), "line counts differ");
    }
}

#[test]
fn trace_is_deterministic_and_well_formed() {
    let a = trace();
    assert_eq!(a, trace(), "same seeds, same bytes");
    let text = String::from_utf8(a).expect("utf-8");
    let mut episodes = 0;
    let mut decisions = 0;
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).expect("every line is JSON");
        match v["event"].as_str() {
            Some("episode") => episodes += 1,
            Some("decision") => {
                decisions += 1;
                let r = v["ratio"].as_f64().expect("ratio is a number");
                let cont = v["decision"] == "continue";
                assert_eq!(cont, r >= 1.0, "continue iff r_t >= 1: {line}");
            }
            Some("chunk") => {}
            other => panic!("unknown event {other:?}"),
        }
    }
    assert_eq!(episodes, 2);
    assert!(decisions > 0);
}

#[test]
fn executor_trace_file_matches_golden() {
    let dir = tempfile::Builder::new().prefix("tempo-golden-").tempdir().expect("temp dir");
    let path = dir.path().join("trace.jsonl");
    let (mut env, mut exec) = executor(Some(tempo_core::TraceWriter::create(&path).expect("create trace")));
    for seed in [3, 4] {
        exec.run_episode(&mut env, seed).expect("episode runs");
    }
    drop(exec);
    assert_eq!(std::fs::read(&path).expect("trace written"), trace());
}
