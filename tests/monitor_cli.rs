//! The monitor commands end to end on a small dataset: train, calibrate and the held-out trace
//! diagnostic, plus their bad input.
#![cfg(all(feature = "mujoco", feature = "burn"))]

use std::path::PathBuf;

mod common;

use common::{err, ok, tempo};

fn scratch(name: &str) -> tempfile::TempDir {
    common::scratch_dir("monitor-cli", name)
}

#[test]
fn train_calibrate_and_trace_a_small_monitor() {
    let tmp = scratch("all");
    let dir = tmp.path();
    let (ds, monitor, cache, traces) = (dir.join("ds"), dir.join("m"), dir.join("cache"), dir.join("traces"));
    let s = |p: &PathBuf| p.to_str().unwrap().to_string();
    ok(&tempo(&["demos", "--out", &s(&ds), "--episodes", "20", "--task", "push", "--threads", "1"]));
    // A small monitor trained on `data` into `out`, with `extra` flags.
    let train = |data: &PathBuf, out: &PathBuf, extra: &[&str]| {
        let (data, out, cache) = (s(data), s(out), s(&cache));
        let mut args =
            vec!["monitor", "train", "--dataset", &data, "--wam", "zoo/fastwam-s", "--size", "small"];
        args.extend(["--epochs", "1", "--cache", &cache, "--out", &out]);
        args.extend(extra);
        tempo(&args)
    };
    let text = ok(&train(&ds, &monitor, &[]));
    assert!(text.contains(" / 1 held-out sequences"), "{text}");
    ok(&tempo(&[
        "monitor",
        "calibrate",
        "--monitor",
        &s(&monitor),
        "--dataset",
        &s(&ds),
        "--cache",
        &s(&cache),
    ]));
    assert!(monitor.join("calibration.json").is_file() && monitor.join("calibration.png").is_file());

    // Traces default to the card's training datasets: episode 19 is the one held out.
    let text = ok(&tempo(&[
        "monitor",
        "diagnose",
        "traces",
        "--monitor",
        &s(&monitor),
        "--out",
        &s(&traces),
        "--cache",
        &s(&cache),
    ]));
    assert!(text.contains("| push | 1 |"), "{text}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(traces.join("traces.json")).unwrap()).unwrap();
    let push = &v["tasks"]["push"];
    assert_eq!(push["traces"][0]["episode"], 19);
    let points = push["traces"][0]["points"].as_array().unwrap();
    assert!(!points.is_empty());
    for p in points {
        let (y, v) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
        assert!((0.0..=1.0).contains(&y) && (0.0..=1.0).contains(&v), "{p}");
    }
    assert!(traces.join("traces.png").is_file());

    // Bad input: a dataset that is not there, a monitor folder that is not one.
    let e = err(&tempo(&[
        "monitor",
        "diagnose",
        "traces",
        "--monitor",
        &s(&monitor),
        "--dataset",
        &s(&dir.join("nope")),
        "--out",
        &s(&traces),
        "--cache",
        &s(&cache),
    ]));
    assert!(e.contains("tempo demos"), "{e}");
    let e = err(&tempo(&["monitor", "diagnose", "traces", "--monitor", &s(&ds), "--out", &s(&traces)]));
    assert!(e.contains("monitor.json"), "{e}");
    // A model whose encoder reads images, over demonstrations recorded without them.
    let e = err(&tempo(&[
        "monitor",
        "train",
        "--dataset",
        &s(&ds),
        "--wam",
        "zoo/fastwam-img",
        "--out",
        &s(&dir.join("img-monitor")),
        "--cache",
        &s(&cache),
    ]));
    assert!(e.contains("has no camera images") && e.contains("tempo demos --images"), "{e}");
    assert!(!dir.join("img-monitor").exists(), "nothing written");

    // A trained monitor is not overwritten without --overwrite, and nothing of it changes.
    // A damaged feature cache is noticed by its checksum and encoded again.
    let feature_file = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "f32"))
        .unwrap();
    let good = std::fs::read(&feature_file).unwrap();
    let mut bad = good.clone();
    bad[5] ^= 0x40;
    std::fs::write(&feature_file, &bad).unwrap();
    let out = train(&ds, &dir.join("m-recheck"), &[]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("does not match its checksum"), "{out:?}");
    assert_eq!(std::fs::read(&feature_file).unwrap(), good, "the cache is written again");
    let before = std::fs::read(monitor.join("rpm.safetensors")).unwrap();
    let e = err(&train(&ds, &monitor, &[]));
    assert!(e.contains("already holds a trained monitor") && e.contains("--overwrite"), "{e}");
    assert_eq!(std::fs::read(monitor.join("rpm.safetensors")).unwrap(), before);
    ok(&train(&ds, &monitor, &["--overwrite", "--seed", "1"]));
    // A chunk size without room for a slice, and too few demonstrations to hold one out.
    let e = err(&train(&ds, &dir.join("h0"), &["--horizon", "0"]));
    assert!(e.contains("--horizon 0") && e.contains("at least 2"), "{e}");
    let few = dir.join("few");
    ok(&tempo(&["demos", "--out", &s(&few), "--episodes", "5", "--task", "push", "--threads", "1"]));
    let e = err(&train(&few, &dir.join("few-m"), &[]));
    assert!(e.contains("hold 5 demonstrations") && e.contains("at least 20"), "{e}");

    // Re-recorded in place with the same number of episodes, the dataset is encoded again instead of
    // reusing the cached features of the old frames.
    let cached = || {
        std::fs::read_dir(&cache)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "f32"))
            .count()
    };
    let before = cached();
    let other_seed = (tempo_adapters::suite::DEMO_SEEDS.start + 500).to_string();
    ok(&tempo(&[
        "demos",
        "--out",
        &s(&ds),
        "--episodes",
        "20",
        "--task",
        "push",
        "--threads",
        "1",
        "--overwrite",
        "--seed",
        &other_seed,
    ]));
    ok(&train(&ds, &dir.join("m2"), &[]));
    assert_eq!(cached(), before + 1, "the new frames got their own cache file");
}

#[test]
fn bench_monitor_refuses_rounds_it_cannot_run() {
    let e = err(&tempo(&["bench", "monitor", "--rounds", "0"]));
    assert!(e.contains("--rounds must be at least 1"), "{e}");
    let e = err(&tempo(&["bench", "monitor", "--rounds", "20", "--decisions", "100"]));
    assert!(e.contains("--decisions must be at least 10 per round (200 for 20 rounds)"), "{e}");
}
