//! Standard normal draws from two uniforms (the Box-Muller transform), so every seeded noise
//! stream of the project is the same formula over its own generator and no distribution crate
//! fixes the stream.

/// The pair `(r cos θ, r sin θ)` with `r = sqrt(-2 ln u1)`, `θ = 2π u2`: two independent N(0, 1)
/// values from `u1` in `(0, 1]` and `u2` in `[0, 1)`.
pub fn box_muller(u1: f64, u2: f64) -> (f64, f64) {
    let r = (-2.0 * u1.ln()).sqrt();
    let theta = std::f64::consts::TAU * u2;
    (r * theta.cos(), r * theta.sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_points() {
        // u1 = 1: r = 0.
        assert_eq!(box_muller(1.0, 0.3), (0.0, 0.0));
        // u1 = e^-2: r = 2; u2 = 0: θ = 0; u2 = 0.25: θ = π/2.
        let (a, b) = box_muller((-2.0f64).exp(), 0.0);
        assert!((a - 2.0).abs() < 1e-12 && b.abs() < 1e-12);
        let (a, b) = box_muller((-2.0f64).exp(), 0.25);
        assert!(a.abs() < 1e-12 && (b - 2.0).abs() < 1e-12);
    }
}
