//! Quantiles of sorted samples: the two definitions the project reports with.

/// The `q` quantile of sorted, non-empty `v`, interpolating linearly between order statistics at
/// rank `(n - 1) q` (numpy's default `linear` method).
pub fn linear(v: &[f64], q: f64) -> f64 {
    let pos = (v.len() - 1) as f64 * q;
    let (i, frac) = (pos.floor() as usize, pos - pos.floor());
    match v.get(i + 1) {
        Some(next) if frac > 0.0 => v[i] + (next - v[i]) * frac,
        _ => v[i],
    }
}

/// The `q` quantile of sorted `v` by nearest rank: the order statistic at `round((n - 1) q)`;
/// NaN when `v` is empty. Latency percentiles use it, so a reported p99 is a time that was measured.
pub fn nearest_rank(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_interpolates_between_order_statistics() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(linear(&v, 0.0), 1.0);
        assert_eq!(linear(&v, 1.0), 5.0);
        assert_eq!(linear(&v, 0.5), 3.0);
        // (n-1) q = 4 * 0.025 = 0.1: 1 + 0.1 * (2 - 1).
        assert!((linear(&v, 0.025) - 1.1).abs() < 1e-12);
        assert_eq!(linear(&[7.0], 0.975), 7.0);
        // numpy.quantile([1, 2, 3, 4], [0.01, 0.5, 0.99]) = [1.03, 2.5, 3.97]
        let v = [1.0, 2.0, 3.0, 4.0];
        assert!((linear(&v, 0.01) - 1.03).abs() < 1e-12);
        assert!((linear(&v, 0.5) - 2.5).abs() < 1e-12);
        assert!((linear(&v, 0.99) - 3.97).abs() < 1e-12);
    }

    #[test]
    fn nearest_rank_picks_a_sample() {
        // 11 values 0..=10: ranks 1, 5 and 9; (n-1) q = 9.9 for p99 rounds to the last.
        let v: Vec<f64> = (0..=10).map(f64::from).collect();
        assert_eq!(nearest_rank(&v, 0.1), 1.0);
        assert_eq!(nearest_rank(&v, 0.5), 5.0);
        assert_eq!(nearest_rank(&v, 0.9), 9.0);
        assert_eq!(nearest_rank(&v, 0.99), 10.0);
        // Four values: 3 * 0.5 = 1.5 rounds away from zero, to the third.
        assert_eq!(nearest_rank(&[1.0, 2.0, 3.0, 4.0], 0.5), 3.0);
        assert!(nearest_rank(&[], 0.5).is_nan());
    }
}
