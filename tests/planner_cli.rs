//! The privileged planner as a `tempo eval` backbone: episodes replay from their seed, TempoWAM runs
//! beside it with the monitor's own encoder, AAC gets its samples, the frontier section and the
//! verdict lines mark it privileged, and bad names and schemes it cannot serve are refused.
#![cfg(feature = "mujoco")]

mod common;

use common::{episodes, err, ok, tempo, without_timings};

fn scratch(name: &str) -> tempfile::TempDir {
    common::scratch_dir("planner-cli", name)
}

const MONITOR: &str = r#"
[monitors.planner]
dir = "monitors/rpm-fastwam-s2"
calibration = "monitors/rpm-fastwam-s2/calibration.json"
source = "own"

[core.aac]
translation = [0, 1, 2]
rotation = [3]
gripper = [4]
move_th = 5.906
"#;

fn config(dir: &std::path::Path, backbones: &str, schemes: &str) -> String {
    let root = env!("CARGO_MANIFEST_DIR");
    let text = format!(
        "seed = 7\ntrials = 2\nbackbones = {backbones}\nruntimes = [\"ort\"]\nschemes = {schemes}\ntasks = [\"reach\", \"push\"]\nsettings = [\"clean\", \"randomized\"]\n{}",
        MONITOR.replace("monitors/", &format!("{root}/monitors/"))
    );
    let path = dir.join("config.in.toml");
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn planner_episodes_replay_from_their_seed_and_are_marked_privileged() {
    let tmp = scratch("replay");
    let cfg = config(
        tmp.path(),
        r#"["planner", "planner(strength=0.5)"]"#,
        r#"["fixed:24", "fixed:8", "aac", "tempowam"]"#,
    );
    let run = |name: &str| {
        let out = tmp.path().join(name);
        let text = ok(&tempo(&["eval", "--config", &cfg, "--out", out.to_str().unwrap(), "--threads", "2"]));
        (out, text)
    };
    let (a, text) = run("a");
    // 2 backbones x 4 schemes x 2 tasks x 2 settings x 2 trials.
    assert!(text.contains("64 episodes run"), "{text}");
    assert!(text.contains("## planner (privileged: reads the simulator) on ort"), "{text}");
    assert!(text.contains("Against the fixed-k frontier:"), "{text}");
    assert!(
        text.contains("planner(strength=0.5) (privileged: reads the simulator)/ort clean: tempowam"),
        "{text}"
    );
    assert!(text.contains("Why TempoWAM replanned"), "{text}");
    let (b, _) = run("b");
    let strip = |dir: &std::path::Path| {
        let mut eps = episodes(dir);
        for e in &mut eps {
            without_timings(e);
            e.as_object_mut().unwrap().remove("model_seconds");
            e.as_object_mut().unwrap().remove("decide_seconds");
            e.as_object_mut().unwrap().remove("check");
        }
        eps.sort_by_key(|e| e.to_string());
        eps
    };
    assert_eq!(strip(&a), strip(&b), "the same seeds give the same episodes");
    // Full strength solves clean reach and push open loop; the degraded planner differs.
    let eps = episodes(&a);
    let clean_full = eps.iter().filter(|e| e["backbone"] == "planner" && e["setting"] == "clean");
    assert!(
        clean_full.clone().all(|e| e["success"] == true),
        "the expert's chunks solve clean reach and push"
    );
    let actions = |backbone: &str| {
        eps.iter()
            .filter(|e| e["backbone"] == backbone && e["scheme"] == "fixed:24" && e["task"] == "push")
            .map(|e| e["steps"].clone())
            .collect::<Vec<_>>()
    };
    assert_ne!(actions("planner"), actions("planner(strength=0.5)"));
}

#[test]
fn bad_planner_names_and_schemes_it_cannot_serve_are_refused() {
    let tmp = scratch("refusals");
    let out = tmp.path().join("out");
    let out = out.to_str().unwrap();
    for (backbone, want) in [
        ("planner(strength=1.5)", "`planner.strength` = 1.5: must be in [0, 1]"),
        ("planner(speed=1)", "name it `planner` (strength 1) or `planner(strength=S)` with S in [0, 1]"),
        ("planner(strength=0.50)", "write it as `planner(strength=0.5)`"),
        ("planner(strength=1)", "write it as `planner`"),
    ] {
        let cfg = config(tmp.path(), &format!("[\"{backbone}\"]"), r#"["fixed:24"]"#);
        let e = err(&tempo(&["eval", "--config", &cfg, "--out", out]));
        assert!(e.contains(want), "{backbone}: {e}");
    }
    // No attention map: Auto-Horizon is refused before any episode runs, naming what is missing.
    let cfg = config(tmp.path(), r#"["planner"]"#, r#"["fixed:24", "auto-horizon"]"#);
    let e = err(&tempo(&["eval", "--config", &cfg, "--out", out]));
    assert!(e.contains("attention"), "{e}");
    // A monitor that asks for the planner's (non-existent) features is refused.
    let cfg = config(tmp.path(), r#"["planner"]"#, r#"["fixed:24", "tempowam"]"#);
    std::fs::write(
        &cfg,
        std::fs::read_to_string(&cfg).unwrap().replace("source = \"own\"", "source = \"shared\""),
    )
    .unwrap();
    let e = err(&tempo(&["eval", "--config", &cfg, "--out", out]));
    assert!(e.contains("the planner returns no features"), "{e}");
}
