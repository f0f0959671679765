//! 95% intervals of the report's figures: the Wilson score interval of a success rate and the
//! bootstrap percentile interval of a mean (or of a mean of per-task means), from a fixed seed so a
//! report is reproducible byte for byte.

use crate::quantile::linear;

/// The two-sided 95% normal quantile.
pub const Z95: f64 = 1.959964;

/// Resamples of the report's bootstrap intervals.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// Seed of the report's bootstrap intervals (every interval starts from it).
pub const BOOTSTRAP_SEED: u64 = 0x7e3b_0c15_2026_0001;

/// The Wilson score interval of `successes` out of `n` at normal quantile `z`, as fractions in
/// `[0, 1]`; `[0, 1]` when `n` is 0.
///
/// With `p = successes / n`: `(p + z²/2n ± z·sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)`.
pub fn wilson(successes: usize, n: usize, z: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n) = (successes.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let center = (p + z2 / (2.0 * n)) / denom;
    let half = z / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // The bounds are exactly 0 and 1 at the ends; the formula leaves rounding there.
    let lo = if k == 0.0 { 0.0 } else { (center - half).max(0.0) };
    let hi = if k == n { 1.0 } else { (center + half).min(1.0) };
    [lo, hi]
}

/// An interval as the report's tables print it after its figure: ` [lo, hi]` with `prec` decimals.
pub fn format_ci(ci: [f64; 2], prec: usize) -> String {
    format!(" [{:.prec$}, {:.prec$}]", ci[0], ci[1])
}

/// The 95% bootstrap percentile interval of the mean of `values`: `resamples` resamples with
/// replacement from `seed`, the 2.5% and 97.5% quantiles of their means (linear interpolation
/// between order statistics). `None` when `values` is empty.
pub fn bootstrap_mean(values: &[f64], resamples: usize, seed: u64) -> Option<[f64; 2]> {
    bootstrap_mean_of_means(&[values], resamples, seed)
}

/// The 95% bootstrap percentile interval of the mean over groups of each group's mean: every
/// resample draws each non-empty group's values with replacement within the group, takes each
/// group's mean and averages those over the groups (empty groups are left out, as they are of the
/// figure itself). `None` when every group is empty.
pub fn bootstrap_mean_of_means(groups: &[&[f64]], resamples: usize, seed: u64) -> Option<[f64; 2]> {
    let groups: Vec<&[f64]> = groups.iter().copied().filter(|g| !g.is_empty()).collect();
    if groups.is_empty() {
        return None;
    }
    let resamples = resamples.max(1);
    let mut rng = SplitMix64(seed);
    let mut means = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        let mut total = 0.0;
        for g in &groups {
            let mut sum = 0.0;
            for _ in 0..g.len() {
                sum += g[rng.below(g.len())];
            }
            total += sum / g.len() as f64;
        }
        means.push(total / groups.len() as f64);
    }
    means.sort_by(f64::total_cmp);
    Some([linear(&means, 0.025), linear(&means, 0.975)])
}

/// SplitMix64 (Steele, Lea and Flood 2014): a few lines, a fixed stream for a fixed seed on every
/// platform and every version of the dependencies. Every bootstrap of the project draws from it,
/// so a report is reproducible byte for byte.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// An index in `0..n` (multiply-shift; its bias, below n / 2^64, is immaterial here).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: [f64; 2], b: [f64; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12
    }

    #[test]
    fn wilson_by_hand() {
        // p = k/n, d = 1 + z²/n, centre = (p + z²/2n)/d, half = z/d sqrt(p(1-p)/n + z²/4n²), z = 1.959964.
        // 0/10: centre = half = 0.138766..., so [0, 0.27753...].
        let w = wilson(0, 10, Z95);
        assert_eq!(w[0], 0.0);
        assert!(close(w, [0.0, 0.2775328030260577]), "{w:?}");
        // 10/10 mirrors 0/10.
        let w = wilson(10, 10, Z95);
        assert_eq!(w[1], 1.0);
        assert!(close(w, [0.7224671969739421, 1.0]), "{w:?}");
        // 5/10: centre 1/2, half = z/d sqrt(0.025 + z²/400) = 0.263406...
        assert!(close(wilson(5, 10, Z95), [0.2365930890114794, 0.7634069109885206]));
        // 31/50: p = 0.62.
        assert!(close(wilson(31, 50, Z95), [0.4815044682285895, 0.741372107728543]));
        assert_eq!(wilson(0, 0, Z95), [0.0, 1.0]);
    }

    #[test]
    fn wilson_is_symmetric_and_shrinks_with_n() {
        let (a, b) = (wilson(3, 20, Z95), wilson(17, 20, Z95));
        assert!(close(a, [1.0 - b[1], 1.0 - b[0]]));
        let (small, large) = (wilson(5, 10, Z95), wilson(50, 100, Z95));
        assert!(large[1] - large[0] < small[1] - small[0]);
    }

    #[test]
    fn splitmix64_matches_the_reference_stream() {
        // The reference implementation's first outputs from seed 0 (Vigna's splitmix64.c).
        let mut r = SplitMix64(0);
        assert_eq!(r.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(r.next_u64(), 0x6e78_9e6a_a1b9_65f4);
        let mut r = SplitMix64(1);
        assert!((0..1000).all(|_| r.below(3) < 3));
    }

    #[test]
    fn bootstrap_is_deterministic_and_seeded() {
        let v = [1.0, 2.0, 2.0, 3.0, 5.0, 8.0, 13.0];
        let a = bootstrap_mean(&v, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).unwrap();
        assert_eq!(bootstrap_mean(&v, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).unwrap(), a);
        assert_ne!(bootstrap_mean(&v, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED + 1).unwrap(), a);
        assert!(a[0] < a[1]);
    }

    #[test]
    fn bootstrap_of_equal_values_is_that_value() {
        assert_eq!(bootstrap_mean(&[4.0; 9], 500, 3), Some([4.0, 4.0]));
        assert_eq!(bootstrap_mean(&[2.5], 500, 3), Some([2.5, 2.5]));
        assert_eq!(bootstrap_mean(&[], 500, 3), None);
        // Mean of means: two constant groups 2 and 6 give exactly 4.
        assert_eq!(bootstrap_mean_of_means(&[&[2.0; 5], &[6.0; 3], &[]], 500, 3), Some([4.0, 4.0]));
        assert_eq!(bootstrap_mean_of_means(&[&[], &[]], 500, 3), None);
    }

    #[test]
    fn bootstrap_of_two_values_by_hand() {
        // {0, 1}: a resample mean is 0, 1/2 or 1 with probabilities 1/4, 1/2, 1/4, so the 2.5% and
        // 97.5% quantiles of 2000 resamples are 0 and 1.
        assert_eq!(bootstrap_mean(&[0.0, 1.0], BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED), Some([0.0, 1.0]));
        // Mean of means over {0, 1} and the constant {3}: (mean* + 3) / 2, so [1.5, 2].
        assert_eq!(
            bootstrap_mean_of_means(&[&[0.0, 1.0], &[3.0]], BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED),
            Some([1.5, 2.0])
        );
    }

    #[test]
    fn bootstrap_width_follows_the_spread() {
        // Normal-theory half-width of the mean of 40 values 0..39: 1.96 * sd / sqrt(40) = 3.54.
        let v: Vec<f64> = (0..40).map(f64::from).collect();
        let [lo, hi] = bootstrap_mean(&v, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).unwrap();
        let half = (hi - lo) / 2.0;
        assert!((half - 3.54).abs() < 0.5, "{lo} {hi}");
        assert!((lo + hi) / 2.0 > 18.5 && (lo + hi) / 2.0 < 20.5, "{lo} {hi}");
    }

    proptest! {
        #[test]
        fn bootstrap_contains_the_mean(v in proptest::collection::vec(0.0f64..50.0, 1..40), seed in any::<u64>()) {
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let [lo, hi] = bootstrap_mean(&v, 400, seed).unwrap();
            let eps = 1e-9 * (1.0 + mean.abs());
            prop_assert!(lo <= mean + eps && mean <= hi + eps, "{lo} {mean} {hi}");
            prop_assert!(v.iter().cloned().fold(f64::INFINITY, f64::min) <= lo + eps);
            prop_assert!(hi <= v.iter().cloned().fold(f64::NEG_INFINITY, f64::max) + eps);
        }

        #[test]
        fn bootstrap_of_means_contains_the_mean_of_means(
            groups in proptest::collection::vec(proptest::collection::vec(0.0f64..30.0, 0..12), 1..5),
            seed in any::<u64>(),
        ) {
            let slices: Vec<&[f64]> = groups.iter().map(Vec::as_slice).collect();
            let means: Vec<f64> =
                groups.iter().filter(|g| !g.is_empty()).map(|g| g.iter().sum::<f64>() / g.len() as f64).collect();
            let got = bootstrap_mean_of_means(&slices, 400, seed);
            prop_assert_eq!(got.is_none(), means.is_empty());
            if let Some([lo, hi]) = got {
                let m = means.iter().sum::<f64>() / means.len() as f64;
                let eps = 1e-9 * (1.0 + m.abs());
                prop_assert!(lo <= m + eps && m <= hi + eps, "{lo} {m} {hi}");
            }
        }

        #[test]
        fn wilson_contains_the_rate(n in 1usize..500, k in 0usize..500) {
            let k = k.min(n);
            let [lo, hi] = wilson(k, n, Z95);
            let p = k as f64 / n as f64;
            prop_assert!((0.0..=1.0).contains(&lo) && (0.0..=1.0).contains(&hi));
            prop_assert!(lo <= p && p <= hi && lo < hi);
        }
    }
}
