//! Matrix-vector products `y = W x + b` at batch 1, with the weights stored at a precision and the
//! CPU's vector instructions picked at run time.
//!
//! - `fp32`: the trained weights; fused multiply-adds over 16 (AVX-512) or 8 (AVX2) lanes.
//! - `bf16`: each weight rounded to bfloat16 (round to nearest even) and widened back to `f32` as it
//!   is loaded; the products and sums stay `f32`, so only the weights lose precision.
//! - `int8`: each row's weights as `round(w / s_row)` with `s_row = max |w_row| / 127`; `x` as
//!   16-bit integers `round(x / s_x)` with `s_x = max |x| / 32767` per product; the products summed
//!   exactly in 32-bit integers (AVX-512 VNNI's `vpdpwssd`, AVX2's `vpmaddwd`), then scaled back by
//!   `s_row * s_x`. The 16-bit `x` adds an error of at most `s_x / 2` per value, which is 1/256 of
//!   what the 8-bit weights' rounding allows: the error is the weights'.
//!
//! Rows are stored padded with zeros to a multiple of [`PAD`] columns, so every kernel runs whole
//! vectors. A matrix of fewer than 8 columns (the action encoder's input projection, `A = 5`)
//! is stored transposed in `f32` at every precision and applied column by column: padding it would
//! multiply its work several times over, and it is 0.2% of the weights. A matrix of fewer than 8
//! rows (the head's last layer, one row) stays `f32` too: its rounding goes straight into its few
//! outputs instead of averaging out over the many inputs of a next layer. On the shipped monitor's
//! held-out demonstrations (not the evaluation's seeds), `int8` with the head's last layer in `f32`
//! decides as `fp32` on 99.1% of the decisions, and on 97.2% with it in `int8` (its 704 weights share
//! one scale there).
//!
//! Every path gives the same products up to `f32` rounding (the portable one, for CPUs without
//! AVX2 and FMA or not x86-64, sums in another order); the tests compare each one the CPU has with
//! the portable path and with hand-computed products.

use crate::rpm::Precision;

/// Columns each stored row is padded to a multiple of (one AVX-512 register of 16-bit values).
pub const PAD: usize = 32;

/// Matrices with fewer columns are stored transposed and applied column by column, and matrices
/// with fewer rows in `f32`, at every precision.
const NARROW: usize = 8;

/// The vector instructions the kernels use, as detected on this CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// AVX-512 (F, BW, VL) with FMA, and VNNI for the 8-bit products.
    Avx512Vnni,
    /// AVX-512 (F, BW, VL) with FMA, no VNNI: 8-bit products through AVX2's `vpmaddwd`.
    Avx512,
    /// AVX2 with FMA.
    Avx2,
    /// No vector instructions beyond the target's baseline: plain loops.
    Portable,
}

impl Isa {
    /// The best set this CPU has.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
            let avx512 = avx2
                && is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512bw")
                && is_x86_feature_detected!("avx512vl");
            if avx512 && is_x86_feature_detected!("avx512vnni") {
                return Isa::Avx512Vnni;
            }
            if avx512 {
                return Isa::Avx512;
            }
            if avx2 {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// Every set this CPU can run, best first (always ending with [`Isa::Portable`]).
    pub fn available() -> Vec<Isa> {
        let all = [Isa::Avx512Vnni, Isa::Avx512, Isa::Avx2, Isa::Portable];
        let best = all.iter().position(|&i| i == Isa::detect()).expect("detect returns one of them");
        all[best..].to_vec()
    }

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512Vnni => "avx512-vnni",
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Portable => "portable",
        }
    }
}

/// The stored weights of one matrix.
#[derive(Debug, Clone)]
enum Weights {
    /// Rows of `stride` values.
    F32(Vec<f32>),
    /// Rows of `stride` bfloat16 bit patterns.
    Bf16(Vec<u16>),
    /// Rows of `stride` 8-bit values and one scale per row.
    Int8 { q: Vec<i8>, scale: Vec<f32> },
    /// Fewer than [`NARROW`] columns: the transpose, `cols` rows of `rows` values, in `f32`.
    Narrow(Vec<f32>),
}

/// A weight matrix `[rows, cols]` (PyTorch's `Linear.weight` layout) with its bias.
#[derive(Debug, Clone)]
pub struct Matrix {
    rows: usize,
    cols: usize,
    stride: usize,
    weights: Weights,
    bias: Vec<f32>,
}

/// `x` rounded to bfloat16, to nearest even (finite inputs).
pub fn to_bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    let round = 0x7fff + ((bits >> 16) & 1);
    (bits.wrapping_add(round) >> 16) as u16
}

/// A bfloat16 bit pattern as `f32` (exact).
pub fn from_bf16(b: u16) -> f32 {
    f32::from_bits((b as u32) << 16)
}

/// The symmetric scale that maps `max |v|` to `levels` (1 for an all-zero vector).
#[inline(always)]
fn scale_of(v: &[f32], levels: f32) -> f32 {
    // 16 independent maxima, so that the loop vectorises
    let mut lanes = [0.0f32; 16];
    let chunks = v.chunks_exact(16);
    let tail = chunks.remainder().iter().fold(0.0f32, |a, &x| a.max(x.abs()));
    for c in chunks {
        for (l, &x) in lanes.iter_mut().zip(c) {
            *l = l.max(x.abs());
        }
    }
    let m = lanes.iter().fold(tail, |a, &l| a.max(l));
    if m > 0.0 { m / levels } else { 1.0 }
}

impl Matrix {
    /// `w` (`rows * cols` values, row-major) and `bias` (`rows` values) stored at `precision`.
    pub fn new(w: &[f32], rows: usize, cols: usize, bias: Vec<f32>, precision: Precision) -> Matrix {
        assert_eq!(w.len(), rows * cols, "a [{rows}, {cols}] matrix");
        assert_eq!(bias.len(), rows, "one bias per row");
        let stride = cols.next_multiple_of(PAD);
        let padded = || {
            let mut out = Vec::with_capacity(rows * stride);
            for row in w.chunks_exact(cols) {
                out.extend_from_slice(row);
                out.resize(out.len() + stride - cols, 0.0);
            }
            out
        };
        // Fewer than NARROW rows: the few outputs keep full precision (see the module's docs).
        let precision = if rows < NARROW { Precision::Fp32 } else { precision };
        let weights = if cols < NARROW {
            let mut t = vec![0.0; rows * cols];
            for (r, row) in w.chunks_exact(cols).enumerate() {
                for (c, &v) in row.iter().enumerate() {
                    t[c * rows + r] = v;
                }
            }
            Weights::Narrow(t)
        } else {
            match precision {
                Precision::Fp32 => Weights::F32(padded()),
                Precision::Bf16 => Weights::Bf16(padded().into_iter().map(to_bf16).collect()),
                Precision::Int8 => {
                    let mut q = Vec::with_capacity(rows * stride);
                    let mut scale = Vec::with_capacity(rows);
                    for row in w.chunks_exact(cols) {
                        let s = scale_of(row, 127.0);
                        q.extend(row.iter().map(|&v| (v / s).round().clamp(-127.0, 127.0) as i8));
                        q.resize(q.len() + stride - cols, 0);
                        scale.push(s);
                    }
                    Weights::Int8 { q, scale }
                }
            }
        };
        Matrix { rows, cols, stride, weights, bias }
    }

    /// The bias alone: `W 0 + b`.
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }

    /// `y = W x + b` on `isa` (`x`: `cols` values, `y`: `rows` values); `scratch` holds the padded
    /// input between calls.
    pub fn apply(&self, isa: Isa, scratch: &mut Scratch, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), self.cols, "input of a [{}, {}] matrix", self.rows, self.cols);
        assert_eq!(y.len(), self.rows, "output of a [{}, {}] matrix", self.rows, self.cols);
        y.copy_from_slice(&self.bias);
        if let Weights::Narrow(t) = &self.weights {
            for (&xc, col) in x.iter().zip(t.chunks_exact(self.rows)) {
                for (v, &w) in y.iter_mut().zip(col) {
                    *v += w * xc;
                }
            }
            return;
        }
        let Scratch { xf, xq } = scratch;
        xf.clear();
        xf.extend_from_slice(x);
        xf.resize(self.stride, 0.0);
        let (rows, stride) = (self.rows, self.stride);
        match &self.weights {
            Weights::F32(w) => simd::f32_rows(isa, w, rows, stride, xf, y),
            Weights::Bf16(w) => simd::bf16_rows(isa, w, rows, stride, xf, y),
            Weights::Int8 { q, scale } => {
                let s_x = simd::to_i16(isa, xf, xq);
                simd::i8_rows(isa, q, scale, s_x, rows, stride, xq, y);
            }
            Weights::Narrow(_) => unreachable!("applied above"),
        }
    }
}

/// The padded copies of a product's input, kept between products so that none allocates.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    xf: Vec<f32>,
    xq: Vec<i16>,
}

/// The kernels, one per instruction set; each adds `W x` (rows of `stride`, a multiple of [`PAD`])
/// to `y`, which holds the bias.
#[allow(unsafe_code)]
mod simd {
    use super::{Isa, from_bf16};

    /// A weight type's portable product of one row with `x`.
    fn row_dot<T: Copy>(row: &[T], x: &[f32], widen: impl Fn(T) -> f32) -> f32 {
        let mut lanes = [0.0f32; 16];
        for (w, xs) in row.chunks_exact(16).zip(x.chunks_exact(16)) {
            for l in 0..16 {
                lanes[l] += widen(w[l]) * xs[l];
            }
        }
        lanes.iter().sum()
    }

    pub fn f32_rows(isa: Isa, w: &[f32], rows: usize, stride: usize, x: &[f32], y: &mut [f32]) {
        check(w.len(), rows, stride, x.len(), y.len());
        match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `isa` came from `Isa::detect` (or `Isa::available`), which checked that this
            // CPU has the instructions; the slices' lengths were checked above.
            Isa::Avx512Vnni | Isa::Avx512 => unsafe { x86::rows512::<f32>(w, rows, stride, x, y) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Isa::Avx2 => unsafe { x86::rows256::<f32>(w, rows, stride, x, y) },
            _ => {
                for (v, row) in y.iter_mut().zip(w.chunks_exact(stride)) {
                    *v += row_dot(row, x, |w| w);
                }
            }
        }
    }

    pub fn bf16_rows(isa: Isa, w: &[u16], rows: usize, stride: usize, x: &[f32], y: &mut [f32]) {
        check(w.len(), rows, stride, x.len(), y.len());
        match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as in `f32_rows`.
            Isa::Avx512Vnni | Isa::Avx512 => unsafe { x86::rows512::<u16>(w, rows, stride, x, y) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as in `f32_rows`.
            Isa::Avx2 => unsafe { x86::rows256::<u16>(w, rows, stride, x, y) },
            _ => {
                for (v, row) in y.iter_mut().zip(w.chunks_exact(stride)) {
                    *v += row_dot(row, x, from_bf16);
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub fn i8_rows(
        isa: Isa,
        q: &[i8],
        scale: &[f32],
        s_x: f32,
        rows: usize,
        stride: usize,
        xq: &[i16],
        y: &mut [f32],
    ) {
        check(q.len(), rows, stride, xq.len(), y.len());
        assert_eq!(scale.len(), rows);
        // Exact integer sums: at most 127 * 32767 = 4.2e6 per product, so an i32 lane holds the sum
        // of 516 products; the vector kernels flush their lanes to f32 every 64 products per lane.
        match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as in `f32_rows`.
            Isa::Avx512Vnni => unsafe { x86::i8_rows_vnni(q, rows, stride, xq, y, scale, s_x) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as in `f32_rows`.
            Isa::Avx512 | Isa::Avx2 => unsafe { x86::i8_rows_avx2(q, rows, stride, xq, y, scale, s_x) },
            _ => {
                for ((v, row), s) in y.iter_mut().zip(q.chunks_exact(stride)).zip(scale) {
                    let dot: i64 = row.iter().zip(xq).map(|(&w, &x)| w as i64 * x as i64).sum();
                    *v += dot as f32 * (s * s_x);
                }
            }
        }
    }

    /// `xq = round(x / s_x)` (to nearest even) with `s_x = max |x| / 32767`; returns `s_x`.
    pub fn to_i16(isa: Isa, x: &[f32], xq: &mut Vec<i16>) -> f32 {
        xq.resize(x.len(), 0);
        match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as in `f32_rows`.
            Isa::Avx512Vnni | Isa::Avx512 => unsafe { x86::to_i16_512(x, xq) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as in `f32_rows`.
            Isa::Avx2 => unsafe { x86::to_i16_256(x, xq) },
            _ => to_i16_any(x, xq),
        }
    }

    /// [`to_i16`] in plain code, inlined into each instruction set's wrapper to be vectorised there.
    #[inline(always)]
    pub(super) fn to_i16_any(x: &[f32], xq: &mut [i16]) -> f32 {
        let s_x = super::scale_of(x, 32767.0);
        let inv = 1.0 / s_x;
        for (q, &v) in xq.iter_mut().zip(x) {
            *q = (v * inv).round_ties_even() as i16;
        }
        s_x
    }

    fn check(w: usize, rows: usize, stride: usize, x: usize, y: usize) {
        assert!(stride.is_multiple_of(super::PAD) && w == rows * stride && x == stride && y == rows);
    }

    #[cfg(target_arch = "x86_64")]
    mod x86 {
        use std::arch::x86_64::*;

        /// Steps of a row's 8-bit product summed in i32 lanes before a flush to f32: each step adds
        /// 2 products of at most 127 * 32767 to a lane, so 32 steps add 64, below the 516 a lane
        /// holds.
        const FLUSH: usize = 32;

        /// A register of f32 lanes. The kernels are generic over it and inlined into the wrappers
        /// at the end, whose `target_feature` enables the instructions.
        pub trait Lanes: Copy {
            /// f32 lanes.
            const N: usize;
            unsafe fn zero() -> Self;
            unsafe fn load(p: *const f32) -> Self;
            /// `a * b + c`.
            unsafe fn fma(a: Self, b: Self, c: Self) -> Self;
            unsafe fn add(a: Self, b: Self) -> Self;
            unsafe fn sum(self) -> f32;
        }

        /// A weight type widened to f32 lanes as it loads.
        pub trait Widen<V: Lanes>: Copy {
            unsafe fn load(p: *const Self) -> V;
        }

        /// i32 lanes that sum products of 8-bit weights with 16-bit inputs exactly.
        pub trait Dot<V: Lanes>: Copy {
            /// Columns one step takes.
            const STEP: usize;
            unsafe fn zero() -> Self;
            /// Adds the products of the `STEP` weights at `w` with the `STEP` inputs at `x`.
            unsafe fn dot(self, w: *const i8, x: *const i16) -> Self;
            unsafe fn to_f32(self) -> V;
        }

        impl Lanes for __m512 {
            const N: usize = 16;
            #[inline(always)]
            unsafe fn zero() -> Self {
                unsafe { _mm512_setzero_ps() }
            }
            #[inline(always)]
            unsafe fn load(p: *const f32) -> Self {
                unsafe { _mm512_loadu_ps(p) }
            }
            #[inline(always)]
            unsafe fn fma(a: Self, b: Self, c: Self) -> Self {
                unsafe { _mm512_fmadd_ps(a, b, c) }
            }
            #[inline(always)]
            unsafe fn add(a: Self, b: Self) -> Self {
                unsafe { _mm512_add_ps(a, b) }
            }
            #[inline(always)]
            unsafe fn sum(self) -> f32 {
                unsafe { _mm512_reduce_add_ps(self) }
            }
        }

        impl Lanes for __m256 {
            const N: usize = 8;
            #[inline(always)]
            unsafe fn zero() -> Self {
                unsafe { _mm256_setzero_ps() }
            }
            #[inline(always)]
            unsafe fn load(p: *const f32) -> Self {
                unsafe { _mm256_loadu_ps(p) }
            }
            #[inline(always)]
            unsafe fn fma(a: Self, b: Self, c: Self) -> Self {
                unsafe { _mm256_fmadd_ps(a, b, c) }
            }
            #[inline(always)]
            unsafe fn add(a: Self, b: Self) -> Self {
                unsafe { _mm256_add_ps(a, b) }
            }
            #[inline(always)]
            unsafe fn sum(self) -> f32 {
                unsafe {
                    let s = _mm_add_ps(_mm256_castps256_ps128(self), _mm256_extractf128_ps(self, 1));
                    let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
                    _mm_cvtss_f32(_mm_add_ss(s, _mm_shuffle_ps(s, s, 1)))
                }
            }
        }

        impl<V: Lanes> Widen<V> for f32 {
            #[inline(always)]
            unsafe fn load(p: *const f32) -> V {
                unsafe { V::load(p) }
            }
        }

        // A bf16 value is the high half of its f32.
        impl Widen<__m512> for u16 {
            #[inline(always)]
            unsafe fn load(p: *const u16) -> __m512 {
                unsafe {
                    let h = _mm256_loadu_si256(p as *const __m256i);
                    _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(h), 16))
                }
            }
        }

        impl Widen<__m256> for u16 {
            #[inline(always)]
            unsafe fn load(p: *const u16) -> __m256 {
                unsafe {
                    let h = _mm_loadu_si128(p as *const __m128i);
                    _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_cvtepu16_epi32(h), 16))
                }
            }
        }

        /// AVX-512 VNNI: 32 columns a step, `vpdpwssd`.
        #[derive(Clone, Copy)]
        pub struct Vnni(__m512i);

        impl Dot<__m512> for Vnni {
            const STEP: usize = 32;
            #[inline(always)]
            unsafe fn zero() -> Self {
                Vnni(unsafe { _mm512_setzero_si512() })
            }
            #[inline(always)]
            unsafe fn dot(self, w: *const i8, x: *const i16) -> Self {
                unsafe {
                    let w = _mm512_cvtepi8_epi16(_mm256_loadu_si256(w as *const __m256i));
                    Vnni(_mm512_dpwssd_epi32(self.0, w, _mm512_loadu_si512(x as *const __m512i)))
                }
            }
            #[inline(always)]
            unsafe fn to_f32(self) -> __m512 {
                unsafe { _mm512_cvtepi32_ps(self.0) }
            }
        }

        /// AVX2: 16 columns a step, `vpmaddwd` and an add.
        #[derive(Clone, Copy)]
        pub struct Madd(__m256i);

        impl Dot<__m256> for Madd {
            const STEP: usize = 16;
            #[inline(always)]
            unsafe fn zero() -> Self {
                Madd(unsafe { _mm256_setzero_si256() })
            }
            #[inline(always)]
            unsafe fn dot(self, w: *const i8, x: *const i16) -> Self {
                unsafe {
                    let w = _mm256_cvtepi8_epi16(_mm_loadu_si128(w as *const __m128i));
                    let x = _mm256_loadu_si256(x as *const __m256i);
                    Madd(_mm256_add_epi32(self.0, _mm256_madd_epi16(w, x)))
                }
            }
            #[inline(always)]
            unsafe fn to_f32(self) -> __m256 {
                unsafe { _mm256_cvtepi32_ps(self.0) }
            }
        }

        /// `y += W x` on f32 lanes: four rows at a time share each load of `x`; a last group of
        /// fewer rows runs alone. The caller checked the lengths (`stride` a multiple of 32).
        #[inline(always)]
        unsafe fn rows<V: Lanes, T: Widen<V>>(w: &[T], rows: usize, stride: usize, x: &[f32], y: &mut [f32]) {
            let (wp, xp) = (w.as_ptr(), x.as_ptr());
            let mut r = 0;
            while r < rows {
                let n = (rows - r).min(4);
                let mut acc = [unsafe { V::zero() }; 4];
                let mut c = 0;
                while c < stride {
                    // SAFETY: r + k < rows and c + N <= stride: inside `w` and `x`.
                    unsafe {
                        let xv = V::load(xp.add(c));
                        for (k, a) in acc.iter_mut().enumerate().take(n) {
                            *a = V::fma(T::load(wp.add((r + k) * stride + c)), xv, *a);
                        }
                    }
                    c += V::N;
                }
                for (k, a) in acc.iter().enumerate().take(n) {
                    y[r + k] += unsafe { a.sum() };
                }
                r += n;
            }
        }

        /// `y += s_row s_x (Q xq)` in exact integer sums, flushed to f32 lanes every [`FLUSH`]
        /// steps; four rows at a time, as [`rows`].
        #[inline(always)]
        #[allow(clippy::too_many_arguments)]
        unsafe fn i8_rows<V: Lanes, D: Dot<V>>(
            q: &[i8],
            rows: usize,
            stride: usize,
            xq: &[i16],
            y: &mut [f32],
            scale: &[f32],
            s_x: f32,
        ) {
            let (wp, xp) = (q.as_ptr(), xq.as_ptr());
            let mut r = 0;
            while r < rows {
                let n = (rows - r).min(4);
                let mut tot = [unsafe { V::zero() }; 4];
                let mut c0 = 0;
                while c0 < stride {
                    let end = (c0 + FLUSH * D::STEP).min(stride);
                    let mut acc = [unsafe { D::zero() }; 4];
                    let mut c = c0;
                    while c < end {
                        // SAFETY: r + k < rows and c + STEP <= stride: inside `q` and `xq`.
                        for (k, a) in acc.iter_mut().enumerate().take(n) {
                            *a = unsafe { a.dot(wp.add((r + k) * stride + c), xp.add(c)) };
                        }
                        c += D::STEP;
                    }
                    for (t, a) in tot.iter_mut().zip(&acc).take(n) {
                        *t = unsafe { V::add(*t, a.to_f32()) };
                    }
                    c0 = end;
                }
                for (k, t) in tot.iter().enumerate().take(n) {
                    y[r + k] += unsafe { t.sum() } * (scale[r + k] * s_x);
                }
                r += n;
            }
        }

        #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
        pub unsafe fn rows512<T: Widen<__m512>>(
            w: &[T],
            rows: usize,
            stride: usize,
            x: &[f32],
            y: &mut [f32],
        ) {
            unsafe { self::rows::<__m512, T>(w, rows, stride, x, y) }
        }

        #[target_feature(enable = "avx2,fma")]
        pub unsafe fn rows256<T: Widen<__m256>>(
            w: &[T],
            rows: usize,
            stride: usize,
            x: &[f32],
            y: &mut [f32],
        ) {
            unsafe { self::rows::<__m256, T>(w, rows, stride, x, y) }
        }

        #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma,avx512vnni")]
        pub unsafe fn i8_rows_vnni(
            q: &[i8],
            rows: usize,
            stride: usize,
            xq: &[i16],
            y: &mut [f32],
            scale: &[f32],
            s_x: f32,
        ) {
            unsafe { i8_rows::<__m512, Vnni>(q, rows, stride, xq, y, scale, s_x) }
        }

        #[target_feature(enable = "avx2,fma")]
        pub unsafe fn i8_rows_avx2(
            q: &[i8],
            rows: usize,
            stride: usize,
            xq: &[i16],
            y: &mut [f32],
            scale: &[f32],
            s_x: f32,
        ) {
            unsafe { i8_rows::<__m256, Madd>(q, rows, stride, xq, y, scale, s_x) }
        }

        #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
        pub fn to_i16_512(x: &[f32], xq: &mut [i16]) -> f32 {
            super::to_i16_any(x, xq)
        }

        #[target_feature(enable = "avx2,fma")]
        pub fn to_i16_256(x: &[f32], xq: &mut [i16]) -> f32 {
            super::to_i16_any(x, xq)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn apply(m: &Matrix, isa: Isa, x: &[f32]) -> Vec<f32> {
        let mut y = vec![0.0; m.rows];
        m.apply(isa, &mut Scratch::default(), x, &mut y);
        y
    }

    #[test]
    fn bf16_rounds_to_nearest_even() {
        // 1 + 2^-8 lies halfway between bf16's 1 and 1 + 2^-7: it goes to the even 1.
        assert_eq!(from_bf16(to_bf16(1.0 + 1.0 / 256.0)), 1.0);
        // 1 + 3 * 2^-8 lies halfway between 1 + 2^-7 and 1 + 2^-6: it goes to the even 1 + 2^-6.
        assert_eq!(from_bf16(to_bf16(1.0 + 3.0 / 256.0)), 1.0 + 1.0 / 64.0);
        assert_eq!(from_bf16(to_bf16(-2.5)), -2.5);
        // 0.1 is 0x3dcc_cccd: the dropped half 0xcccd is over halfway, so it rounds up to 0x3dcd.
        assert_eq!(to_bf16(0.1), 0x3dcd);
        assert_eq!(from_bf16(0x3dcd), f32::from_bits(0x3dcd_0000));
    }

    #[test]
    fn hand_computed_products_at_every_precision_on_every_isa() {
        // [8, 40]: row 0 is 0.5 everywhere, row 1 is c / 40 at column c, row 2 is -1 at column 39,
        // rows 3..8 are zeros.
        let (rows, cols) = (8, 40);
        let mut w = vec![0.0; rows * cols];
        for c in 0..cols {
            w[c] = 0.5;
            w[cols + c] = c as f32 / 40.0;
        }
        w[2 * cols + 39] = -1.0;
        let x: Vec<f32> = vec![1.0; cols];
        // Row sums: 20; (0 + 1 + ... + 39) / 40 = 19.5; -1; 0; plus biases 1, 2, 3, 0.
        let want = [21.0, 21.5, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        for p in Precision::ALL {
            let m = Matrix::new(&w, rows, cols, [vec![1.0, 2.0, 3.0], vec![0.0; 5]].concat(), p);
            for isa in Isa::available() {
                let y = apply(&m, isa, &x);
                // bf16 keeps c / 40 to 8 bits (relative error <= 2^-9 each); int8 rounds row 1 to
                // steps of 39 / 40 / 127 (error <= half a step each, 40 of them).
                let tol = match p {
                    Precision::Fp32 => 1e-5,
                    Precision::Bf16 => 19.5 / 512.0,
                    Precision::Int8 => 40.0 * 0.5 * (39.0 / 40.0 / 127.0),
                };
                for (g, w) in y.iter().zip(want) {
                    assert!((g - w).abs() <= tol, "{p} {isa:?}: {y:?} vs {want:?}");
                }
            }
        }
    }

    #[test]
    fn int8_stores_each_row_as_multiples_of_its_scale() {
        // 8 rows of [1.27, -0.635, 0.01] x 11 have scale 0.01: codes 127, -64 (-63.5 rounds away
        // from 0), 1.
        let m = Matrix::new(&[1.27, -0.635, 0.01].repeat(88), 8, 33, vec![0.0; 8], Precision::Int8);
        let Weights::Int8 { q, scale } = &m.weights else { panic!("int8") };
        assert!((scale[0] - 0.01).abs() < 1e-7);
        assert_eq!(&q[..3], &[127, -64, 1]);
        assert_eq!(q.len(), 8 * 64, "padded to 64 columns");
        // x = 2 e_0: the product is exactly twice the first weight as stored, 127 * 0.01.
        let mut x = vec![0.0; 33];
        x[0] = 2.0;
        for isa in Isa::available() {
            assert!((apply(&m, isa, &x)[0] - 2.54).abs() < 1e-5, "{isa:?}");
        }
        // Fewer than 8 rows stay f32 at every precision.
        for p in Precision::ALL {
            let m = Matrix::new(&[0.1; 7 * 40], 7, 40, vec![0.0; 7], p);
            assert!(matches!(m.weights, Weights::F32(_)), "{p}");
        }
    }

    #[test]
    fn narrow_matrices_are_exact_and_every_isa_agrees_with_the_portable_path() {
        let m = Matrix::new(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3, vec![0.5, -0.5], Precision::Int8);
        assert_eq!(apply(&m, Isa::detect(), &[1.0, 0.0, -1.0]), [-1.5, -2.5]);
        // Wide matrices of awkward sizes: 11 rows (groups of 4, 4 and 3), 100 columns (padded to
        // 128), on every ISA against the portable path.
        let (rows, cols) = (11, 100);
        let w: Vec<f32> = (0..rows * cols).map(|i| ((i * 37 % 101) as f32 / 50.0 - 1.0) * 0.3).collect();
        let x: Vec<f32> = (0..cols).map(|i| ((i * 13 % 29) as f32 / 14.0 - 1.0) * 2.0).collect();
        for p in Precision::ALL {
            let m = Matrix::new(&w, rows, cols, vec![0.25; rows], p);
            let base = apply(&m, Isa::Portable, &x);
            for isa in Isa::available() {
                let y = apply(&m, isa, &x);
                for (a, b) in y.iter().zip(&base) {
                    assert!((a - b).abs() <= 1e-4, "{p} {isa:?}: {y:?} vs {base:?}");
                }
            }
        }
    }

    #[test]
    fn int8_sums_past_a_block_without_overflow() {
        // 3000 columns of the largest codes and inputs: 127 * 32767 * 3000 = 1.25e10 overflows an
        // i32 but not the flushed sums.
        let (rows, cols) = (8, 3000);
        let m = Matrix::new(&vec![1.0; rows * cols], rows, cols, vec![0.0; rows], Precision::Int8);
        for isa in Isa::available() {
            let y = apply(&m, isa, &vec![1.0; cols]);
            assert!(y.iter().all(|v| (v - 3000.0).abs() < 1e-2), "{isa:?}: {y:?}");
        }
    }
}
