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

    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn rows_dpbf16(rows: usize, cols: usize, w: *const u16, ldw: usize, x: *const u16, y: *mut f32) {
        // 32 bf16 per vector; the tail is a masked, zero-filled load (zero pairs add nothing).
        let full = cols / 32 * 32;
        let rest = cols - full;
        let mask: __mmask32 = if rest == 0 { 0 } else { (1u32 << rest) - 1 };
        macro_rules! ld {
            ($p:expr) => {
                std::mem::transmute::<__m512i, __m512bh>(_mm512_loadu_si512($p as *const _))
            };
        }
        macro_rules! ldm {
            ($p:expr) => {
                std::mem::transmute::<__m512i, __m512bh>(_mm512_maskz_loadu_epi16(mask, $p as *const _))
            };
        }
        let mut r = 0;
        while r + 4 <= rows {
            let wr = [w.add(r * ldw), w.add((r + 1) * ldw), w.add((r + 2) * ldw), w.add((r + 3) * ldw)];
            let mut acc = [_mm512_setzero_ps(); 4];
            let mut p = 0;
            while p < full {
                let xv = ld!(x.add(p));
                for q in 0..4 {
                    acc[q] = _mm512_dpbf16_ps(acc[q], ld!(wr[q].add(p)), xv);
                }
                p += 32;
            }
            if rest > 0 {
                let xv = ldm!(x.add(p));
                for q in 0..4 {
                    acc[q] = _mm512_dpbf16_ps(acc[q], ldm!(wr[q].add(p)), xv);
                }
            }
            for q in 0..4 {
                *y.add(r + q) = _mm512_reduce_add_ps(acc[q]);
            }
            r += 4;
        }
        while r < rows {
            let wr = w.add(r * ldw);
            let mut acc = _mm512_setzero_ps();
            let mut p = 0;
            while p < full {
                acc = _mm512_dpbf16_ps(acc, ld!(wr.add(p)), ld!(x.add(p)));
                p += 32;
            }
            if rest > 0 {
                acc = _mm512_dpbf16_ps(acc, ldm!(wr.add(p)), ldm!(x.add(p)));
            }
            *y.add(r) = _mm512_reduce_add_ps(acc);
            r += 1;
        }
    }

    #[inline(always)]
    unsafe fn widen16(p: *const u16) -> __m512 {
        _mm512_castsi512_ps(_mm512_slli_epi32::<16>(_mm512_cvtepu16_epi32(_mm256_loadu_si256(p as *const __m256i))))
    }

    #[target_feature(enable = "avx512f")]
    pub unsafe fn rows_avx512(rows: usize, cols: usize, w: *const u16, ldw: usize, x: *const u16, y: *mut f32) {
        let full = cols / 16 * 16;
        let mut r = 0;
        while r + 4 <= rows {
            let wr = [w.add(r * ldw), w.add((r + 1) * ldw), w.add((r + 2) * ldw), w.add((r + 3) * ldw)];
            let mut acc = [_mm512_setzero_ps(); 4];
            let mut p = 0;
            while p < full {
                let xv = widen16(x.add(p));
                for q in 0..4 {
                    acc[q] = _mm512_fmadd_ps(widen16(wr[q].add(p)), xv, acc[q]);
                }
                p += 16;
            }
            for q in 0..4 {
                *y.add(r + q) = _mm512_reduce_add_ps(acc[q]) + tail(wr[q], x, full, cols);
            }
            r += 4;
        }
        while r < rows {
            let wr = w.add(r * ldw);
            let mut acc = _mm512_setzero_ps();
            let mut p = 0;
            while p < full {
                acc = _mm512_fmadd_ps(widen16(wr.add(p)), widen16(x.add(p)), acc);
                p += 16;
            }
            *y.add(r) = _mm512_reduce_add_ps(acc) + tail(wr, x, full, cols);
            r += 1;
        }
    }

    #[inline(always)]
    unsafe fn widen8(p: *const u16) -> __m256 {
        _mm256_castsi256_ps(_mm256_slli_epi32::<16>(_mm256_cvtepu16_epi32(_mm_loadu_si128(p as *const __m128i))))
    }

    #[inline(always)]
    unsafe fn hsum256(v: __m256) -> f32 {
        let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        let s = _mm_add_ss(s, _mm_shuffle_ps::<0b01>(s, s));
        _mm_cvtss_f32(s)
    }

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn rows_avx2(rows: usize, cols: usize, w: *const u16, ldw: usize, x: *const u16, y: *mut f32) {
        let full = cols / 8 * 8;
        let mut r = 0;
        while r + 4 <= rows {
            let wr = [w.add(r * ldw), w.add((r + 1) * ldw), w.add((r + 2) * ldw), w.add((r + 3) * ldw)];
            let mut acc = [_mm256_setzero_ps(); 4];
            let mut p = 0;
            while p < full {
                let xv = widen8(x.add(p));
                for q in 0..4 {
                    acc[q] = _mm256_fmadd_ps(widen8(wr[q].add(p)), xv, acc[q]);
                }
                p += 8;
            }
            for q in 0..4 {
                *y.add(r + q) = hsum256(acc[q]) + tail(wr[q], x, full, cols);
            }
            r += 4;
        }
        while r < rows {
            let wr = w.add(r * ldw);
            let mut acc = _mm256_setzero_ps();
            let mut p = 0;
            while p < full {
                acc = _mm256_fmadd_ps(widen8(wr.add(p)), widen8(x.add(p)), acc);
                p += 8;
            }
            *y.add(r) = hsum256(acc) + tail(wr, x, full, cols);
            r += 1;
        }
    }
}
