//! The physical floor of a call on this machine: buffers the size of the weights a call reads,
//! streamed again and again the way calls follow each other (so each sits in whichever cache level
//! holds it here, as the weights do), measured in rounds between the calls they bound.
//!
//! The same binary's figures move 3x between machines (an AVX-512 Xeon, an AVX2-only EPYC with a
//! 32 MB L3 that holds a monitor's weights), so benches report their latencies as ratios to a floor
//! measured in the same run, never as absolute times alone.

use std::time::Instant;

use tempo_core::quantile::nearest_rank;

/// Independent accumulators of a pass, so that it is bound by the loads, not by the latency of one
/// chain of adds (16 reach about 78 GB/s from L2 on the baseline x86-64 target; more do not help).
const LANES: usize = 16;

/// One timed pass over `buf` (ms).
fn stream_ms(buf: &[f32]) -> f64 {
    let t = Instant::now();
    let mut lanes = [0.0f32; LANES];
    for c in buf.chunks_exact(LANES) {
        for (l, v) in lanes.iter_mut().zip(c) {
            *l += v;
        }
    }
    std::hint::black_box(lanes);
    t.elapsed().as_secs_f64() * 1e3
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    nearest_rank(&v, 0.5)
}

/// Buffers of given sizes (f32 values) and the median pass over each, per round.
pub struct Streams {
    bufs: Vec<Vec<f32>>,
    rounds: Vec<Vec<f64>>,
}

impl Streams {
    /// Buffers of `sizes[i]` f32 values each.
    pub fn new(sizes: &[usize]) -> Self {
        let fill = |n: usize| (0..n).map(|i| (i % 1024) as f32).collect::<Vec<f32>>();
        Streams { bufs: sizes.iter().map(|&n| fill(n)).collect(), rounds: Vec::new() }
    }

    /// One round: `passes` passes over each buffer in turn, back to back (after 5 that warm it up),
    /// as a call reads its weights again and again: a buffer that fits a cache level is read from
    /// it, as the weights it stands for are.
    pub fn round(&mut self, passes: usize) {
        let round = self
            .bufs
            .iter()
            .map(|b| median((0..passes + 5).map(|_| stream_ms(b)).skip(5).collect()))
            .collect();
        self.rounds.push(round);
    }

    /// Rounds measured so far.
    pub fn rounds(&self) -> usize {
        self.rounds.len()
    }

    /// Bytes of buffer `i`.
    pub fn bytes(&self, i: usize) -> usize {
        self.bufs[i].len() * 4
    }

    /// The floor of a call that reads buffer `i` `reads[i]` times: `(median round, best round)`, ms.
    pub fn floor(&self, reads: &[f64]) -> (f64, f64) {
        let per_round: Vec<f64> =
            self.rounds.iter().map(|r| r.iter().zip(reads).map(|(ms, n)| ms * n).sum()).collect();
        let best = per_round.iter().copied().fold(f64::INFINITY, f64::min);
        (median(per_round), best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_floor_adds_the_reads_of_every_buffer_per_round() {
        let mut s = Streams::new(&[1 << 12, 1 << 10]);
        s.rounds = vec![vec![2.0, 0.5], vec![1.0, 0.25], vec![3.0, 1.0]];
        // Per round 1 x 2.0 + 3 x 0.5 = 3.5, 1.75, 6.0: median 3.5, best 1.75.
        assert_eq!(s.floor(&[1.0, 3.0]), (3.5, 1.75));
        assert_eq!(s.floor(&[1.0, 0.0]), (2.0, 1.0));
        assert_eq!(s.bytes(0), 1 << 14);
        s.round(3);
        assert_eq!(s.rounds(), 4);
        assert!(s.rounds[3].iter().all(|ms| ms.is_finite() && *ms >= 0.0));
    }
}
