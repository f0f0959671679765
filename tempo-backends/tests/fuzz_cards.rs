//! Fuzzing of the files that describe models and monitors: model cards, monitor cards and
//! calibration files. Arbitrary bytes and mutated committed files give a typed error or a valid
//! value, never a panic (case counts are bounded to keep the test command fast).

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use tempo_backends::{Calibration, ModelCard, MonitorCard};
use tempo_core::testing::fuzz::mutate;

const CASES: u32 = 96;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// `bytes` as `file` in a folder of its own, loaded with `load`.
fn load_as<T>(
    file: &str,
    bytes: &[u8],
    load: impl Fn(&Path) -> tempo_core::Result<T>,
) -> tempo_core::Result<T> {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(file), bytes).unwrap();
    load(dir.path())
}

fn check_model_card(bytes: &[u8]) {
    if let Ok(card) = load_as("card.json", bytes, |d| ModelCard::load(d)) {
        assert!(card.horizon >= 1 && card.action_dim >= 1, "a loaded card is a usable one");
    }
}

fn check_monitor_card(bytes: &[u8]) {
    let _ = load_as("monitor.json", bytes, |d| MonitorCard::load(d));
}

fn check_calibration(bytes: &[u8]) {
    let card = MonitorCard::load(fixture("rpm")).unwrap();
    if let Ok(cal) =
        load_as("calibration.json", bytes, |d| Calibration::load(&d.join("calibration.json"), &card))
    {
        assert!(cal.tasks.values().all(|t| t.kappa.is_finite() && t.kappa > 0.0 && t.t_bar > 0.0));
        let _ = cal.kappa_table();
    }
}

/// A calibration file of the fixture monitor, as `tempo monitor calibrate` writes one.
fn valid_calibration() -> Vec<u8> {
    let card = MonitorCard::load(fixture("rpm")).unwrap();
    format!(
        r#"{{"format": "tempowam-calibration/1", "monitor": "{}", "monitor_sha256": "{}", "horizon": 32, "n_p": {}, "source": "shared", "datasets": ["runs/demos/clean"], "tasks": {{"reach": {{"instruction": "reach", "t_bar": 11.0, "episodes": 3, "kappa": 0.95, "kappa_ep_range": [0.9, 1.0]}}}}}}"#,
        card.name,
        card.hash(),
        card.n_p
    )
    .into_bytes()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn arbitrary_bytes_are_refused_or_valid(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        check_model_card(&bytes);
        check_monitor_card(&bytes);
        check_calibration(&bytes);
    }

    #[test]
    fn mutated_committed_cards_are_refused_or_valid(seed in any::<u64>()) {
        for family in ["fastwam", "motus", "fastwam-image"] {
            check_model_card(&mutate(&std::fs::read(fixture(family).join("card.json")).unwrap(), seed));
        }
        for monitor in ["rpm", "rpm-lstm"] {
            check_monitor_card(&mutate(&std::fs::read(fixture(monitor).join("monitor.json")).unwrap(), seed));
        }
    }

    #[test]
    fn mutated_calibrations_are_refused_or_valid(seed in any::<u64>()) {
        check_calibration(&mutate(&valid_calibration(), seed));
    }
}

#[test]
fn the_calibration_the_fuzz_cases_start_from_is_valid() {
    let card = MonitorCard::load(fixture("rpm")).unwrap();
    let cal = load_as("calibration.json", &valid_calibration(), |d| {
        Calibration::load(&d.join("calibration.json"), &card)
    });
    assert!(cal.is_ok(), "{cal:?}");
}
