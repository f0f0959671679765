//! Seeded standard-normal noise for flow-matching heads.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Fills `out` with independent N(0, 1) values drawn from `seed` (Box-Muller over ChaCha8).
///
/// The stream is fixed: the first `k` values do not depend on `out.len()`, so sample 0 of a
/// five-sample call equals the single sample of a one-sample call with the same seed.
pub fn standard_normal(seed: u64, out: &mut [f32]) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for pair in out.chunks_mut(2) {
        // 1 - u lies in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - rng.random::<f64>();
        let (a, b) = tempo_core::normal::box_muller(u1, rng.random());
        pair[0] = a as f32;
        if let Some(second) = pair.get_mut(1) {
            *second = b as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefix_is_independent_of_length_and_seeded() {
        let (mut short, mut long) = (vec![0.0; 10], vec![0.0; 50]);
        standard_normal(3, &mut short);
        standard_normal(3, &mut long);
        assert_eq!(short[..], long[..10]);
        let mut other = vec![0.0; 10];
        standard_normal(4, &mut other);
        assert_ne!(short, other);
    }

    #[test]
    fn moments_are_those_of_a_standard_normal() {
        let mut x = vec![0.0f32; 200_000];
        standard_normal(11, &mut x);
        let n = x.len() as f64;
        let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        // Standard errors: 1/sqrt(n) = 0.0022 for the mean, sqrt(2/n) = 0.0032 for the variance.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "variance {var}");
        assert!(x.iter().all(|v| v.is_finite()));
    }
}
