//! Matrix-vector products: the batch-1 shapes of inference (`y = W x` for one character).
//!
//! At batch 1 every weight is read once and used for one multiply-add, so the time is bytes / read bandwidth;
//! packing would only add a second pass. Two streaming forms, each reading the matrix exactly once in storage
//! order:
//! * **dot form** (`dot_rows`): `y[r] = alpha <M[r, :], x> + beta y[r]`, for rows contiguous in the
//!   reduction index (`sgemm(N, T, 1, out, in, ..)` with W stored `out x in`). Four rows at a time, two
//!   vectors of accumulators per row (8 independent FMA chains), then one horizontal sum per row.
//! * **axpy form** (`axpy_rows`): `y[:] = alpha sum_p x[p] M[p, :] + beta y`, for rows contiguous in the
//!   output index (`sgemm(N, N, 1, ..)`). Four rows of M per sweep over `y` (y stays in L1: 16 KiB at 4096).
//!
//! With 2 threads the dot form splits rows and the axpy form splits columns (each thread then streams its
//! half of every row), above [`crate::par::GEMV_PAR_MIN_BYTES`].

use super::{SendPtr, Trans};
use crate::simd::Simd;
use crate::{par, Isa, Par};

/// `y = alpha * W x + beta * y` for `W` row-major `rows x cols` with leading dimension `ldw`, `x` of length
/// `cols`, `y` of length `rows` (the dot form; what `sgemm(N, T, 1, rows, cols, ..)` runs). With `beta == 0`
/// the old `y` is ignored. Panics if a slice is too short for the shape.
#[allow(clippy::too_many_arguments)]
pub fn gemv(
    par: Par, rows: usize, cols: usize, alpha: f32, w: &[f32], ldw: usize, x: &[f32], beta: f32, y: &mut [f32],
) {
    assert!(
        x.len() >= cols && y.len() >= rows,
        "gemv: x has {} (need {cols}), y has {} (need {rows})",
        x.len(),
        y.len()
    );
    assert!(
        rows == 0 || cols == 0 || (ldw >= cols && w.len() >= (rows - 1) * ldw + cols),
        "gemv: W too short for {rows} x {cols}, ld {ldw}"
    );
    if rows == 0 {
        return;
    }
    if cols == 0 || alpha == 0.0 {
        y[..rows].iter_mut().for_each(|v| *v = if beta == 0.0 { 0.0 } else { beta * *v });
        return;
    }
    dot(crate::isa(), par, rows, cols, alpha, w, ldw, x, 1, beta, y, 1);
}

/// If the shape is a matrix-vector product we have a streaming form for, compute it and return true.
#[allow(clippy::too_many_arguments)]
pub(crate) fn try_gemv(
    isa: Isa, par: Par, ta: Trans, tb: Trans, m: usize, n: usize, k: usize, alpha: f32, a: &[f32], lda: usize,
    b: &[f32], ldb: usize, beta: f32, c: &mut [f32], ldc: usize,
) -> bool {
    // The vector operand and its stride, and the matrix in one of the two forms.
    if m == 1 {
        let incx = match ta {
            Trans::N => 1,
            Trans::T => lda,
        };
        match tb {
            // op(B)[p][j] = B[j*ldb + p]: rows of B are the dot rows, C row 0 is y.
            Trans::T => dot(isa, par, n, k, alpha, b, ldb, a, incx, beta, c, 1),
            // op(B)[p][j] = B[p*ldb + j]: rows of B are axpy rows.
            Trans::N => axpy(isa, par, n, k, alpha, a, incx, b, ldb, beta, c),
        }
        return true;
    }
    if n == 1 && ta == Trans::N {
        let incx = match tb {
            Trans::N => ldb,
            Trans::T => 1,
        };
        dot(isa, par, m, k, alpha, a, lda, b, incx, beta, c, ldc);
        return true;
    }
    false
}

/// Per-thread copy of a strided vector (so the dot form reads `x` contiguously).
fn contiguous<'a>(x: &'a [f32], k: usize, incx: usize, buf: &'a mut Vec<f32>) -> &'a [f32] {
    if incx == 1 {
        return &x[..k];
    }
    buf.clear();
    buf.extend((0..k).map(|p| x[p * incx]));
    buf
}

thread_local! {
    static X_SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

#[allow(clippy::too_many_arguments)]
fn dot(
    isa: Isa, par: Par, rows: usize, k: usize, alpha: f32, mat: &[f32], ldm: usize, x: &[f32], incx: usize, beta: f32,
    y: &mut [f32], incy: usize,
) {
    X_SCRATCH.with(|buf| {
        let mut buf = buf.borrow_mut();
        let x = contiguous(x, k, incx, &mut buf);
        let threads = par::threads_for(par, (rows * k * 4) as f64, par::GEMV_PAR_MIN_BYTES as f64, rows / 16);
        let (yp, mp, xp) =
            (SendPtr(y.as_mut_ptr()), SendPtr(mat.as_ptr() as *mut f32), SendPtr(x.as_ptr() as *mut f32));
        par::for_each_part(threads, |t| {
            let (yp, mp, xp) = (yp, mp, xp);
            let r = par::split_aligned(rows, threads, 4, t);
            if r.is_empty() {
                return;
            }
            // Disjoint output rows per part; the checks in `sgemm_with` cover the extents.
            unsafe {
                let (m0, y0) = (mp.0.add(r.start * ldm), yp.0.add(r.start * incy));
                dot_rows_isa(isa, r.len(), k, alpha, m0, ldm, xp.0, beta, y0, incy)
            }
        });
    });
}

#[allow(clippy::too_many_arguments)]
fn axpy(
    isa: Isa, par: Par, n: usize, k: usize, alpha: f32, x: &[f32], incx: usize, mat: &[f32], ldm: usize, beta: f32,
    y: &mut [f32],
) {
    let threads = par::threads_for(par, (n * k * 4) as f64, par::GEMV_PAR_MIN_BYTES as f64, n / 64);
    let (yp, mp, xp) = (SendPtr(y.as_mut_ptr()), SendPtr(mat.as_ptr() as *mut f32), SendPtr(x.as_ptr() as *mut f32));
    par::for_each_part(threads, |t| {
        let (yp, mp, xp) = (yp, mp, xp);
        let r = par::split_aligned(n, threads, 64, t);
        if r.is_empty() {
            return;
        }
        unsafe { axpy_rows_isa(isa, r.len(), k, alpha, xp.0, incx, mp.0.add(r.start), ldm, beta, yp.0.add(r.start)) }
    });
}

crate::simd::isa_fns!(unsafe fn dot_rows_isa => dot_rows(rows: usize, k: usize, alpha: f32, mat: *const f32,
    ldm: usize, x: *const f32, beta: f32, y: *mut f32, incy: usize));
crate::simd::isa_fns!(unsafe fn axpy_rows_isa => axpy_rows(n: usize, k: usize, alpha: f32, x: *const f32,
    incx: usize, mat: *const f32, ldm: usize, beta: f32, y: *mut f32));

#[inline(always)]
unsafe fn finish(y: *mut f32, acc: f32, alpha: f32, beta: f32) {
    *y = if beta == 0.0 { alpha * acc } else { alpha * acc + beta * *y };
}

/// Asks for the cache lines of `rows[q][p..p + len]`, `q` in 0..4: the dot form's next four rows at the
/// columns it is reading now, two four-row blocks (8 `ldm`) ahead.
///
/// Why: with rows of 1024 floats (the LSTM's `W_ih`, `W_hh`) each row is exactly one 4 KiB page, and the
/// hardware stream prefetchers do not cross a page: every row starts a stream that must be trained again. On
/// AMD Zen 5 this held the 16 MiB LSTM gemv to 25 GB/s from L3 against the 56 GB/s read probe (kernels/
/// docs/BENCHMARKS.md). Prefetches never fault, so the rows past the matrix are harmless addresses.
#[inline(always)]
unsafe fn prefetch_next_rows(rows: &[*const f32; 4], p: usize, len: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let mut off = 0;
        while off < len {
            for r in rows {
                _mm_prefetch::<_MM_HINT_T0>(r.wrapping_add(p + off) as *const i8);
            }
            off += 16;
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (rows, p, len);
}

/// Dot form (module docs). `x` contiguous with `k` floats; row `r` of M at `mat + r*ldm`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn dot_rows<S: Simd>(
    rows: usize, k: usize, alpha: f32, mat: *const f32, ldm: usize, x: *const f32, beta: f32, y: *mut f32, incy: usize,
) {
    let l = S::LANES;
    let mut r = 0;
    while r + 4 <= rows {
        let m = [mat.add(r * ldm), mat.add((r + 1) * ldm), mat.add((r + 2) * ldm), mat.add((r + 3) * ldm)];
        let mut acc = [[S::zero(); 2]; 4];
        // The next four rows, at the same columns (see `prefetch_next_rows`).
        let next = [
            m[0].wrapping_add(8 * ldm),
            m[1].wrapping_add(8 * ldm),
            m[2].wrapping_add(8 * ldm),
            m[3].wrapping_add(8 * ldm),
        ];
        let mut p = 0;
        while p + 2 * l <= k {
            prefetch_next_rows(&next, p, 2 * l);
            let (x0, x1) = (S::load(x.add(p)), S::load(x.add(p + l)));
            for q in 0..4 {
                acc[q][0] = S::fma(S::load(m[q].add(p)), x0, acc[q][0]);
                acc[q][1] = S::fma(S::load(m[q].add(p + l)), x1, acc[q][1]);
            }
            p += 2 * l;
        }
        while p < k {
            let cnt = (k - p).min(l);
            let x0 = S::load_partial(x.add(p), cnt, 0.0);
            for q in 0..4 {
                acc[q][0] = S::fma(S::load_partial(m[q].add(p), cnt, 0.0), x0, acc[q][0]);
            }
            p += cnt;
        }
        for (q, a) in acc.iter().enumerate() {
            finish(y.add((r + q) * incy), S::reduce_sum(S::add(a[0], a[1])), alpha, beta);
        }
        r += 4;
    }
    while r < rows {
        let mr = mat.add(r * ldm);
        let mut acc = S::zero();
        let mut p = 0;
        while p < k {
            let cnt = (k - p).min(l);
            let v = if cnt == l {
                S::mul(S::load(mr.add(p)), S::load(x.add(p)))
            } else {
                S::mul(S::load_partial(mr.add(p), cnt, 0.0), S::load_partial(x.add(p), cnt, 0.0))
            };
            acc = S::add(acc, v);
            p += cnt;
        }
        finish(y.add(r * incy), S::reduce_sum(acc), alpha, beta);
        r += 1;
    }
}

/// Axpy form (module docs). `y` contiguous with `n` floats; `x[p*incx]`; row `p` of M at `mat + p*ldm`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn axpy_rows<S: Simd>(
    n: usize, k: usize, alpha: f32, x: *const f32, incx: usize, mat: *const f32, ldm: usize, beta: f32, y: *mut f32,
) {
    let l = S::LANES;
    // y = beta y first (beta == 0 must not read y: NaN there would survive 0 * NaN).
    for j in 0..n {
        *y.add(j) = if beta == 0.0 { 0.0 } else { beta * *y.add(j) };
    }
    let mut p = 0;
    while p < k {
        let rows = (k - p).min(4);
        let mut s = [S::zero(); 4];
        let mut rp = [mat; 4];
        for q in 0..4 {
            // Rows past the end get coefficient 0 and re-read row p (in bounds), so the sweep stays branch-free.
            let (coef, row) = if q < rows { (alpha * *x.add((p + q) * incx), p + q) } else { (0.0, p) };
            s[q] = S::splat(coef);
            rp[q] = mat.add(row * ldm);
        }
        let mut j = 0;
        while j < n {
            let cnt = (n - j).min(l);
            if cnt == l {
                let mut acc = S::load(y.add(j));
                for q in 0..4 {
                    acc = S::fma(s[q], S::load(rp[q].add(j)), acc);
                }
                S::store(y.add(j), acc);
            } else {
                let mut acc = S::load_partial(y.add(j), cnt, 0.0);
                for q in 0..4 {
                    acc = S::fma(s[q], S::load_partial(rp[q].add(j), cnt, 0.0), acc);
                }
                S::store_partial(y.add(j), cnt, acc);
            }
            j += cnt;
        }
        p += rows;
    }
}
