//! bfloat16-stored matrices for inference: conversion, and the matrix-vector product `y = W x` with `W`
//! stored as bf16 (half the bytes of f32, so half the time of a bandwidth-bound batch-1 product).
//!
//! bf16 is the top half of an f32 (1 sign, 8 exponent, 7 mantissa bits): widening is a 16-bit shift, and
//! narrowing ([`to_bf16`]) rounds to nearest, ties to even, keeping NaN a NaN.
//!
//! # The product
//! [`gemv_bf16`]: `y[r] = sum_p W[r, p] x[p]` with `W` row-major `rows x cols` (leading dimension `ldw`) and
//! `x` **also in bf16** (the caller narrows its activations once per call with [`to_bf16`]). Every product
//! `W[r,p] x[p]` of two bf16 values is exact in f32 (8-bit x 8-bit significands), so all paths compute the
//! same exact terms and differ only in the order of their f32 sums:
//! * [`Bf16Path::Avx512Bf16`]: `vdpbf16ps` (AVX512_BF16) takes 32 bf16 pairs per instruction and adds each
//!   pair's two products into one of 16 f32 lanes. Four rows at a time share each load of `x`.
//! * [`Bf16Path::Avx512`], [`Bf16Path::Avx2`]: widen 16 / 8 bf16 to f32 by a shift, then FMA (CPUs without
//!   AVX512_BF16). Four rows at a time.
//! * [`Bf16Path::Scalar`]: the oracle, one sequential f32 sum per row.
//!
//! The path is chosen once ([`bf16_path`]): the best the CPU has, or the one `PHASEWISE_ISA` names
//! (`scalar`, `avx2`; `avx512` takes `vdpbf16ps` when the CPU has it). Rows are split over threads like the
//! f32 gemv ([`crate::par`]), above [`crate::par::GEMV_PAR_MIN_BYTES`] of matrix.

use crate::{par, Isa, Par};
use std::sync::OnceLock;

/// A path of [`gemv_bf16`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Bf16Path {
    Scalar,
    Avx2,
    Avx512,
    /// AVX-512F + BW + BF16: `vdpbf16ps`.
    Avx512Bf16,
}

impl Bf16Path {
    pub fn name(self) -> &'static str {
        match self {
            Bf16Path::Scalar => "scalar",
            Bf16Path::Avx2 => "avx2",
            Bf16Path::Avx512 => "avx512",
            Bf16Path::Avx512Bf16 => "avx512bf16",
        }
    }

    pub fn available(self) -> bool {
        match self {
            Bf16Path::Scalar => true,
            Bf16Path::Avx2 => Isa::Avx2.available(),
            Bf16Path::Avx512 => Isa::Avx512.available(),
            #[cfg(target_arch = "x86_64")]
            Bf16Path::Avx512Bf16 => {
                Isa::Avx512.available()
                    && is_x86_feature_detected!("avx512bw")
                    && is_x86_feature_detected!("avx512bf16")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Bf16Path::Avx512Bf16 => false,
        }
    }

    /// Every path, best first.
    pub const ALL: [Bf16Path; 4] = [Bf16Path::Avx512Bf16, Bf16Path::Avx512, Bf16Path::Avx2, Bf16Path::Scalar];

    /// The paths this CPU runs, best first.
    pub fn available_paths() -> Vec<Bf16Path> {
        Self::ALL.into_iter().filter(|p| p.available()).collect()
    }
}

static SELECTED: OnceLock<Bf16Path> = OnceLock::new();

/// The path [`gemv_bf16`] takes: the best available one at or below [`crate::isa()`] (which honours
/// `PHASEWISE_ISA`).
pub fn bf16_path() -> Bf16Path {
    *SELECTED.get_or_init(|| match crate::isa() {
        Isa::Scalar => Bf16Path::Scalar,
        Isa::Avx2 => Bf16Path::Avx2,
        Isa::Avx512 if Bf16Path::Avx512Bf16.available() => Bf16Path::Avx512Bf16,
        Isa::Avx512 => Bf16Path::Avx512,
    })
}

/// f32 -> bf16, round to nearest, ties to even; NaN stays a (quiet) NaN.
#[inline]
pub fn f32_to_bf16(v: f32) -> u16 {
    let b = v.to_bits();
    if v.is_nan() {
        return ((b >> 16) | 0x40) as u16;
    }
    let round = 0x7FFF + ((b >> 16) & 1);
    (b.wrapping_add(round) >> 16) as u16
}

/// bf16 -> f32 (exact).
#[inline]
pub fn bf16_to_f32(v: u16) -> f32 {
    f32::from_bits((v as u32) << 16)
}

/// Narrow `x` into `out` (equal lengths).
pub fn to_bf16(x: &[f32], out: &mut [u16]) {
    assert_eq!(x.len(), out.len(), "to_bf16: {} floats into {} halves", x.len(), out.len());
    for (o, &v) in out.iter_mut().zip(x) {
        *o = f32_to_bf16(v);
    }
}

/// Widen `x` into `out` (equal lengths).
pub fn from_bf16(x: &[u16], out: &mut [f32]) {
    assert_eq!(x.len(), out.len(), "from_bf16: {} halves into {} floats", x.len(), out.len());
    for (o, &v) in out.iter_mut().zip(x) {
        *o = bf16_to_f32(v);
    }
}

/// `y = W x` with bf16 `W (rows, cols)` (leading dimension `ldw`) and bf16 `x (cols)`, f32 `y (rows)`, on
/// [`bf16_path`]. Panics if a slice is too short for the shape.
#[allow(clippy::too_many_arguments)]
pub fn gemv_bf16(par: Par, rows: usize, cols: usize, w: &[u16], ldw: usize, x: &[u16], y: &mut [f32]) {
    gemv_bf16_path(bf16_path(), par, rows, cols, w, ldw, x, y)
}

/// [`gemv_bf16`] on a named path (panics if the CPU lacks it).
#[allow(clippy::too_many_arguments)]
pub fn gemv_bf16_path(
    path: Bf16Path, par: Par, rows: usize, cols: usize, w: &[u16], ldw: usize, x: &[u16], y: &mut [f32],
) {
    assert!(path.available(), "gemv_bf16: the CPU does not support the {} path", path.name());
    assert!(
        x.len() >= cols && y.len() >= rows,
        "gemv_bf16: x has {} (need {cols}), y has {} (need {rows})",
        x.len(),
        y.len()
    );
    assert!(
        rows == 0 || cols == 0 || (ldw >= cols && w.len() >= (rows - 1) * ldw + cols),
        "gemv_bf16: W too short for {rows} x {cols}, ld {ldw}"
    );
    if rows == 0 {
        return;
    }
    if cols == 0 {
        y[..rows].fill(0.0);
        return;
    }
    let threads = par::threads_for(par, (rows * cols * 2) as f64, par::GEMV_PAR_MIN_BYTES as f64, rows / 16);
    let (yp, wp, xp) = (Ptr(y.as_mut_ptr() as usize), Ptr(w.as_ptr() as usize), Ptr(x.as_ptr() as usize));
    par::for_each_part(threads, |t| {
        let (yp, wp, xp) = (yp, wp, xp);
        let r = par::split_aligned(rows, threads, 4, t);
        if r.is_empty() {
            return;
        }
        // Disjoint rows of y per part; the asserts above cover every row and column read.
        unsafe {
            let (w0, y0) = ((wp.0 as *const u16).add(r.start * ldw), (yp.0 as *mut f32).add(r.start));
            rows_on(path, r.len(), cols, w0, ldw, xp.0 as *const u16, y0);
        }
    });
}

/// An address that may cross threads (the parts it is used for are disjoint).
#[derive(Clone, Copy)]
struct Ptr(usize);

unsafe fn rows_on(path: Bf16Path, rows: usize, cols: usize, w: *const u16, ldw: usize, x: *const u16, y: *mut f32) {
    match path {
        #[cfg(target_arch = "x86_64")]
        Bf16Path::Avx512Bf16 => x86::rows_dpbf16(rows, cols, w, ldw, x, y),
        #[cfg(target_arch = "x86_64")]
        Bf16Path::Avx512 => x86::rows_avx512(rows, cols, w, ldw, x, y),
        #[cfg(target_arch = "x86_64")]
        Bf16Path::Avx2 => x86::rows_avx2(rows, cols, w, ldw, x, y),
        _ => rows_scalar(rows, cols, w, ldw, x, y),
    }
}

/// The oracle: one sequential f32 sum per row.
unsafe fn rows_scalar(rows: usize, cols: usize, w: *const u16, ldw: usize, x: *const u16, y: *mut f32) {
    for r in 0..rows {
        let wr = w.add(r * ldw);
        let mut acc = 0.0f32;
        for p in 0..cols {
            acc += bf16_to_f32(*wr.add(p)) * bf16_to_f32(*x.add(p));
        }
        *y.add(r) = acc;
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::bf16_to_f32;
    use crate::simd::{Avx2, Avx512, Simd};
    use std::arch::x86_64::*;

    /// The scalar sum of one row's tail `p0..cols` (the vector loops leave fewer than one vector).
    #[inline(always)]
    unsafe fn tail(wr: *const u16, x: *const u16, p0: usize, cols: usize) -> f32 {
        let mut acc = 0.0f32;
        for p in p0..cols {
            acc += bf16_to_f32(*wr.add(p)) * bf16_to_f32(*x.add(p));
        }
        acc
    }

    /// One vector width of the row kernels: `N` bf16 of a row loaded as an operand, two operands multiplied
    /// into an f32 accumulator, an accumulator summed. Every method inlines into the `#[target_feature]` entry
    /// points below, so each path compiles to its own straight-line loops.
    trait Lanes: Copy {
        /// bf16 per step.
        const N: usize;
        /// A loaded operand.
        type X: Copy;
        /// An accumulator of f32 lanes.
        type Acc: Copy;
        unsafe fn zero() -> Self::Acc;
        unsafe fn load(p: *const u16) -> Self::X;
        /// `acc + w x`, lane-wise.
        unsafe fn madd(acc: Self::Acc, w: Self::X, x: Self::X) -> Self::Acc;
        unsafe fn sum(acc: Self::Acc) -> f32;

        /// `y[q]` from row `q`'s accumulator after the full steps (`p < full`): by default its sum plus the
        /// scalar sum of the row's tail.
        #[inline(always)]
        unsafe fn finish<const R: usize>(
            self, acc: [Self::Acc; R], wr: [*const u16; R], x: *const u16, full: usize, cols: usize, y: *mut f32,
        ) {
            for q in 0..R {
                *y.add(q) = Self::sum(acc[q]) + tail(wr[q], x, full, cols);
            }
        }
    }

    /// `R` rows `wr` dotted with `x` into `y[..R]`; the rows share each load of `x`.
    #[inline(always)]
    unsafe fn block<L: Lanes, const R: usize>(l: L, cols: usize, wr: [*const u16; R], x: *const u16, y: *mut f32) {
        let full = cols / L::N * L::N;
        let mut acc = [L::zero(); R];
        let mut p = 0;
        while p < full {
            let xv = L::load(x.add(p));
            for q in 0..R {
                acc[q] = L::madd(acc[q], L::load(wr[q].add(p)), xv);
            }
            p += L::N;
        }
        l.finish(acc, wr, x, full, cols, y);
    }

    /// Every row, four at a time, then one at a time.
    #[inline(always)]
    unsafe fn rows_of<L: Lanes>(l: L, rows: usize, cols: usize, w: *const u16, ldw: usize, x: *const u16, y: *mut f32) {
        let mut r = 0;
        while r + 4 <= rows {
            let wr = [w.add(r * ldw), w.add((r + 1) * ldw), w.add((r + 2) * ldw), w.add((r + 3) * ldw)];
            block(l, cols, wr, x, y.add(r));
            r += 4;
        }
        while r < rows {
            block(l, cols, [w.add(r * ldw)], x, y.add(r));
            r += 1;
        }
    }

    /// `vdpbf16ps`: 32 bf16 per step; the tail is a masked, zero-filled step (zero pairs add nothing).
    #[derive(Clone, Copy)]
    struct Dpbf16 {
        /// The tail's lanes (`cols % 32` low bits).
        mask: __mmask32,
    }

    impl Dpbf16 {
        #[inline(always)]
        unsafe fn load_masked(self, p: *const u16) -> __m512bh {
            std::mem::transmute::<__m512i, __m512bh>(_mm512_maskz_loadu_epi16(self.mask, p as *const _))
        }
    }

    impl Lanes for Dpbf16 {
        const N: usize = 32;
        type X = __m512bh;
        type Acc = __m512;
        #[inline(always)]
        unsafe fn zero() -> __m512 {
            _mm512_setzero_ps()
        }
        #[inline(always)]
        unsafe fn load(p: *const u16) -> __m512bh {
            std::mem::transmute::<__m512i, __m512bh>(_mm512_loadu_si512(p as *const _))
        }
        #[inline(always)]
        unsafe fn madd(acc: __m512, w: __m512bh, x: __m512bh) -> __m512 {
            _mm512_dpbf16_ps(acc, w, x)
        }
        #[inline(always)]
        unsafe fn sum(acc: __m512) -> f32 {
            _mm512_reduce_add_ps(acc)
        }
        #[inline(always)]
        unsafe fn finish<const R: usize>(
            self, mut acc: [__m512; R], wr: [*const u16; R], x: *const u16, full: usize, cols: usize, y: *mut f32,
        ) {
            if full < cols {
                let xv = self.load_masked(x.add(full));
                for q in 0..R {
                    acc[q] = _mm512_dpbf16_ps(acc[q], self.load_masked(wr[q].add(full)), xv);
                }
            }
            for (q, a) in acc.into_iter().enumerate() {
                *y.add(q) = _mm512_reduce_add_ps(a);
            }
        }
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn rows_dpbf16(rows: usize, cols: usize, w: *const u16, ldw: usize, x: *const u16, y: *mut f32) {
        let rest = cols % 32;
        let mask: __mmask32 = if rest == 0 { 0 } else { (1u32 << rest) - 1 };
        rows_of(Dpbf16 { mask }, rows, cols, w, ldw, x, y)
    }

    /// The widening paths: `S::LANES` bf16 widened to f32 by a shift, then FMA (CPUs without AVX512_BF16).
    #[derive(Clone, Copy)]
    struct Widen<S>(S);

    /// How one ISA of [`Simd`] widens `LANES` bf16 to f32.
    trait WidenBf16: Simd {
        unsafe fn widen(p: *const u16) -> Self::V;
    }

    impl WidenBf16 for Avx512 {
        #[inline(always)]
        unsafe fn widen(p: *const u16) -> __m512 {
            _mm512_castsi512_ps(_mm512_slli_epi32::<16>(_mm512_cvtepu16_epi32(_mm256_loadu_si256(p as *const __m256i))))
        }
    }

    impl WidenBf16 for Avx2 {
        #[inline(always)]
        unsafe fn widen(p: *const u16) -> __m256 {
            _mm256_castsi256_ps(_mm256_slli_epi32::<16>(_mm256_cvtepu16_epi32(_mm_loadu_si128(p as *const __m128i))))
        }
    }

    impl<S: WidenBf16> Lanes for Widen<S> {
        const N: usize = S::LANES;
        type X = S::V;
        type Acc = S::V;
        #[inline(always)]
        unsafe fn zero() -> S::V {
            S::zero()
        }
        #[inline(always)]
        unsafe fn load(p: *const u16) -> S::V {
            S::widen(p)
        }
        #[inline(always)]
        unsafe fn madd(acc: S::V, w: S::V, x: S::V) -> S::V {
            S::fma(w, x, acc)
        }
        #[inline(always)]
        unsafe fn sum(acc: S::V) -> f32 {
            S::reduce_sum(acc)
        }
    }

    #[target_feature(enable = "avx512f")]
    pub unsafe fn rows_avx512(rows: usize, cols: usize, w: *const u16, ldw: usize, x: *const u16, y: *mut f32) {
        rows_of(Widen(Avx512), rows, cols, w, ldw, x, y)
    }

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn rows_avx2(rows: usize, cols: usize, w: *const u16, ldw: usize, x: *const u16, y: *mut f32) {
        rows_of(Widen(Avx2), rows, cols, w, ldw, x, y)
    }
}
