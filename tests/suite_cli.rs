//! The TempoBench commands end to end: experts, demos (and reading them back), the open-loop
//! diagnostic and the environment benchmark, plus their bad input.
#![cfg(feature = "mujoco")]

use std::path::PathBuf;
use std::process::{Command, Output};

use tempo_adapters::dataset;
use tempo_adapters::suite::{BenchEnv, DEMO_SEEDS, Setting, expert_episode};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tempo-suite-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn tempo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tempo")).args(args).output().expect("tempo runs")
}

fn ok(out: &Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

fn err(out: &Output) -> String {
    assert!(!out.status.success(), "should fail: {}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn experts_prints_a_table_and_writes_json() {
    let dir = scratch("experts");
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("experts.json");
    let text = ok(&tempo(&[
        "experts",
        "--task",
        "reach",
        "--task",
        "push",
        "--episodes",
        "3",
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(text.contains("| reach | short | 100.0 |"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["rows"].as_array().unwrap().len(), 2);
    let e = err(&tempo(&["experts", "--task", "juggle"]));
    assert!(e.contains("valid tasks: reach, push"), "{e}");
    let e = err(&tempo(&["experts", "--setting", "foggy"]));
    assert!(e.contains("clean, randomized"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn demos_round_trip_through_the_lerobot_reader() {
    let dir = scratch("demos");
    let out = dir.join("ds");
    let seed = DEMO_SEEDS.start.to_string();
    let args = [
        "demos",
        "--out",
        out.to_str().unwrap(),
        "--episodes",
        "2",
        "--task",
        "reach",
        "--task",
        "stack",
        "--seed",
        &seed,
    ];
    ok(&tempo(&args));
    let ds = dataset::read(&out).unwrap();
    assert_eq!(ds.version, dataset::CODEBASE_VERSION);
    assert_eq!(ds.meta.tasks.len(), 2);
    assert_eq!(ds.episodes.len(), 4);
    // The recorded frames are exactly the expert's, seed by seed.
    for (i, task) in ["reach", "stack"].iter().enumerate() {
        let mut env = BenchEnv::new(task, Setting::clean()).unwrap();
        for j in 0..2 {
            let ep = expert_episode(&mut env, DEMO_SEEDS.start + j as u64, true).unwrap();
            let back = &ds.episodes[2 * i + j];
            assert_eq!(back.task_index, i);
            assert_eq!(back.states, ep.states, "{task} episode {j}");
            assert_eq!(back.actions, ep.actions, "{task} episode {j}");
        }
    }
    // An existing folder is refused without --overwrite, and kept.
    let e = err(&tempo(&args));
    assert!(e.contains("--overwrite"), "{e}");
    assert!(dataset::read(&out).is_ok());
    // A seed outside the demonstration range is refused.
    let e = err(&tempo(&["demos", "--out", dir.join("x").to_str().unwrap(), "--seed", "3"]));
    assert!(e.contains("out of range") && e.contains("1000000000"), "{e}");
    // A truncated parquet file is named in the error.
    let data = out.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let e = dataset::read(&out).unwrap_err().to_string();
    assert!(e.contains("file-000.parquet"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn open_loop_diagnostic_writes_json_and_plots() {
    let dir = scratch("diagnose");
    let text = ok(&tempo(&[
        "diagnose",
        "open-loop",
        "--task",
        "reach",
        "--episodes",
        "2",
        "--k",
        "4,8",
        "--stride",
        "3",
        "--out",
        dir.to_str().unwrap(),
    ]));
    assert!(text.contains("| clean | easy |"), "{text}");
    for f in ["open_loop_reach.json", "open_loop_reach.png", "open_loop_reach_action_error.png"] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("open_loop_reach.json")).unwrap()).unwrap();
    assert!(v["action_error"]["randomized"]["easy"]["8"]["n"].as_u64().unwrap() > 0, "{v}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn env_benchmark_writes_json() {
    let dir = scratch("bench");
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("env.json");
    ok(&tempo(&["bench", "env", "--steps", "300", "--json", json.to_str().unwrap()]));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["tasks"].as_array().unwrap().len(), 8);
    assert!(v["tasks"][0]["steps_per_s_1_thread"].as_f64().unwrap() > 0.0);
    std::fs::remove_dir_all(dir).unwrap();
}
