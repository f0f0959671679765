//! The TempoBench commands end to end: experts, demos (and reading them back), the open-loop
//! diagnostic, AAC's motion-floor calibration and the environment benchmark, plus their bad input.
#![cfg(feature = "mujoco")]

use tempo_adapters::dataset;
use tempo_adapters::suite::{BenchEnv, DEMO_SEEDS, Setting, expert_episode};

mod common;

use common::{err, ok, tempo};

fn scratch(name: &str) -> tempfile::TempDir {
    common::scratch_dir("suite-cli", name)
}

#[test]
fn experts_prints_a_table_and_writes_json() {
    let tmp = scratch("experts");
    let dir = tmp.path();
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
}

#[test]
fn demos_round_trip_through_the_lerobot_reader() {
    let tmp = scratch("demos");
    let dir = tmp.path();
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
    // A perturbation no expert survives says so, and writes nothing.
    let wild = dir.join("wild");
    let e = err(&tempo(&[
        "demos",
        "--out",
        wild.to_str().unwrap(),
        "--episodes",
        "1",
        "--task",
        "push",
        "--perturb",
        "1e6",
        "--seed",
        &seed,
    ]));
    assert!(e.contains("episodes failed under --perturb 1000000") && e.contains("lower it"), "{e}");
    assert!(!wild.exists(), "nothing written");
    // A truncated parquet file is named in the error.
    let data = out.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let e = dataset::read(&out).unwrap_err().to_string();
    assert!(e.contains("file-000.parquet"), "{e}");
}

#[test]
fn open_loop_diagnostic_writes_json_and_plots() {
    let tmp = scratch("diagnose");
    let dir = tmp.path();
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
}

#[test]
fn env_benchmark_writes_json() {
    let tmp = scratch("bench");
    let dir = tmp.path();
    let json = dir.join("env.json");
    let text =
        ok(&tempo(&["bench", "env", "--steps", "300", "--rounds", "2", "--json", json.to_str().unwrap()]));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["tasks"].as_array().unwrap().len(), tempo_adapters::suite::all().len());
    assert!(v["tasks"][0]["steps_per_s_1_thread"].as_f64().unwrap() > 0.0);
    assert_eq!(v["tasks"][0]["one_thread"]["rounds"].as_array().unwrap().len(), 2);
    assert_eq!(v["tasks"][0]["over_reach"]["median"].as_f64().unwrap(), 1.0, "reach over itself");
    assert!(v["reference"]["reach_over_reference"]["median"].as_f64().unwrap() > 0.0);
    assert!(v["machine"]["cpu"].is_string());
    let md = std::fs::read_to_string(json.with_extension("md")).unwrap();
    assert!(md.contains("| stack |") && md.contains("Machine: "), "{md}");
    // stack's cubes touch the table and the fingers: contacts, constraint rows, the solver's time.
    let stack = v["tasks"].as_array().unwrap().iter().find(|t| t["task"] == "stack").unwrap();
    assert!(stack["profile"]["ncon"].as_f64().unwrap() > 0.0, "{stack}");
    assert!(stack["profile"]["shares"]["solver"].as_f64().unwrap() > 0.0, "{stack}");
    assert!(text.contains("| task | contacts |"), "{text}");
}

#[test]
fn aac_floor_is_the_median_expert_motion_over_a_quarter_chunk() {
    let tmp = scratch("aac-floor");
    let dir = tmp.path();
    let ds = dir.join("ds");
    ok(&tempo(&["demos", "--out", ds.to_str().unwrap(), "--episodes", "3", "--task", "push"]));
    let json = dir.join("floor.json");
    let text = ok(&tempo(&[
        "diagnose",
        "aac-floor",
        "--dataset",
        ds.to_str().unwrap(),
        "--horizon",
        "16",
        "--stride",
        "2",
        "--compare",
        "3.0",
        "--out",
        json.to_str().unwrap(),
    ]));
    assert!(text.contains("| push |"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["k"], 4);
    // The same windows by hand: every 2nd start with a full 16-step chunk; m_4 = |sum of the first
    // 4 translation deltas| + |sum of their yaw deltas| (+ 0.2 once the gripper toggled).
    let data = dataset::read(&ds).unwrap();
    let mut m = Vec::new();
    for ep in &data.episodes {
        let a = |t: usize| &ep.actions[t * 5..(t + 1) * 5];
        let len = ep.actions.len() / 5;
        for u in (0..len - 15).step_by(2) {
            let (mut d, mut yaw, mut toggled) = ([0.0f64; 3], 0.0f64, false);
            for t in u..u + 4 {
                for (s, x) in d.iter_mut().zip(a(t)) {
                    *s += *x as f64;
                }
                yaw += a(t)[3] as f64;
                toggled |= t > u && ((a(t)[4] >= 0.0) != (a(t - 1)[4] >= 0.0));
            }
            m.push(
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
                    + yaw.abs()
                    + if toggled { 0.2 } else { 0.0 },
            );
        }
    }
    m.sort_by(f64::total_cmp);
    let median = m[(m.len() - 1) / 2 + (m.len() - 1) % 2];
    assert_eq!(v["windows"], m.len());
    let got = v["move_th"].as_f64().unwrap();
    assert!((got - median).abs() < 1e-4 * median.max(1.0), "move_th {got}, by hand {median}");
    assert_eq!(v["floors"].as_array().unwrap().len(), 2);
    // Bad input: a missing dataset and a horizon no demonstration reaches.
    let e = err(&tempo(&["diagnose", "aac-floor", "--dataset", dir.join("nope").to_str().unwrap()]));
    assert!(e.contains("tempo demos"), "{e}");
    let e = err(&tempo(&["diagnose", "aac-floor", "--dataset", ds.to_str().unwrap(), "--horizon", "5000"]));
    assert!(e.contains("lower --horizon"), "{e}");
}
