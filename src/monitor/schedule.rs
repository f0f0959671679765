//! Where a deployment asks the monitor: the decision points of an episode under TempoWAM's
//! execution (DESIGN.md section 3), used to build training sequences and calibration runs from
//! demonstrations.

use rand::{Rng, RngExt};

/// One decision: index `t`, taken at step `u` about a slice of `n_t` actions, in the chunk that was
/// requested at step `chunk_start`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecisionPoint {
    /// Decision index within the episode.
    pub t: usize,
    /// Steps executed before the decision.
    pub u: usize,
    /// Candidate slice length.
    pub n_t: usize,
    /// Step at which the current chunk was requested (its observation gives shared features).
    pub chunk_start: usize,
}

impl DecisionPoint {
    /// The training label: progress after the slice, `min(u + n_t, len) / len`.
    pub fn label(&self, len: usize) -> f32 {
        (self.u + self.n_t).min(len) as f32 / len as f32
    }
}

/// The decision points of an episode of `len` steps: each chunk of `horizon` actions runs `n_p`
/// unconditionally, then asks about slices of `min(n_p, remaining)`; each decision replans with
/// probability `p_replan` (its slice does not run, a new chunk starts at the same step), so the
/// spacings cover what a deployment produces: slices of `n_p`, shorter tails, and the extra `n_p`
/// after a replan. `p_replan = 0` is the every-slice-accepted schedule of offline calibration.
pub fn schedule(
    len: usize,
    horizon: usize,
    n_p: usize,
    p_replan: f64,
    rng: &mut impl Rng,
) -> Vec<DecisionPoint> {
    assert!(n_p >= 1 && n_p < horizon, "need 1 <= n_p < horizon");
    let mut points = Vec::new();
    let mut u = 0;
    while u < len {
        let chunk_start = u;
        u += n_p;
        let mut rem = horizon - n_p;
        while rem > 0 && u < len {
            let n_t = n_p.min(rem);
            points.push(DecisionPoint { t: points.len(), u, n_t, chunk_start });
            if p_replan > 0.0 && rng.random_bool(p_replan) {
                break;
            }
            u += n_t;
            rem -= n_t;
        }
    }
    points
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn accepted_slices_tile_each_chunk_after_its_prefix() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        // H = 32, n_p = 10: chunk 0 runs 0..10, decides at 10 (10), 20 (10), 30 (2); chunk 1 at 32
        // runs 32..42, decides at 42 (10), 52 (10) and stops at len 60.
        let p = schedule(60, 32, 10, 0.0, &mut rng);
        let got: Vec<(usize, usize, usize)> = p.iter().map(|d| (d.u, d.n_t, d.chunk_start)).collect();
        assert_eq!(got, [(10, 10, 0), (20, 10, 0), (30, 2, 0), (42, 10, 32), (52, 10, 32)]);
        assert_eq!(p.iter().map(|d| d.t).collect::<Vec<_>>(), [0, 1, 2, 3, 4]);
        assert_eq!(p[4].label(60), 1.0);
        assert!((p[0].label(60) - 20.0 / 60.0).abs() < 1e-7);
    }

    #[test]
    fn a_replan_starts_a_chunk_at_the_same_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        // Every decision replans: decide at 10 (chunk 0), then chunk at 10 runs 10..20, decide at 20...
        let p = schedule(45, 32, 10, 1.0, &mut rng);
        let got: Vec<(usize, usize)> = p.iter().map(|d| (d.u, d.chunk_start)).collect();
        assert_eq!(got, [(10, 0), (20, 10), (30, 20), (40, 30)]);
    }

    #[test]
    fn the_motus_horizon_gives_one_short_slice_per_chunk() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let p = schedule(40, 16, 10, 0.0, &mut rng);
        let got: Vec<(usize, usize)> = p.iter().map(|d| (d.u, d.n_t)).collect();
        assert_eq!(got, [(10, 6), (26, 6)]);
    }
}
