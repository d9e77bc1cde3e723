//! The register-blocked microkernel: `C[0..mr, 0..nr] = alpha * Apanel * Bpanel + beta * C` for one
//! `MR x NR` tile, where `Apanel` is a packed `MR x k` micro-panel (`pa[p*MR + i]`) and `Bpanel` a packed
//! `k x NR` micro-panel (`pb[p*NR + j]`), both zero-padded to full size by the packing routines.
//!
//! One generic body ([`microkernel_generic`]) serves AVX2 and scalar: `MR` rows by `NV` vectors of `S::LANES`
//! lanes. Per step `p` it loads the `NV` vectors of B row `p`, broadcasts each of the `MR` values of A column
//! `p` and does `MR * NV` fused multiply-adds into accumulators that never leave the registers until the tile
//! is stored. AVX-512 runs the same tile from hand-scheduled `asm!` ([`super::ukernel_avx512`]): compiled from
//! this body, 12 separate broadcasts per 24 FMAs held it to ~71% of the FMA probe in the median round on the
//! loaded machine; folded into the FMAs' memory operands, ~80% (details and ranges there).
//!
//! AVX-512, 12 x 32 (`S = Avx512`, `MR = 12`, `NV = 2`), the layout both kernels use (the asm folds the
//! broadcasts, so it needs 26 registers):
//! ```text
//!                   pb[p*32 + 0..16]  pb[p*32 + 16..32]
//!                   +----------------+----------------+
//!                   |     zmm b0     |     zmm b1     |     2 loads per step
//!                   +----------------+----------------+
//!  bcast pa[p*12+0] |  acc[0][0]     |  acc[0][1]     |
//!  bcast pa[p*12+1] |  acc[1][0]     |  acc[1][1]     |     24 accumulators,
//!        ...        |     ...        |     ...        |     24 FMAs per step
//!  bcast pa[p*12+11]|  acc[11][0]    |  acc[11][1]    |     (2 FMA ports: 12 cycles/step)
//!                   +----------------+----------------+
//! ```
//! AVX2, 6 x 16 (`MR = 6`, `NV = 2` ymm of 8): 12 accumulators + 2 B + 1 broadcast = 15 of 16 ymm.
//! Scalar, 4 x 4 (`NV = 4` lanes of one f32): 16 accumulators, the portable oracle.
//!
//! Edge tiles (`mr < MR` or `nr < NR`) are computed in full on the zero-padded panels and stored exactly:
//! rows beyond `mr` are skipped and the last partial vector of a row uses a masked load/store
//! ([`Simd::load_partial`] / [`Simd::store_partial`]; native masks on AVX-512), so C outside the tile is never
//! touched. The next tile's C is prefetched before the depth loop so its (L3-latency) loads overlap the FMAs.
//! `beta == 0` stores `alpha * acc` without reading C (NaN in C does not propagate).

use crate::simd::Simd;

/// See the module docs. Safety: `pa` holds `MR * k` and `pb` holds `NV * LANES * k` floats; `c` is valid for
/// `mr` rows of stride `ldc` and `nr` columns; `mr <= MR`, `nr <= NV * LANES`; the CPU supports `S`.
/// `c_next` is only prefetched (any address).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn microkernel<S: Simd, const MR: usize, const NV: usize>(
    k: usize, pa: *const f32, pb: *const f32, c: *mut f32, ldc: usize, alpha: f32, beta: f32, mr: usize, nr: usize,
    c_next: *const f32,
) {
    microkernel_pf::<S, MR, NV>(k, pa, pb, c, ldc, alpha, beta, mr, nr, c_next, std::ptr::null())
}

/// [`microkernel`], and also a prefetch into L2 of `pf` onward, two cache lines per 4 depth steps, in the
/// AVX-512 asm loop and in the generic body alike (null: none; any other address, since prefetches never
/// fault).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn microkernel_pf<S: Simd, const MR: usize, const NV: usize>(
    k: usize, pa: *const f32, pb: *const f32, c: *mut f32, ldc: usize, alpha: f32, beta: f32, mr: usize, nr: usize,
    c_next: *const f32, pf: *const f32,
) {
    // AVX-512 12 x 32: the hand-scheduled kernel (`ukernel_avx512`). `S::LANES == 16` is AVX-512 only, and the
    // condition is a constant of the instantiation, so the other paths never see the branch.
    #[cfg(target_arch = "x86_64")]
    if S::LANES == 16 && MR == super::ukernel_avx512::MR && NV * S::LANES == super::ukernel_avx512::NR {
        use super::ukernel_avx512::{broadcast_form, kernel_12x32, BroadcastForm};
        return match broadcast_form() {
            BroadcastForm::Folded => kernel_12x32::<1>(k, pa, pb, c, ldc, alpha, beta, mr, nr, c_next, pf),
            BroadcastForm::Separate => kernel_12x32::<0>(k, pa, pb, c, ldc, alpha, beta, mr, nr, c_next, pf),
        };
    }
    if !pf.is_null() {
        return microkernel_generic_pf::<S, MR, NV, true>(k, pa, pb, c, ldc, alpha, beta, mr, nr, c_next, pf);
    }
    microkernel_generic::<S, MR, NV>(k, pa, pb, c, ldc, alpha, beta, mr, nr, c_next)
}

/// The generic body (every ISA; AVX-512 uses it only for comparison, through `microkernel_variant_avx512`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn microkernel_generic<S: Simd, const MR: usize, const NV: usize>(
    k: usize, pa: *const f32, pb: *const f32, c: *mut f32, ldc: usize, alpha: f32, beta: f32, mr: usize, nr: usize,
    c_next: *const f32,
) {
    microkernel_generic_pf::<S, MR, NV, false>(k, pa, pb, c, ldc, alpha, beta, mr, nr, c_next, std::ptr::null())
}

/// The generic body; with `PF` it also prefetches two cache lines at `pf` onward into L2 every 4 depth steps.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn microkernel_generic_pf<S: Simd, const MR: usize, const NV: usize, const PF: bool>(
    k: usize, pa: *const f32, pb: *const f32, c: *mut f32, ldc: usize, alpha: f32, beta: f32, mr: usize, nr: usize,
    c_next: *const f32, pf: *const f32,
) {
    let lanes = S::LANES;
    let nr_full = NV * lanes;
    // Ask for the *next* tile's C now (`c_next`, same stride): C rows are ldc apart and often in L3 or DRAM,
    // and with a short depth (k = 64 in weight gradients) this tile's own loads would not arrive in time.
    // Prefetches never fault; wrapping_add keeps the address computation defined past the matrix.
    #[cfg(target_arch = "x86_64")]
    for i in 0..MR {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let row = c_next.wrapping_add(i * ldc) as *const i8;
        _mm_prefetch::<_MM_HINT_T0>(row);
        _mm_prefetch::<_MM_HINT_T0>(row.wrapping_add(4 * nr_full - 1));
    }
    let mut acc = [[S::zero(); NV]; MR];
    let (mut pa, mut pb) = (pa, pb);
    for kk in 0..k {
        #[cfg(target_arch = "x86_64")]
        if PF && kk % 4 == 0 {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T1};
            let line = pf.wrapping_add(kk / 4 * 32) as *const i8;
            _mm_prefetch::<_MM_HINT_T1>(line);
            _mm_prefetch::<_MM_HINT_T1>(line.wrapping_add(64));
        }
        let mut bv = [S::zero(); NV];
        for (v, b) in bv.iter_mut().enumerate() {
            *b = S::load(pb.add(v * lanes));
        }
        for (i, row) in acc.iter_mut().enumerate() {
            let ai = S::splat(*pa.add(i));
            for (acc_v, b) in row.iter_mut().zip(bv.iter()) {
                *acc_v = S::fma(ai, *b, *acc_v);
            }
        }
        pa = pa.add(MR);
        pb = pb.add(nr_full);
    }

    // Park the accumulators in a stack tile with one straight run of constant-index stores, then update C from
    // the tile. Reading `acc` with the data-dependent edge logic below would make LLVM keep `acc` in memory
    // and spill it inside the depth loop (measured: half speed); this costs 28 stores and loads per tile.
    let mut tile = std::mem::MaybeUninit::<[f32; TILE_MAX]>::uninit();
    let tp = tile.as_mut_ptr() as *mut f32;
    debug_assert!(MR * nr_full <= TILE_MAX);
    for (i, row) in acc.iter().enumerate() {
        for (v, a) in row.iter().enumerate() {
            S::store(tp.add(i * nr_full + v * lanes), *a);
        }
    }
    let va = S::splat(alpha);
    let vb = S::splat(beta);
    for i in 0..mr {
        let crow = c.add(i * ldc);
        let trow = tp.add(i * nr_full);
        let mut col = 0;
        while col < nr {
            let cnt = (nr - col).min(lanes);
            let x = S::mul(S::load(trow.add(col)), va);
            if cnt == lanes {
                let r = if beta == 0.0 { x } else { S::fma(S::load(crow.add(col)), vb, x) };
                S::store(crow.add(col), r);
            } else {
                let r = if beta == 0.0 { x } else { S::fma(S::load_partial(crow.add(col), cnt, 0.0), vb, x) };
                S::store_partial(crow.add(col), cnt, r);
            }
            col += lanes;
        }
    }
}

/// Room for the largest register tile (floats) of any ISA: AVX-512 12 x 32 = 384.
const TILE_MAX: usize = 512;
