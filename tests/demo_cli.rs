//! The `tempo demo` main job: the library entry point and the binary.

use std::process::Command;

use tempo_core::Config;
use tempowam::demo::{DemoOptions, run};

fn scratch(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("tempo-demo-{name}-")).tempdir().expect("a scratch folder")
}

fn opts(episodes: usize, out: Option<std::path::PathBuf>) -> DemoOptions {
    DemoOptions { episodes, seed: 0, threads: 2, out, config: Config::default(), progress: false }
}

#[test]
fn demo_writes_results_and_replays_from_its_seed() {
    let tmp = scratch("run");
    let dir = tmp.path();
    let a = run(&opts(12, Some(dir.to_path_buf()))).expect("demo runs");
    // 2 settings x 2 tasks x 3 schemes (fixed-24, fixed-12, tempowam).
    assert_eq!(a.summary.rows.len(), 12);
    assert_eq!(a.reports.len(), 12 * 12);
    assert_eq!(a.summary.schemes(), ["fixed-24", "fixed-12", "tempowam"]);
    for f in [
        "episodes.jsonl",
        "summary.json",
        "summary.md",
        "config.toml",
        "delta-clean.json",
        "delta-randomized.json",
    ] {
        assert!(dir.join(f).is_file(), "{f} written");
    }
    let cfg = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(cfg.contains("--seed 0") && cfg.contains("[tempo.delta]"), "{cfg}");
    assert_eq!(Config::from_toml(&cfg, "config.toml").expect("loadable"), Config::default());
    let b = run(&opts(12, None)).expect("demo runs again");
    let untimed = |reports: &[tempo_core::EpisodeReport]| -> Vec<tempo_core::EpisodeReport> {
        let mut v = reports.to_vec();
        for r in &mut v {
            r.model_seconds = 0.0;
            r.decide_seconds = 0.0;
        }
        v
    };
    // Compare a digest, not the whole reports: a failure should not print megabytes.
    let same = untimed(&a.reports) == untimed(&b.reports);
    assert!(same, "same seeds, same episodes, whatever the thread timing");
}

#[test]
fn demo_refuses_seeds_used_for_demonstrations() {
    let mut o = opts(10, None);
    o.seed = 999_995;
    let err = run(&o).err().expect("overlap is refused").to_string();
    assert!(err.contains("overlap") && err.contains("--seed"), "{err}");
}

#[test]
fn binary_prints_the_table() {
    let out = Command::new(env!("CARGO_BIN_EXE_tempo"))
        .args(["demo", "--episodes", "4", "--no-out", "--threads", "1"])
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("| task | setting | fixed-24 SR | Calls | Steps |"), "{text}");
    assert!(text.contains("| thread | randomized |"), "{text}");
}

#[test]
fn binary_reports_a_bad_config_clearly() {
    let tmp = scratch("badcfg");
    let dir = tmp.path();
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[tempo]\nn_p = 4\nlamda = 0.5\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_tempo"))
        .args(["demo", "--episodes", "2", "--no-out", "--config"])
        .arg(&cfg)
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("lamda") && err.contains("bad.toml"), "{err}");
}
