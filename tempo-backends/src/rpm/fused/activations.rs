//! The recurrent cells' gate updates with a vectorisable `exp`: `sigmoid(x) = 1 / (1 + e^-x)` and
//! `tanh(x) = 1 - 2 / (e^{2x} + 1)`, over whole gate vectors.
//!
//! `exp` is Cephes' `expf`: `e^x = 2^k e^r` with `k = round(x / ln 2)`, `|r| <= ln 2 / 2`, and a
//! degree-7 polynomial for `e^r` (relative error about 1e-7 over the clamped range `[-87, 88]`). It
//! uses plain multiplies and adds (no `mul_add`, which would be a library call without FMA), so every
//! instruction set computes the same values; the wrappers only let the compiler vectorise the loops.

use super::kernels::Isa;

/// `e^x`, clamped to `[-87, 88]` (finite for every finite or infinite `x`).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // round to nearest by the 1.5 * 2^23 trick (no library call on any target)
    let k = (x * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
    let r = x - k * 0.693_359_4 + k * 2.121_944_4e-4;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 0.166_666_65)
        * r
        + 0.5;
    let e = p * r * r + r + 1.0;
    e * f32::from_bits(((k as i32 + 127) << 23) as u32)
}

/// `1 / (1 + e^-x)`.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh(x)`.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
}

/// PyTorch's GRU update (gates r, z, n in that order in `gi = W_ih x + b_ih`, `gh = W_hh h + b_hh`):
/// `h <- (1 - z) n + z h` with `r = s(gi_r + gh_r)`, `z = s(gi_z + gh_z)`,
/// `n = tanh(gi_n + r gh_n)`.
pub fn gru(isa: Isa, gi: &[f32], gh: &[f32], h: &mut [f32]) {
    let d = h.len();
    assert!(gi.len() == 3 * d && gh.len() == 3 * d, "GRU gates of 3 x {d}");
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512Vnni | Isa::Avx512 => {
            #[allow(unsafe_code)]
            // SAFETY: `isa` was detected on this CPU (see `kernels::Isa::detect`).
            unsafe {
                gru512(gi, gh, h)
            }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            #[allow(unsafe_code)]
            // SAFETY: as above.
            unsafe {
                gru256(gi, gh, h)
            }
        }
        _ => gru_any(gi, gh, h),
    }
}

#[inline(always)]
fn gru_any(gi: &[f32], gh: &[f32], h: &mut [f32]) {
    let d = h.len();
    let (gi_r, gi_z, gi_n) = (&gi[..d], &gi[d..2 * d], &gi[2 * d..]);
    let (gh_r, gh_z, gh_n) = (&gh[..d], &gh[d..2 * d], &gh[2 * d..]);
    for j in 0..d {
        let r = sigmoid(gi_r[j] + gh_r[j]);
        let z = sigmoid(gi_z[j] + gh_z[j]);
        let n = tanh(gi_n[j] + r * gh_n[j]);
        h[j] = (1.0 - z) * n + z * h[j];
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
fn gru512(gi: &[f32], gh: &[f32], h: &mut [f32]) {
    gru_any(gi, gh, h)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn gru256(gi: &[f32], gh: &[f32], h: &mut [f32]) {
    gru_any(gi, gh, h)
}

/// PyTorch's LSTM update (gates i, f, g, o in `g = W_ih x + b_ih + W_hh h + b_hh`):
/// `c <- s(f) c + s(i) tanh(g)`, `h <- s(o) tanh(c)`.
pub fn lstm(g: &[f32], h: &mut [f32], c: &mut [f32]) {
    let d = h.len();
    assert!(g.len() == 4 * d && c.len() == d, "LSTM gates of 4 x {d}");
    for j in 0..d {
        let (i, f, gg, o) = (sigmoid(g[j]), sigmoid(g[d + j]), tanh(g[2 * d + j]), sigmoid(g[3 * d + j]));
        c[j] = f * c[j] + i * gg;
        h[j] = o * tanh(c[j]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_sigmoid_and_tanh_match_the_library_to_a_few_ulp() {
        let mut worst = (0.0f64, 0.0f64, 0.0f64);
        for i in -8000..=8000 {
            let x = i as f32 / 100.0;
            let e = exp(x) as f64;
            let want = (x as f64).exp();
            worst.0 = worst.0.max(((e - want) / want).abs());
            worst.1 = worst.1.max((sigmoid(x) as f64 - 1.0 / (1.0 + (-x as f64).exp())).abs());
            worst.2 = worst.2.max((tanh(x) as f64 - (x as f64).tanh()).abs());
        }
        assert!(worst.0 < 3e-7 && worst.1 < 2e-7 && worst.2 < 3e-7, "{worst:?}");
        // Hand values, and the clamp: no NaN or infinity however large the input.
        assert_eq!(exp(0.0), 1.0);
        assert!((exp(1.0) - std::f32::consts::E).abs() < 1e-6);
        assert_eq!(sigmoid(0.0), 0.5);
        assert_eq!(tanh(0.0), 0.0);
        assert!(exp(1e30).is_finite() && exp(-1e30) > 0.0);
        assert!((0.0..1e-37).contains(&sigmoid(-1e30)));
        assert_eq!((sigmoid(1e30), tanh(1e30), tanh(-1e30)), (1.0, 1.0, -1.0));
    }

    #[test]
    fn gru_update_by_hand_and_on_every_isa() {
        // d = 1, all pre-activations 0: r = z = 1/2, n = tanh(0) = 0, h <- 0.5 * 0 + 0.5 * h.
        let mut h = [0.8];
        gru(Isa::Portable, &[0.0; 3], &[0.0; 3], &mut h);
        assert_eq!(h, [0.4]);
        let d = 37;
        let gi: Vec<f32> = (0..3 * d).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
        let gh: Vec<f32> = (0..3 * d).map(|i| (i as f32 * 0.91).cos() * 2.0).collect();
        let h0: Vec<f32> = (0..d).map(|i| (i as f32 * 0.13).sin()).collect();
        let mut base = h0.clone();
        gru(Isa::Portable, &gi, &gh, &mut base);
        for isa in Isa::available() {
            let mut h = h0.clone();
            gru(isa, &gi, &gh, &mut h);
            let diff = h.iter().zip(&base).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(diff <= 1e-6, "{isa:?}: {diff:e}");
        }
    }

    #[test]
    fn lstm_update_by_hand() {
        // Pre-activations 0: i = f = o = 1/2, g = 0: c <- c / 2, h <- tanh(c / 2) / 2.
        let (mut h, mut c) = ([0.0], [1.0]);
        lstm(&[0.0; 4], &mut h, &mut c);
        assert_eq!(c, [0.5]);
        assert!((h[0] - 0.5f32.tanh() / 2.0).abs() < 1e-7);
    }
}
