//! Packing of op(A) into MR-row micro-panels and op(B) into NR-column micro-panels, both transposes handled
//! here so the microkernel sees one layout:
//! * packed A block (`mc x kc`): panel `ip` at `pa[ip*MR*kc ..]`, element `(i, p)` at `p*MR + i`;
//! * packed B block (`kc x nc`): panel `jp` at `pb[jp*NR*kc ..]`, element `(p, j)` at `p*NR + j`.
//!
//! Rows (columns) past the edge of the matrix are zero-filled so the microkernel can always run full tiles.
//! Op(B) stored transposed (`Trans::T`, the `x W^T` of every linear layer) needs a real transpose; it goes
//! through square blocks transposed in registers (AVX-512 16 x 16, AVX2 8 x 8),
//! which matters at batch 32-256 where the packing of W is a visible fraction of the work.

use super::Trans;

/// A strided read-only matrix view: element `(r, c)` at `ptr[r*rs + c*cs]`.
#[derive(Clone, Copy)]
pub(crate) struct View {
    pub ptr: *const f32,
    pub rs: usize,
    pub cs: usize,
}

// A view only reads, and the matrices it points into outlive the parallel region that shares it.
unsafe impl Send for View {}
unsafe impl Sync for View {}

impl View {
    /// View of op(X) for a row-major X with leading dimension `ld`.
    pub fn op(ptr: *const f32, ld: usize, t: Trans) -> View {
        match t {
            Trans::N => View { ptr, rs: ld, cs: 1 },
            Trans::T => View { ptr, rs: 1, cs: ld },
        }
    }
    #[inline(always)]
    pub unsafe fn at(&self, r: usize, c: usize) -> *const f32 {
        self.ptr.add(r * self.rs + c * self.cs)
    }
}

/// Pack rows `i0..i0+mc`, depth `p0..p0+kc` of op(A) into `pa` (`ceil(mc/MR) * MR * kc` floats).
/// `transpose_rows` (AVX-512) transposes `rows x 16` blocks for the row-contiguous case.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn pack_a<const MR: usize>(
    a: View, i0: usize, mc: usize, p0: usize, kc: usize, pa: *mut f32, transpose_rows: Option<TransposeRows>,
) {
    let mut dst = pa;
    let mut ib = 0;
    while ib < mc {
        let h = MR.min(mc - ib);
        if a.cs == 1 {
            // op(A) rows are contiguous in p: transpose h x 16 blocks in registers, then the rest one by one.
            let mut p_done = 0;
            if let Some(t) = transpose_rows {
                while p_done + 16 <= kc {
                    t(a.at(i0 + ib, p0 + p_done), a.rs, h, dst.add(p_done * MR), MR);
                    p_done += 16;
                }
            }
            if p_done < kc {
                copy_strided(dst.add(p_done * MR), (1, MR), a.at(i0 + ib, p0 + p_done), (a.rs, 1), h, kc - p_done);
            }
        } else {
            // op(A) columns are contiguous in i (A stored transposed): copy runs of h.
            copy_strided(dst, (MR, 1), a.at(i0 + ib, p0), (a.cs, a.rs), kc, h);
        }
        zero_columns(dst, MR, h, kc);
        dst = dst.add(MR * kc);
        ib += MR;
    }
}

/// Pack depth `p0..p0+kc`, columns `j0..j0+nc` of op(B) into `pb` (`ceil(nc/NR) * NR * kc` floats).
#[allow(clippy::too_many_arguments)]
/// `transpose` is `(T, f)` where `f` transposes a `T x T` block (`dst[q*ldd + r] = src[r*lds + q]`) in
/// registers, when the ISA has one (AVX-512: 16, AVX2: 8).
#[inline(always)]
pub(crate) unsafe fn pack_b(
    nr: usize, b: View, p0: usize, kc: usize, j0: usize, nc: usize, pb: *mut f32, transpose: Option<(usize, Transpose)>,
) {
    let mut dst = pb;
    let mut jb = 0;
    while jb < nc {
        let w = nr.min(nc - jb);
        if b.cs == 1 {
            // op(B) rows contiguous in j: one contiguous copy of w per depth step.
            if w == nr && nr.is_multiple_of(16) {
                // Full panels in runs of a constant 16 floats, which compile to vector moves in the caller's
                // ISA. A `copy_nonoverlapping` of run-time length `w` compiled to a `memmove` call per row: 16%
                // of the LSTM `dx` product's time on Zen 5 (perf).
                for p in 0..kc {
                    let src = b.at(p0 + p, j0 + jb);
                    for q in (0..nr).step_by(16) {
                        std::ptr::copy_nonoverlapping(src.add(q), dst.add(p * nr + q), 16);
                    }
                }
            } else {
                for p in 0..kc {
                    let src = b.at(p0 + p, j0 + jb);
                    std::ptr::copy_nonoverlapping(src, dst.add(p * nr), w);
                    for j in w..nr {
                        *dst.add(p * nr + j) = 0.0;
                    }
                }
            }
        } else {
            // op(B) = W^T with W rows contiguous in p: transpose.
            let mut j = 0;
            if let Some((tb, transpose_block)) = transpose {
                while j + tb <= w {
                    let mut p = 0;
                    while p + tb <= kc {
                        transpose_block(b.at(p0 + p, j0 + jb + j), b.cs, dst.add(p * nr + j), nr);
                        p += tb;
                    }
                    if p < kc {
                        copy_strided(dst.add(p * nr + j), (1, nr), b.at(p0 + p, j0 + jb + j), (b.cs, b.rs), tb, kc - p);
                    }
                    j += tb;
                }
            }
            if j < w {
                copy_strided(dst.add(j), (1, nr), b.at(p0, j0 + jb + j), (b.cs, b.rs), w - j, kc);
            }
            zero_columns(dst, nr, w, kc);
        }
        dst = dst.add(nr * kc);
        jb += nr;
    }
}

/// `dst[o*dso + q*dsq] = src[o*sso + q*ssq]` for `o < outer`, `q < inner`: the strided block copy of every
/// packing loop that is not a register transpose or a contiguous copy (callers put the source's contiguous
/// direction, where it has one, in `q`, the inner loop). Callers skip empty blocks, so that `dst` and `src`
/// are never formed past the ends of the panel and the matrix.
#[inline(always)]
unsafe fn copy_strided(
    dst: *mut f32, (dso, dsq): (usize, usize), src: *const f32, (sso, ssq): (usize, usize), outer: usize, inner: usize,
) {
    for o in 0..outer {
        let (d, s) = (dst.add(o * dso), src.add(o * sso));
        for q in 0..inner {
            *d.add(q * dsq) = *s.add(q * ssq);
        }
    }
}

/// Zero-fills columns `from..width` of the `kc` rows of a packed panel `dst[p*width + x]` (the rows or columns
/// past the matrix edge in an edge panel).
#[inline(always)]
unsafe fn zero_columns(dst: *mut f32, width: usize, from: usize, kc: usize) {
    if from < width {
        for p in 0..kc {
            for x in from..width {
                *dst.add(p * width + x) = 0.0;
            }
        }
    }
}

/// [`transpose16_rows_avx512`]'s signature: `(src, lds, rows, dst, ldd)`.
pub(crate) type TransposeRows = unsafe fn(*const f32, usize, usize, *mut f32, usize);

/// A register transpose of a square block: `dst[q*ldd + r] = src[r*lds + q]`.
pub(crate) type Transpose = unsafe fn(*const f32, usize, *mut f32, usize);

/// AVX2 8 x 8 transpose: `dst[q*ldd + r] = src[r*lds + q]` for `r, q < 8`. Interleave row pairs (32-bit),
/// then pairs of pairs (`shuffle_ps` 0x44 / 0xEE picks 64-bit halves), then 128-bit halves across registers
/// 4 apart (`permute2f128` 0x20 / 0x31), which leaves column q in register q.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn transpose8_avx2(src: *const f32, lds: usize, dst: *mut f32, ldd: usize) {
    use std::arch::x86_64::*;
    let mut r = [_mm256_setzero_ps(); 8];
    for (i, v) in r.iter_mut().enumerate() {
        *v = _mm256_loadu_ps(src.add(i * lds));
    }
    let mut t = [_mm256_setzero_ps(); 8];
    for i in 0..4 {
        t[2 * i] = _mm256_unpacklo_ps(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm256_unpackhi_ps(r[2 * i], r[2 * i + 1]);
    }
    let mut s = [_mm256_setzero_ps(); 8];
    for h in 0..2 {
        let (a0, a1, a2, a3) = (t[4 * h], t[4 * h + 1], t[4 * h + 2], t[4 * h + 3]);
        s[4 * h] = _mm256_shuffle_ps::<0x44>(a0, a2);
        s[4 * h + 1] = _mm256_shuffle_ps::<0xEE>(a0, a2);
        s[4 * h + 2] = _mm256_shuffle_ps::<0x44>(a1, a3);
        s[4 * h + 3] = _mm256_shuffle_ps::<0xEE>(a1, a3);
    }
    for q in 0..4 {
        _mm256_storeu_ps(dst.add(q * ldd), _mm256_permute2f128_ps::<0x20>(s[q], s[q + 4]));
        _mm256_storeu_ps(dst.add((q + 4) * ldd), _mm256_permute2f128_ps::<0x31>(s[q], s[q + 4]));
    }
}

/// AVX-512 16 x 16 transpose: `dst[q*ldd + r] = src[r*lds + q]` for `r, q < 16`.
///
/// Four rounds of shuffles over 16 zmm rows: interleave pairs of rows (32-bit), then pairs of pairs (64-bit),
/// then 128-bit lanes twice (`shuffle_f32x4`), which lands row `q` of the transpose in register `q`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn transpose16_avx512(src: *const f32, lds: usize, dst: *mut f32, ldd: usize) {
    transpose16_rows_avx512(src, lds, 16, dst, ldd)
}

/// [`transpose16_avx512`] of the first `rows <= 16` rows only: reads `rows x 16`, writes `16 x rows`
/// (`dst[q*ldd + r]` for `r < rows`, masked stores, so `ldd` may be as small as `rows`). Packs MR-row panels
/// of A (MR = 12) without gathers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn transpose16_rows_avx512(src: *const f32, lds: usize, rows: usize, dst: *mut f32, ldd: usize) {
    use std::arch::x86_64::*;
    debug_assert!(rows <= 16);
    let mut r = [_mm512_setzero_ps(); 16];
    for (i, v) in r.iter_mut().enumerate().take(rows) {
        *v = _mm512_loadu_ps(src.add(i * lds));
    }
    // Round 1: 32-bit interleave of rows (2i, 2i+1).
    let mut t = [_mm512_setzero_ps(); 16];
    for i in 0..8 {
        t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
    }
    // Round 2: 64-bit interleave of (t[4i + {0,2}]) and (t[4i + {1,3}]).
    for i in 0..4 {
        let (a0, a1, a2, a3) = (t[4 * i], t[4 * i + 1], t[4 * i + 2], t[4 * i + 3]);
        r[4 * i] = _mm512_castpd_ps(_mm512_unpacklo_pd(_mm512_castps_pd(a0), _mm512_castps_pd(a2)));
        r[4 * i + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(_mm512_castps_pd(a0), _mm512_castps_pd(a2)));
        r[4 * i + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(_mm512_castps_pd(a1), _mm512_castps_pd(a3)));
        r[4 * i + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(_mm512_castps_pd(a1), _mm512_castps_pd(a3)));
    }
    // Now r[4i + c] holds, in each 128-bit lane L, elements (rows 4i..4i+4, column 4L + c).
    // Round 3: gather lanes {0,2} / {1,3} of register pairs 4 apart.
    for i in 0..4 {
        t[i] = _mm512_shuffle_f32x4::<0x88>(r[i], r[i + 4]);
        t[i + 4] = _mm512_shuffle_f32x4::<0xdd>(r[i], r[i + 4]);
        t[i + 8] = _mm512_shuffle_f32x4::<0x88>(r[i + 8], r[i + 12]);
        t[i + 12] = _mm512_shuffle_f32x4::<0xdd>(r[i + 8], r[i + 12]);
    }
    // Round 4: combine rows 0..8 with rows 8..16.
    for i in 0..8 {
        r[i] = _mm512_shuffle_f32x4::<0x88>(t[i], t[i + 8]);
        r[i + 8] = _mm512_shuffle_f32x4::<0xdd>(t[i], t[i + 8]);
    }
    // Tracing column q through the rounds (round 2: register 4i+c holds column 4L+c in lane L; rounds 3-4
    // collect lanes (0,2) / (1,3) of registers 4 and then 8 apart) shows register q ends up holding column q of
    // the input, i.e. row q of the output; the test `register_transposes_are_transposes` checks all 256.
    let mask = ((1u32 << rows) - 1) as u16;
    for (q, v) in r.iter().enumerate() {
        _mm512_mask_storeu_ps(dst.add(q * ldd), mask, *v);
    }
}

/// Test hook: transpose a `T x T` row-major block (T = 16 on AVX-512, 8 on AVX2) with that ISA's register
/// routine; `None` if the CPU lacks the ISA or the ISA has none.
#[doc(hidden)]
pub fn transpose_block_for_test(isa: crate::Isa, src: &[f32]) -> Option<(usize, Vec<f32>)> {
    #[cfg(target_arch = "x86_64")]
    if isa.available() {
        let (t, f): (usize, Transpose) = match isa {
            crate::Isa::Avx512 => (16, transpose16_avx512),
            crate::Isa::Avx2 => (8, transpose8_avx2),
            crate::Isa::Scalar => return None,
        };
        assert!(src.len() >= t * t);
        let mut out = vec![0.0f32; t * t];
        unsafe { f(src.as_ptr(), t, out.as_mut_ptr(), t) };
        return Some((t, out));
    }
    let _ = (isa, src);
    None
}
