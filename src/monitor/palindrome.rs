//! `tempo monitor diagnose palindrome`: the paper's appendix construction. Every demonstration is
//! followed by its time-reversed copy and the monitor is trained with the standard labels
//! `u / T_ep` over the doubled length. In the second half the observations retrace the first, so a
//! monitor that reads progress off the observation alone cannot follow the labels; one that also
//! uses its history can. The diagnostic trains a monitor on the palindromes and one on the plain
//! demonstrations with the same settings and reports both held-out correlations per epoch.

use std::path::PathBuf;

use serde::Serialize;
use tempo_backends::rpm::EpochReport;

use super::train::{TrainArgs, run as train};
use crate::output::write_json;
use crate::plot::{Series, line_chart};

/// The result.
#[derive(Debug, Clone, Serialize)]
pub struct PalindromeReport {
    /// The training arguments (plain run; the palindrome run differs only in `palindrome`).
    pub args: TrainArgs,
    /// Per epoch, plain demonstrations.
    pub normal: Vec<EpochReport>,
    /// Per epoch, palindromes.
    pub palindrome: Vec<EpochReport>,
}

/// Trains both monitors under `out/normal` and `out/palindrome`, writes `out/palindrome.json` and
/// `out/palindrome.png`.
pub fn run(args: &TrainArgs) -> anyhow::Result<PalindromeReport> {
    let out: PathBuf = args.out.clone();
    let normal = train(&TrainArgs { out: out.join("normal"), palindrome: false, ..args.clone() })?;
    let pal = train(&TrainArgs { out: out.join("palindrome"), palindrome: true, ..args.clone() })?;
    let report = PalindromeReport { args: args.clone(), normal: normal.epochs, palindrome: pal.epochs };
    write_json(&out.join("palindrome.json"), &report)?;
    let curve = |label: &str, e: &[EpochReport]| Series {
        label: label.into(),
        points: e.iter().map(|r| (r.epoch as f64, r.heldout_corr)).collect(),
        dashed: false,
    };
    line_chart(
        &out.join("palindrome.png"),
        "held-out correlation of v_t with u / T_ep",
        "epoch",
        "Pearson correlation",
        (0.0, 1.02),
        &[curve("demonstrations", &report.normal), curve("palindromes", &report.palindrome)],
    )?;
    Ok(report)
}
