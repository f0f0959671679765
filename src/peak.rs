//! The arithmetic floor of a call on this machine: one core's rate of fp32 multiply-adds, measured
//! with the widest fused multiply-add it has on accumulators held in registers (no loads), in
//! rounds between the calls it bounds. No kernel can multiply-add faster, so `MACs / rate` is the
//! least time a call of that many multiply-adds can take, whatever its bytes.

use std::time::Instant;

use tempo_core::quantile::nearest_rank;

/// Independent accumulators: enough to cover the latency of a multiply-add on every core we know
/// (4 cycles, 2 per cycle).
const ACCS: usize = 12;

/// Multiply-adds one pass runs per accumulator.
const ITERS: usize = 20_000;

/// Rates of several rounds.
#[derive(Debug, Default)]
pub struct Peak {
    rounds: Vec<f64>,
}

impl Peak {
    /// One round: the best of `passes` timed passes, as multiply-adds per second.
    pub fn round(&mut self, passes: usize) {
        let (lanes, pass): (usize, fn() -> f32) = pass_of_this_cpu();
        let best = (0..passes.max(1))
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(pass());
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min);
        self.rounds.push((ACCS * ITERS * lanes) as f64 / best);
    }

    /// `(median round, best round)` in multiply-adds per second.
    pub fn rate(&self) -> (f64, f64) {
        let mut r = self.rounds.clone();
        r.sort_by(f64::total_cmp);
        (nearest_rank(&r, 0.5), r.last().copied().unwrap_or(f64::NAN))
    }

    /// The instruction set the passes use.
    pub fn isa() -> &'static str {
        match pass_of_this_cpu().0 {
            16 => "avx512f",
            8 => "avx2+fma",
            _ => "scalar",
        }
    }
}

/// The widest pass this CPU runs: (f32 lanes per multiply-add, the pass).
fn pass_of_this_cpu() -> (usize, fn() -> f32) {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma") {
            return (16, x86::pass512);
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            return (8, x86::pass256);
        }
    }
    (1, scalar_pass)
}

/// `ACCS` chains of `a <- a * m + c` (plain multiply and add where the target has no FMA).
fn scalar_pass() -> f32 {
    let mut acc = [1.0f32; ACCS];
    let (m, c) = (std::hint::black_box(0.999_9), std::hint::black_box(1e-4));
    for _ in 0..ITERS {
        for a in &mut acc {
            *a = *a * m + c;
        }
    }
    acc.iter().sum()
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use std::arch::x86_64::*;

    use super::{ACCS, ITERS};

    pub fn pass512() -> f32 {
        // SAFETY: chosen only when the CPU reports AVX-512F and FMA.
        unsafe { fma512() }
    }

    pub fn pass256() -> f32 {
        // SAFETY: chosen only when the CPU reports AVX2 and FMA.
        unsafe { fma256() }
    }

    #[target_feature(enable = "avx512f,fma")]
    fn fma512() -> f32 {
        let (m, c) = (_mm512_set1_ps(std::hint::black_box(0.999_9)), _mm512_set1_ps(1e-4));
        let mut acc = [_mm512_set1_ps(1.0); ACCS];
        for _ in 0..ITERS {
            for a in &mut acc {
                *a = _mm512_fmadd_ps(*a, m, c);
            }
        }
        acc.iter().map(|&a| _mm512_reduce_add_ps(a)).sum()
    }

    #[target_feature(enable = "avx2,fma")]
    fn fma256() -> f32 {
        let (m, c) = (_mm256_set1_ps(std::hint::black_box(0.999_9)), _mm256_set1_ps(1e-4));
        let mut acc = [_mm256_set1_ps(1.0); ACCS];
        for _ in 0..ITERS {
            for a in &mut acc {
                *a = _mm256_fmadd_ps(*a, m, c);
            }
        }
        let mut out = [0.0f32; 8];
        let mut total = 0.0;
        for a in acc {
            // SAFETY: `out` holds 8 f32.
            unsafe { _mm256_storeu_ps(out.as_mut_ptr(), a) };
            total += out.iter().sum::<f32>();
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pass_computes_the_same_chains_and_rates_are_positive() {
        // a <- 0.9999 a + 1e-4 from 1 stays at 1 (its fixed point) in every lane.
        let want = (ACCS * pass_of_this_cpu().0) as f32;
        assert!((pass_of_this_cpu().1() - want).abs() < 1e-2 * want);
        assert!((scalar_pass() - ACCS as f32).abs() < 1e-2);
        let mut p = Peak::default();
        p.round(2);
        p.round(2);
        let (median, best) = p.rate();
        assert!(median > 0.0 && best >= median, "{median} {best}");
        assert!(["avx512f", "avx2+fma", "scalar"].contains(&Peak::isa()));
    }
}
