//! `tempo eval` and `tempo report`: results, resume after an interruption, and bad input.

use std::path::PathBuf;

mod common;

use common::{ok, tempo};

fn scratch(name: &str) -> PathBuf {
    common::scratch("eval-cli", name)
}

fn lines(dir: &std::path::Path) -> usize {
    std::fs::read_to_string(dir.join("results.jsonl")).unwrap().lines().count()
}

#[test]
fn eval_writes_results_resumes_and_reports() {
    let dir = scratch("run");
    let d = dir.to_str().unwrap();
    let text = ok(&tempo(&["eval", "--out", d, "--trials", "6", "--threads", "2"]));
    // 3 schemes x 2 tasks x 2 settings x 6 trials.
    assert!(text.contains("72 episodes run, 0 found done"), "{text}");
    assert!(text.contains("| short | tempowam | clean |"), "{text}");
    assert_eq!(lines(&dir), 72);
    for f in [
        "config.toml",
        "summary.md",
        "summary.json",
        "calls_vs_sr_mock_native.png",
        "delta/mock-native-tempowam-clean.json",
    ] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    // Nothing left to do.
    let text = ok(&tempo(&["eval", "--out", d, "--trials", "6"]));
    assert!(text.contains("0 episodes run, 72 found done"), "{text}");
    // An interrupted write: the last line torn in half is dropped and its episode run again.
    let path = dir.join("results.jsonl");
    let full = std::fs::read_to_string(&path).unwrap();
    let cut = full.len() - full.lines().last().unwrap().len() / 2 - 1;
    std::fs::write(&path, &full[..cut]).unwrap();
    let text = ok(&tempo(&["eval", "--out", d, "--trials", "6"]));
    assert!(text.contains("1 episodes run, 71 found done"), "{text}");
    assert_eq!(lines(&dir), 72);
    // The report comes from the results alone.
    let before = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    std::fs::remove_file(dir.join("summary.md")).unwrap();
    ok(&tempo(&["report", d]));
    assert_eq!(std::fs::read_to_string(dir.join("summary.md")).unwrap(), before);
    // Another config in the same folder is refused.
    let out = tempo(&["eval", "--out", d, "--trials", "7"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("holds results of another config"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_eval_configs_say_what_is_wrong() {
    let dir = scratch("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("backbones = [\"no/such/model\"]\n", "neither `mock`, a key of `models`"),
        ("backbones = [\"mock\"]\nruntimes = [\"ort\"]\n", "runs on runtime `native` only"),
        ("schemes = [\"fixed:0\"]\n", "tempowam, aac or auto-horizon"),
        ("trails = 3\n", "trails"),
        ("seed = 1000001\n", "overlap"),
        ("schemes = [\"auto-horizon\"]\n", "attention"),
        ("tasks = [\"juggle\"]\n", "traverse, thread"),
        // A model that reads 32x32 images: a build without the renderer cannot feed it, and one
        // with it renders 64x64.
        (
            "backbones = [\"tempo-backends/tests/fixtures/fastwam-image\"]\nruntimes = [\"ort\"]\ntasks = [\"reach\"]\n",
            if cfg!(feature = "renderer") {
                "reads 32x32 images, but TempoBench renders 64x64"
            } else {
                "reads 32x32 camera images: rebuild with `--features renderer`"
            },
        ),
    ];
    for (i, (toml, want)) in cases.iter().enumerate() {
        let cfg = dir.join(format!("c{i}.toml"));
        std::fs::write(&cfg, toml).unwrap();
        let out_dir = dir.join(format!("out{i}"));
        let out = tempo(&[
            "eval",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--trials",
            "1",
        ]);
        assert!(!out.status.success(), "{toml}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{toml}: {err}");
    }
    let out = tempo(&["report", dir.join("nothing").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("run `tempo eval` first"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn eval_benchmark_writes_json() {
    let dir = scratch("bench");
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("eval.json");
    let text = ok(&tempo(&["bench", "eval", "--episodes", "40", "--json", json.to_str().unwrap()]));
    assert!(text.contains("| tempowam |"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let schemes = v["schemes"].as_array().unwrap();
    assert_eq!(schemes.len(), 2);
    for s in schemes {
        let total = ["model_share", "env_share", "scheme_share", "executor_share"]
            .iter()
            .map(|k| s[k].as_f64().unwrap())
            .sum::<f64>();
        assert!((total - 1.0).abs() < 1e-9, "{s}");
        assert!(s["episodes_per_s_2_workers"].as_f64().unwrap() > 0.0);
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn the_documented_example_config_is_valid() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs/eval-toy.toml");
    let cfg = tempowam::eval::EvalConfig::load(&path).expect("configs/eval-toy.toml loads");
    assert_eq!(cfg.core.aac.translation, [0, 1]);
    assert!(cfg.core.aac.gripper.is_empty());
    let defaults = tempowam::eval::EvalConfig::default();
    assert_eq!(cfg.core.tempo, defaults.core.tempo, "the file documents the defaults");
    assert_eq!(cfg.models, defaults.models);
    assert_eq!(cfg.monitors, defaults.monitors);
    assert_eq!(cfg.intra_threads, defaults.intra_threads);
    for name in ["eval-quick.toml", "eval-full.toml", "eval-ablation.toml"] {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs").join(name);
        tempowam::eval::EvalConfig::load(&path).unwrap_or_else(|e| panic!("configs/{name}: {e:#}"));
    }
}
