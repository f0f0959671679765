//! Auto-Horizon ("VLA Knows Its Limits", Wang et al., arXiv 2602.21445): the execution length of each
//! chunk read off the action-to-action self-attention of the action decoder.
//!
//! Each row of the row-normalised attention is a distribution over key actions; its mean is a soft
//! pointer, made monotone with a cumulative max. Rows whose normalised entropy is above the `q`
//! quantile are unreliable. The forward pass stops at the first reliable row where the pointer
//! advances by less than `tau` (`run_len` rows in a row) and gives `N_f = floor(mu[stop]) + 1`; the
//! same pass on the matrix flipped on both axes gives `N_b`. If the two cover the chunk, all `p`
//! actions run, otherwise `N_f`. [`AutoHorizonVariant`] selects the released code's convention for
//! `N_b` and the meet test (the default) or the paper's.
//!
//! This follows the project's BASELINES.md, section 2 (the official selector `bidir_soft_pointer` of
//! hatchetProject/AutoHorizon, `src/openpi/models_pytorch/pi0_pytorch.py`, commit c7504f1), in `f32`
//! and in the same order of operations as that code, so that hard thresholds flip where theirs do.

use serde::{Deserialize, Serialize};

use super::{ChunkContext, ChunkPlan, ExecutionScheme, SchemeNeeds};
use crate::chunk::AttentionMap;
use crate::error::{Error, Result};
use crate::spec::ModelSpec;

/// The `eps` of the reference code (row normalisation and the log clamp); absorbed by `f32` sums near 1.
const EPS: f32 = 1e-12;

/// The cap the reference code puts on the entropy quantile.
const MAX_Q: f32 = 0.999;

/// The 1-key tolerance of the code's meet test `gap <= 1`.
const JOIN_TOL: f32 = 1.0;

/// How the backward horizon `N_b` and the final decision are defined (BASELINES.md 2(b), steps 4-6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AutoHorizonVariant {
    /// The released code (default): `N_b` is a position in original coordinates,
    /// `clamp(floor(p - 1 - mu~[s~]) + 1, 1, p)`, and `e = p` needs both `N_f + N_b >= p` and a row
    /// where the mapped-back backward pointer is at most one key right of the forward one.
    #[default]
    Code,
    /// The paper's equations: `N_b` is the suffix coverage `clamp(floor(mu~[s~]) + 1, 1, p)` and
    /// `e = p` iff `N_f + N_b >= p`; no meet test.
    Paper,
}

/// Constants of Auto-Horizon (defaults from the paper and the released code).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutoHorizonParams {
    /// Plateau threshold `tau` on the pointer increment (0.3).
    pub hold_thr: f32,
    /// Entropy quantile `q` below which rows are reliable (0.9; values above 0.999 act as 0.999).
    pub max_entropy_q: f32,
    /// Consecutive plateau rows needed to stop (1).
    pub run_len: usize,
    /// Code or paper convention for `N_b` and the decision (code).
    pub variant: AutoHorizonVariant,
}

impl Default for AutoHorizonParams {
    fn default() -> Self {
        AutoHorizonParams { hold_thr: 0.3, max_entropy_q: 0.9, run_len: 1, variant: AutoHorizonVariant::Code }
    }
}

impl AutoHorizonParams {
    /// Checks every constant; `prefix` is the config path of this table (`auto_horizon`).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let field = |name: &str| format!("{prefix}.{name}");
        if !(self.hold_thr.is_finite() && self.hold_thr >= 0.0) {
            return Err(Error::config(
                field("hold_thr"),
                format!("= {}: must be finite and >= 0", self.hold_thr),
            ));
        }
        if !(self.max_entropy_q > 0.0 && self.max_entropy_q <= 1.0) {
            return Err(Error::config(
                field("max_entropy_q"),
                format!("= {}: must be in (0, 1] (values above 0.999 act as 0.999)", self.max_entropy_q),
            ));
        }
        if self.run_len == 0 {
            return Err(Error::config(field("run_len"), "= 0: must be >= 1"));
        }
        Ok(())
    }
}

/// The execution length `e` in `1..=p` that Auto-Horizon picks from the `p x p` action attention.
///
/// Never panics: `p = 1` gives 1, all-zero rows count as zero rows (pointer 0, minimal entropy), and
/// out-of-range parameters are clamped (`run_len` to at least 1, `q` to `[0, 0.999]`).
pub fn auto_horizon(att: &AttentionMap, params: &AutoHorizonParams) -> usize {
    let p = att.size();
    if p <= 1 {
        return 1;
    }
    // Step 2: row-normalise.
    let a = normalise_rows(att.as_slice(), p);
    // Step 3: forward pass.
    let fwd = soft_pointer(&a, p, params);
    let n_f = horizon_from(fwd.mu[fwd.stop], p);
    // Step 4: backward pass on the matrix flipped on both axes (a full reversal of the row-major data).
    let flipped: Vec<f32> = a.iter().rev().copied().collect();
    let bwd = soft_pointer(&flipped, p, params);
    let last = (p - 1) as f32;
    match params.variant {
        AutoHorizonVariant::Code => {
            // mu_b[i] = p - 1 - mu~[p - 1 - i]; N_b = floor(mu_b[p - 1 - s~]) + 1.
            let n_b = horizon_from(last - bwd.mu[bwd.stop], p);
            let join = (0..p).any(|i| (last - bwd.mu[p - 1 - i]) - fwd.mu[i] <= JOIN_TOL);
            if n_f + n_b >= p && join { p } else { n_f }
        }
        AutoHorizonVariant::Paper => {
            let n_b = horizon_from(bwd.mu[bwd.stop], p);
            if n_f + n_b >= p { p } else { n_f }
        }
    }
}

/// `A[i][j] = S[i][j] / (sum_j S[i][j] + eps)`, in `f32`.
fn normalise_rows(s: &[f32], p: usize) -> Vec<f32> {
    let mut a = Vec::with_capacity(s.len());
    for row in s.chunks_exact(p) {
        let denom = row.iter().sum::<f32>() + EPS;
        a.extend(row.iter().map(|v| v / denom));
    }
    a
}

/// `clamp(floor(x) + 1, 1, p)` as an index count; NaN gives 1.
fn horizon_from(x: f32, p: usize) -> usize {
    let n = (x.floor() + 1.0).clamp(1.0, p as f32);
    // `as` saturates (NaN -> 0), so the integer clamp keeps the result in 1..=p.
    (n as usize).clamp(1, p)
}

/// One direction of the soft pointer: the monotone pointer and the stop row.
struct Pointer {
    mu: Vec<f32>,
    stop: usize,
}

/// The forward pass `F(A)` of BASELINES.md 2(b) step 3 on a row-normalised `p x p` matrix (`p >= 1`).
fn soft_pointer(a: &[f32], p: usize, params: &AutoHorizonParams) -> Pointer {
    // The reference re-normalises inside the pass ("just in case"); in f32 this is (nearly) a no-op,
    // but it is part of the order of operations we mirror.
    let a = normalise_rows(a, p);
    let raw: Vec<f32> =
        a.chunks_exact(p).map(|row| row.iter().enumerate().map(|(j, v)| v * j as f32).sum()).collect();
    let mu = cumulative_max(&raw);
    let ln_p = (p as f64).ln() as f32;
    let ent: Vec<f32> = a.chunks_exact(p).map(|row| normalised_entropy(row, ln_p)).collect();
    let q = params.max_entropy_q.min(MAX_Q);
    let thr = quantile_linear(&ent, q);
    let hold: Vec<bool> = (0..p)
        .map(|i| {
            let dmu = if i == 0 { mu[0] - 0.0 } else { mu[i] - mu[i - 1] };
            dmu < params.hold_thr && ent[i] <= thr
        })
        .collect();
    let stop = first_run(&hold, params.run_len.max(1)).unwrap_or(p - 1);
    Pointer { mu, stop }
}

/// `m[i] = max_{k <= i} x[k]`.
fn cumulative_max(x: &[f32]) -> Vec<f32> {
    let mut best = f32::NEG_INFINITY;
    x.iter()
        .map(|&v| {
            best = best.max(v);
            best
        })
        .collect()
}

/// `-(1 / ln p) sum_j a ln a` with `a = max(A[i][j], eps)`; 0 when `ln p = 0` (`p = 1`).
fn normalised_entropy(row: &[f32], ln_p: f32) -> f32 {
    if ln_p <= 0.0 {
        return 0.0;
    }
    let s: f32 = row
        .iter()
        .map(|&v| {
            let a = v.max(EPS);
            a * a.ln()
        })
        .sum();
    -s / ln_p
}

/// The `q` quantile with linear interpolation between order statistics (`torch.quantile`'s default),
/// in `f32` as torch computes it: rank `q (n - 1)`, then `lerp` of the two neighbours. Empty input
/// gives NaN, and so does NaN anywhere in the input (as in torch).
fn quantile_linear(values: &[f32], q: f32) -> f32 {
    let n = values.len();
    if n == 0 || values.iter().any(|v| v.is_nan()) {
        return f32::NAN;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f32::total_cmp);
    let q = if q.is_nan() { MAX_Q } else { q.clamp(0.0, 1.0) };
    let rank = q * (n - 1) as f32;
    let below = (rank.floor() as usize).min(n - 1);
    let above = (rank.ceil() as usize).min(n - 1);
    let w = rank - below as f32;
    lerp(sorted[below], sorted[above], w)
}

/// ATen's scalar `lerp`: `a + w (b - a)` for `|w| < 0.5`, else `b - (b - a)(1 - w)`.
fn lerp(a: f32, b: f32, w: f32) -> f32 {
    if w.abs() < 0.5 { a + w * (b - a) } else { b - (b - a) * (1.0 - w) }
}

/// The first `i` where `hold[i..i + run_len]` are all true.
fn first_run(hold: &[bool], run_len: usize) -> Option<usize> {
    let mut count = 0;
    for (i, &h) in hold.iter().enumerate() {
        count = if h { count + 1 } else { 0 };
        if count >= run_len {
            return Some(i + 1 - run_len);
        }
    }
    None
}

/// Auto-Horizon as an execution scheme: every chunk runs its first [`auto_horizon`] actions, then
/// the model is called again (synchronous, no monitoring). Named `auto-horizon`; the model must
/// return the action self-attention map with every chunk.
#[derive(Debug, Clone, Default)]
pub struct AutoHorizonScheme {
    params: AutoHorizonParams,
}

impl AutoHorizonScheme {
    /// A scheme with these constants.
    pub fn new(params: AutoHorizonParams) -> Self {
        AutoHorizonScheme { params }
    }

    /// The constants.
    pub fn params(&self) -> &AutoHorizonParams {
        &self.params
    }
}

impl ExecutionScheme for AutoHorizonScheme {
    fn name(&self) -> &str {
        "auto-horizon"
    }

    fn needs(&self) -> SchemeNeeds {
        SchemeNeeds::attention()
    }

    fn check(&self, spec: &ModelSpec) -> Result<()> {
        self.params.validate("auto_horizon")?;
        self.needs().check(self.name(), spec)
    }

    fn plan_chunk(&mut self, cx: &ChunkContext<'_>) -> Result<ChunkPlan> {
        let att = cx.output.attention.as_ref().ok_or_else(|| Error::Capability {
            scheme: self.name().into(),
            model: "unknown".into(),
            need: "the action self-attention map in every output".into(),
        })?;
        Ok(ChunkPlan::prefix(auto_horizon(att, &self.params)))
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::chunk::{ActionChunk, ChunkOutput};
    use crate::observation::Observation;
    use crate::spec::TaskInfo;

    fn code() -> AutoHorizonParams {
        AutoHorizonParams::default()
    }

    fn paper() -> AutoHorizonParams {
        AutoHorizonParams { variant: AutoHorizonVariant::Paper, ..AutoHorizonParams::default() }
    }

    /// A `p x p` map whose row `i` is one-hot on column `col(i)`.
    fn one_hot(p: usize, col: impl Fn(usize) -> usize) -> AttentionMap {
        let mut w = vec![0.0; p * p];
        for i in 0..p {
            w[i * p + col(i)] = 1.0;
        }
        AttentionMap::new(w, p).unwrap()
    }

    fn both(att: &AttentionMap) -> (usize, usize) {
        (auto_horizon(att, &code()), auto_horizon(att, &paper()))
    }

    #[test]
    fn identity_4() {
        assert_eq!(both(&one_hot(4, |i| i)), (4, 1));
    }

    #[test]
    fn all_rows_on_column_0_4() {
        assert_eq!(both(&one_hot(4, |_| 0)), (1, 4));
    }

    #[test]
    fn two_blocks_6() {
        assert_eq!(both(&one_hot(6, |i| if i < 3 { 0 } else { 5 })), (6, 1));
    }

    #[test]
    fn shifted_diagonal_8() {
        assert_eq!(both(&one_hot(8, |i| (i + 2).min(7))), (8, 8));
    }

    #[test]
    fn size_one_is_one() {
        let att = AttentionMap::new(vec![0.7], 1).unwrap();
        assert_eq!(both(&att), (1, 1));
        assert_eq!(both(&AttentionMap::new(vec![0.0], 1).unwrap()), (1, 1));
    }

    #[test]
    fn quantile_interpolates_linearly() {
        // sorted [1, 2, 3, 4, 10]; q = 0.9 -> rank 3.6 -> 4 + 0.6 * (10 - 4) = 7.6
        let v = [10.0, 2.0, 4.0, 1.0, 3.0];
        assert!((quantile_linear(&v, 0.9) - 7.6).abs() < 1e-5);
        assert_eq!(quantile_linear(&v, 0.0), 1.0);
        assert_eq!(quantile_linear(&v, 1.0), 10.0);
        assert_eq!(quantile_linear(&v, 0.5), 3.0);
        // rank 0.25 * 3 = 0.75 between 0 and 1 of [0, 1, 2, 3]
        assert!((quantile_linear(&[3.0, 0.0, 2.0, 1.0], 0.25) - 0.75).abs() < 1e-6);
        assert_eq!(quantile_linear(&[5.0], 0.9), 5.0);
        assert!(quantile_linear(&[], 0.9).is_nan());
    }

    #[test]
    fn entropy_of_uniform_is_one_and_of_one_hot_is_zero() {
        for p in [2usize, 4, 7, 32] {
            let ln_p = (p as f64).ln() as f32;
            let row = vec![1.0 / p as f32; p];
            assert!((normalised_entropy(&row, ln_p) - 1.0).abs() < 1e-5, "p = {p}");
            let mut hot = vec![0.0; p];
            hot[p / 2] = 1.0;
            let h = normalised_entropy(&hot, ln_p);
            assert!((0.0..1e-9).contains(&h), "p = {p}: {h}");
        }
        assert_eq!(normalised_entropy(&[1.0], 0.0), 0.0);
    }

    #[test]
    fn cumulative_max_never_decreases() {
        assert_eq!(cumulative_max(&[1.0, 0.5, 2.0, 1.5, 3.0]), vec![1.0, 1.0, 2.0, 2.0, 3.0]);
        assert!(cumulative_max(&[]).is_empty());
    }

    #[test]
    fn runs_and_horizons() {
        assert_eq!(first_run(&[false, true, false, true, true], 1), Some(1));
        assert_eq!(first_run(&[false, true, false, true, true], 2), Some(3));
        assert_eq!(first_run(&[true, true], 3), None);
        assert_eq!(horizon_from(2.0, 8), 3);
        assert_eq!(horizon_from(2.99, 8), 3);
        assert_eq!(horizon_from(-0.5, 8), 1);
        assert_eq!(horizon_from(40.0, 8), 8);
        assert_eq!(horizon_from(f32::NAN, 8), 1);
    }

    #[test]
    fn one_hot_rows_stay_on_integers_in_f32() {
        // 1 / (1 + 1e-12) is exactly 1 in f32, so floor(mu) does not drop by one.
        let a = normalise_rows(&[0.0, 0.0, 1.0, 0.0], 4);
        assert_eq!(a[2], 1.0);
    }

    #[test]
    fn longer_runs_stop_later() {
        // Pointer 2, 3, 4, 4, 5, 5, 5, 5: increments 2, 1, 1, 0, 1, 0, 0, 0.
        let cols = [2usize, 3, 4, 4, 5, 5, 5, 5];
        let att = one_hot(8, |i| cols[i]);
        let a = normalise_rows(att.as_slice(), 8);
        let run = |run_len| soft_pointer(&a, 8, &AutoHorizonParams { run_len, ..code() });
        let r1 = run(1);
        assert_eq!(r1.mu, vec![2.0, 3.0, 4.0, 4.0, 5.0, 5.0, 5.0, 5.0]);
        assert_eq!(r1.stop, 3);
        assert_eq!(run(2).stop, 5);
        assert_eq!(run(3).stop, 5);
        assert_eq!(run(4).stop, 7); // no run of 4: the last row
        assert_eq!(run(9).stop, 7); // longer than the chunk
    }

    #[test]
    fn forward_only_branch_and_variants_disagree() {
        // Hand-derived: forward pointer 1, 2, 2, 3, ... stops at row 2 -> N_f = 3. The flipped pointer
        // 4, 4, 4, 4, 4, 5, 5, 6 stops at row 1 with mu~ = 4: code N_b = floor(7 - 4) + 1 = 4
        // (3 + 4 < 8 -> e = N_f = 3), paper N_b = floor(4) + 1 = 5 (3 + 5 >= 8 -> e = 8).
        let cols = [1usize, 2, 2, 3, 3, 3, 3, 3];
        assert_eq!(both(&one_hot(8, |i| cols[i])), (3, 8));
    }

    #[test]
    fn zero_rows_can_fail_the_meet_test() {
        // All rows zero: mu = 0, N_f = 1; code N_b = 4, but mu_b = 3 lies 3 keys right of mu, so there
        // is no join and e = N_f = 1 (without the meet test it would be 4).
        let att = AttentionMap::new(vec![0.0; 16], 4).unwrap();
        assert_eq!(both(&att), (1, 1));
    }

    #[test]
    fn validate_names_field_and_range() {
        assert!(AutoHorizonParams::default().validate("auto_horizon").is_ok());
        let bad = |p: AutoHorizonParams, field: &str, range: &str| {
            let err = p.validate("auto_horizon").unwrap_err().to_string();
            assert!(err.contains(&format!("`auto_horizon.{field}`")), "{err}");
            assert!(err.contains(range), "{err}");
        };
        bad(AutoHorizonParams { hold_thr: -0.1, ..code() }, "hold_thr", ">= 0");
        bad(AutoHorizonParams { hold_thr: f32::NAN, ..code() }, "hold_thr", "finite");
        bad(AutoHorizonParams { max_entropy_q: 0.0, ..code() }, "max_entropy_q", "(0, 1]");
        bad(AutoHorizonParams { max_entropy_q: 1.5, ..code() }, "max_entropy_q", "(0, 1]");
        bad(AutoHorizonParams { max_entropy_q: f32::NAN, ..code() }, "max_entropy_q", "(0, 1]");
        bad(AutoHorizonParams { run_len: 0, ..code() }, "run_len", ">= 1");
        assert!(AutoHorizonParams { max_entropy_q: 1.0, hold_thr: 0.0, ..code() }.validate("x").is_ok());
    }

    #[test]
    fn params_round_trip_through_toml_and_reject_unknown_keys() {
        let p: AutoHorizonParams = toml::from_str("hold_thr = 0.5\nvariant = \"paper\"").unwrap();
        assert_eq!(p, AutoHorizonParams { hold_thr: 0.5, ..paper() });
        let d: AutoHorizonParams = toml::from_str("").unwrap();
        assert_eq!(d, AutoHorizonParams::default());
        assert_eq!(d.variant, AutoHorizonVariant::Code);
        assert!(toml::from_str::<AutoHorizonParams>("hold = 0.5").is_err());
    }

    #[test]
    fn scheme_plans_a_prefix_and_needs_attention() {
        let mut scheme = AutoHorizonScheme::default();
        assert_eq!(scheme.name(), "auto-horizon");
        assert_eq!(scheme.needs(), SchemeNeeds::attention());
        let spec = ModelSpec::new("m", 1, 4, 4);
        assert!(matches!(scheme.check(&spec), Err(Error::Capability { .. })));
        assert!(scheme.check(&spec.clone().with_attention()).is_ok());
        let bad = AutoHorizonScheme::new(AutoHorizonParams { run_len: 0, ..code() });
        assert!(matches!(bad.check(&spec.with_attention()), Err(Error::Config { .. })));

        let obs = Observation::new(vec![0.0], "t", "i");
        let task = TaskInfo::new("t", "i", "clean", 10.0);
        let chunk = ActionChunk::new(vec![0.0; 4], 4, 1).unwrap();
        let plain = ChunkOutput::new(chunk.clone());
        let err = scheme.plan_chunk(&ChunkContext::new(&plain, &obs, &task, 0, 0)).unwrap_err();
        assert!(matches!(err, Error::Capability { .. }), "{err}");
        assert!(err.to_string().contains("auto-horizon"), "{err}");

        let out = ChunkOutput::new(chunk.clone()).with_attention(one_hot(4, |_| 0));
        let plan = scheme.plan_chunk(&ChunkContext::new(&out, &obs, &task, 0, 0)).unwrap();
        assert_eq!(plan, ChunkPlan::prefix(1));
        let out = ChunkOutput::new(chunk).with_attention(one_hot(4, |i| i));
        let plan = scheme.plan_chunk(&ChunkContext::new(&out, &obs, &task, 0, 0)).unwrap();
        assert_eq!(plan, ChunkPlan::prefix(4));
        assert_eq!(plan.slice, None);
    }

    fn matrix() -> impl Strategy<Value = (usize, Vec<f32>)> {
        (1usize..=16).prop_flat_map(|p| {
            let value = prop_oneof![3 => 0.0f32..1.0, 1 => Just(0.0f32), 1 => 0.0f32..1e30];
            // Some rows are all zeros.
            let rows = prop::collection::vec((any::<bool>(), prop::collection::vec(value, p)), p);
            rows.prop_map(move |rows| {
                let w = rows.into_iter().flat_map(|(zero, r)| if zero { vec![0.0; p] } else { r }).collect();
                (p, w)
            })
        })
    }

    proptest! {
        #[test]
        fn result_is_in_range((p, w) in matrix(), q in 0.01f32..=1.0, tau in 0.0f32..3.0, run_len in 1usize..4) {
            let att = AttentionMap::new(w, p).unwrap();
            for variant in [AutoHorizonVariant::Code, AutoHorizonVariant::Paper] {
                let params = AutoHorizonParams { hold_thr: tau, max_entropy_q: q, run_len, variant };
                let e = auto_horizon(&att, &params);
                prop_assert!((1..=p).contains(&e), "e = {} for p = {}", e, p);
            }
        }

        #[test]
        fn huge_and_zero_matrices_do_not_panic(p in 1usize..=16, big in prop::bool::ANY) {
            let v = if big { f32::MAX } else { 0.0 };
            let att = AttentionMap::new(vec![v; p * p], p).unwrap();
            let e = auto_horizon(&att, &code());
            prop_assert!((1..=p).contains(&e));
        }
    }
}
