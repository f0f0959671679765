//! Fuzzing of what `tempo eval` reads: the eval config TOML and `results.jsonl` lines. Arbitrary
//! bytes and mutated valid documents (the committed configs, a real results line) give a typed
//! error or a valid value, never a panic.

use proptest::prelude::*;
use tempo_core::testing::fuzz::mutate;
use tempowam::eval::{EpisodeLine, EvalConfig};

const CASES: u32 = 96;

fn check_config(bytes: &[u8]) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("eval.toml");
    std::fs::write(&path, bytes).unwrap();
    if let Ok(cfg) = EvalConfig::load(&path) {
        // A parsed config either validates or says why; its TOML parses again to the same config.
        let _ = cfg.validate();
        let back: EvalConfig = toml::from_str(&cfg.to_toml()).unwrap();
        assert_eq!(back, cfg);
    }
}

fn committed(name: &str) -> Vec<u8> {
    std::fs::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(name)).unwrap()
}

/// A real `results.jsonl` line: the first episode of the toy under TempoWAM.
fn line() -> &'static [u8] {
    static LINE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    LINE.get_or_init(|| {
        let cfg = EvalConfig { trials: 1, tasks: vec!["traverse".into()], ..EvalConfig::default() };
        let plan = tempowam::eval::EvalPlan::resolve(&cfg).unwrap();
        let dir = tempfile::tempdir().unwrap();
        tempowam::eval::run(&plan, dir.path(), 1, false).unwrap();
        let text = std::fs::read_to_string(tempowam::eval::results_path(dir.path())).unwrap();
        text.lines().find(|l| l.contains("tempowam")).unwrap().as_bytes().to_vec()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn arbitrary_bytes_are_refused_or_valid(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        check_config(&bytes);
        let _ = serde_json::from_slice::<EpisodeLine>(&bytes);
    }

    #[test]
    fn mutated_committed_configs_are_refused_or_valid(seed in any::<u64>()) {
        for name in ["eval-toy.toml", "eval-quick.toml", "eval-full.toml"] {
            check_config(&mutate(&committed(name), seed));
        }
    }

    #[test]
    fn mutated_results_lines_are_refused_or_read(seed in any::<u64>()) {
        let _ = serde_json::from_slice::<EpisodeLine>(&mutate(line(), seed));
    }
}

#[test]
fn the_results_line_of_the_fuzz_cases_is_a_real_record() {
    let line: EpisodeLine = serde_json::from_slice(line()).unwrap();
    assert!(line.report.calls >= 1 && !line.report.decisions.is_empty());
}
