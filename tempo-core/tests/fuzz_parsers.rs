//! Fuzzing of the files tempo-core reads: the scheme-constant TOML, `delta'` books, `kappa_task`
//! tables and episode reports. Arbitrary bytes and mutated valid documents give a typed error or
//! a valid value, never a panic (case counts are bounded to keep the test command fast).

use proptest::prelude::*;
use tempo_core::testing::fuzz::mutate;
use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
use tempo_core::{Config, DeltaBook, EpisodeReport, Executor, KappaTable, TempoConfig};

const CASES: u32 = 96;

fn valid_config() -> Vec<u8> {
    let mut cfg = Config::default();
    cfg.tempo.n_p = 8;
    cfg.to_toml().into_bytes()
}

fn valid_report() -> Vec<u8> {
    let mut env = ToyEnv::new(ToyTask::Traverse, "randomized");
    let model = MockWam::for_env(&env);
    let scheme = TempoConfig::default()
        .build(Box::new(env.oracle()), KappaTable::default(), tempo_core::SharedDeltaBook::in_memory())
        .unwrap();
    let mut exec = Executor::builder(Box::new(model)).scheme(Box::new(scheme)).build().unwrap();
    serde_json::to_vec(&exec.run_episode(&mut env, 3).unwrap()).unwrap()
}

/// A `delta'` book or `kappa_task` table read from `bytes` through its file.
fn through_a_file<T>(
    bytes: &[u8],
    load: impl Fn(&std::path::Path) -> tempo_core::Result<T>,
) -> tempo_core::Result<T> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("file.json");
    std::fs::write(&path, bytes).unwrap();
    load(&path)
}

fn check_config(bytes: &[u8]) {
    if let Ok(cfg) = Config::from_toml(&String::from_utf8_lossy(bytes), "fuzz") {
        assert!(cfg.validate().is_ok(), "from_toml returned an invalid config");
    }
}

fn check_delta(bytes: &[u8]) {
    if let Ok(book) = through_a_file(bytes, DeltaBook::load) {
        for e in book.tasks.values() {
            assert!(e.delta.is_finite() && e.delta > 0.0 && (0.0..=1.0).contains(&e.s_hat), "{e:?}");
        }
    }
}

fn check_kappa(bytes: &[u8]) {
    if let Ok(table) = through_a_file(bytes, KappaTable::load) {
        assert!(table.tasks.values().all(|k| k.is_finite() && *k > 0.0));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn arbitrary_bytes_are_refused_or_valid(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        check_config(&bytes);
        check_delta(&bytes);
        check_kappa(&bytes);
        let _ = serde_json::from_slice::<EpisodeReport>(&bytes);
    }

    #[test]
    fn mutated_configs_are_refused_or_valid(seed in any::<u64>()) {
        check_config(&mutate(&valid_config(), seed));
    }

    #[test]
    fn mutated_books_and_tables_are_refused_or_valid(seed in any::<u64>()) {
        let book = br#"{"tasks": {"reach": {"delta": 0.8, "s_hat": 0.95, "episodes": 3}, "push": {"delta": 1.0, "s_hat": 0.5, "episodes": 12}}}"#;
        check_delta(&mutate(book, seed));
        let table = br#"{"tasks": {"reach": 0.93, "push": 1.07}}"#;
        check_kappa(&mutate(table, seed));
    }

    #[test]
    fn mutated_episode_reports_are_refused_or_read(seed in any::<u64>()) {
        let _ = serde_json::from_slice::<EpisodeReport>(&mutate(&valid_report(), seed));
    }
}
