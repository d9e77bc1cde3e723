//! SGEMM, BLIS-style: pack op(A) into MR-row panels and op(B) into NR-column panels, then run a
//! register-blocked microkernel over the packed panels in five nested loops (NC, KC, MC, NR, MR; see
//! [`params`] for the blocking and why). Batch-1 shapes (`m == 1`, or `n == 1` with A as stored) take a
//! matrix-vector path ([`gemv`]) that streams the matrix once at memory bandwidth.
//!
//! * Dispatch: [`sgemm`] uses [`crate::isa()`] (detected once); [`sgemm_isa`] forces a path. Each path is one
//!   thin `#[target_feature]` entry point over the generic `#[inline(always)]` body.
//! * Threads: [`Par`] decides; [`crate::par`] holds the policy. The output is cut into disjoint parts (rows
//!   when `m >= n`, else columns, aligned to MR / NR) that each run the sequential algorithm.
//! * Prepacked B ([`prepacked`]): a weight matrix packed once into the panel layout ([`PackedB`]) and
//!   multiplied by [`sgemm_packed`] without packing it again (inference at batch B).
//! * Tally ([`profile`]): off by default; on, every call is counted and timed under its shape.
//! * Memory: the packing buffers are per-thread scratch (`scratch_region`) that only grows, so steady-state calls with
//!   repeating shapes do not touch the heap (test `steady_state_does_not_allocate`).

pub mod gemv;
mod pack;
pub mod params;
pub mod prepacked;
pub mod profile;
pub mod reference;
mod ukernel;
#[cfg(target_arch = "x86_64")]
mod ukernel_avx512;

pub use pack::transpose_block_for_test;
pub use params::Blocking;
pub use prepacked::{sgemm_packed, sgemm_packed_cols, sgemm_packed_isa, PackedB};
#[cfg(target_arch = "x86_64")]
pub use ukernel_avx512::{broadcast_form, cpu_vendor, BroadcastForm};

use crate::simd::{Scalar, Simd};
use crate::{par, Isa, Par};
use pack::{pack_a, pack_b, View};
use std::cell::RefCell;
use ukernel::microkernel;

/// Whether an operand is used as stored (`N`) or transposed (`T`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Trans {
    N,
    T,
}

/// `C = alpha * op(A) * op(B) + beta * C`, all row-major.
///
/// * `op(A)` is `m x k`: with `Trans::N`, `A[i*lda + p]`; with `Trans::T`, `A` is stored `k x m`, `A[p*lda + i]`.
/// * `op(B)` is `k x n`: with `Trans::N`, `B[p*ldb + j]`; with `Trans::T`, `B` is stored `n x k`, `B[j*ldb + p]`.
/// * `C[i*ldc + j]`, `m x n`. With `beta == 0` the old contents of C are ignored (NaN does not propagate).
///
/// Panics if a slice is too short for the shape it is given (a programmer error).
#[allow(clippy::too_many_arguments)]
pub fn sgemm(
    par: Par, ta: Trans, tb: Trans, m: usize, n: usize, k: usize, alpha: f32, a: &[f32], lda: usize, b: &[f32],
    ldb: usize, beta: f32, c: &mut [f32], ldc: usize,
) {
    sgemm_isa(crate::isa(), par, ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc)
}

/// [`sgemm`] on a named path (tests and benchmarks use this to exercise each one).
/// Panics if the CPU lacks `isa` (see [`Isa::available`]).
#[allow(clippy::too_many_arguments)]
pub fn sgemm_isa(
    isa: Isa, par: Par, ta: Trans, tb: Trans, m: usize, n: usize, k: usize, alpha: f32, a: &[f32], lda: usize,
    b: &[f32], ldb: usize, beta: f32, c: &mut [f32], ldc: usize,
) {
    sgemm_with(isa, params::blocking(isa), par, ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc)
}

/// [`sgemm_isa`] with explicit cache blocking (for the blocking sweep of `phasewise bench gemm --sweep`).
/// `blk.mc` and `blk.nc` are rounded up to multiples of the tile.
#[allow(clippy::too_many_arguments)]
pub fn sgemm_with(
    isa: Isa, blk: Blocking, par: Par, ta: Trans, tb: Trans, m: usize, n: usize, k: usize, alpha: f32, a: &[f32],
    lda: usize, b: &[f32], ldb: usize, beta: f32, c: &mut [f32], ldc: usize,
) {
    let t0 = profile::start();
    let kind = sgemm_body(isa, blk, par, ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    profile::record(t0, || profile::GemmShape { kind, ta, tb, m, n, k });
}

/// [`sgemm_with`] without the tally; says which algorithm ran.
#[allow(clippy::too_many_arguments)]
fn sgemm_body(
    isa: Isa, blk: Blocking, par: Par, ta: Trans, tb: Trans, m: usize, n: usize, k: usize, alpha: f32, a: &[f32],
    lda: usize, b: &[f32], ldb: usize, beta: f32, c: &mut [f32], ldc: usize,
) -> profile::GemmKind {
    use profile::GemmKind;
    assert!(isa.available(), "sgemm: the CPU does not support the {} path", isa.name());
    check_operand("A", a.len(), ta, m, k, lda);
    check_operand("B", b.len(), tb, k, n, ldb);
    check_operand("C", c.len(), Trans::N, m, n, ldc);
    if m == 0 || n == 0 {
        return GemmKind::Blocked;
    }
    if k == 0 || alpha == 0.0 {
        scale_c(m, n, beta, c, ldc);
        return GemmKind::Blocked;
    }
    let (mr, nr) = params::tile(isa);
    let blk = Blocking { mc: blk.mc.max(1).div_ceil(mr) * mr, kc: blk.kc.max(1), nc: blk.nc.max(1).div_ceil(nr) * nr };
    if gemv::try_gemv(isa, par, ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc) {
        return GemmKind::Gemv;
    }

    let flops = 2.0 * m as f64 * n as f64 * k as f64;
    let split_rows = m >= n;
    let parts_possible = if split_rows { m.div_ceil(mr) } else { n.div_ceil(nr) };
    let threads = par::threads_for(par, flops, par::GEMM_PAR_MIN_FLOPS, parts_possible);
    let (a_v, b_v) = (View::op(a.as_ptr(), lda, ta), View::op(b.as_ptr(), ldb, tb));
    let c_ptr = SendPtr(c.as_mut_ptr());
    par::for_each_part(threads, |t| {
        // Capture the whole `SendPtr` (a closure would otherwise capture the bare, non-Send field).
        #[allow(clippy::redundant_locals)]
        let c_ptr = c_ptr;
        // Each part is a disjoint block of C (rows or columns), so the raw writes never overlap.
        unsafe {
            if split_rows {
                let r = par::split_aligned(m, threads, mr, t);
                if r.is_empty() {
                    return;
                }
                let a_part = View { ptr: a_v.at(r.start, 0), ..a_v };
                run_blocked(isa, blk, r.len(), n, k, alpha, a_part, b_v, beta, c_ptr.0.add(r.start * ldc), ldc);
            } else {
                let r = par::split_aligned(n, threads, nr, t);
                if r.is_empty() {
                    return;
                }
                let b_part = View { ptr: b_v.at(0, r.start), ..b_v };
                run_blocked(isa, blk, m, r.len(), k, alpha, a_v, b_part, beta, c_ptr.0.add(r.start), ldc);
            }
        }
    });
    GemmKind::Blocked
}

/// A raw pointer that may cross to another thread: the parts it is used for are disjoint.
#[derive(Clone, Copy)]
pub(crate) struct SendPtr(pub *mut f32);
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

fn check_operand(name: &str, len: usize, t: Trans, rows: usize, cols: usize, ld: usize) {
    // Stored shape: op(X) rows x cols as given, or cols x rows when transposed.
    let (sr, sc) = match t {
        Trans::N => (rows, cols),
        Trans::T => (cols, rows),
    };
    if sr == 0 || sc == 0 {
        return;
    }
    assert!(ld >= sc, "sgemm: leading dimension of {name} is {ld}, less than its {sc} stored columns");
    let need = (sr - 1) * ld + sc;
    assert!(len >= need, "sgemm: {name} has {len} elements, the shape needs {need} ({sr} x {sc}, ld {ld})");
}

/// `C = beta * C` (`beta == 0` writes zeros without reading C).
fn scale_c(m: usize, n: usize, beta: f32, c: &mut [f32], ldc: usize) {
    for i in 0..m {
        let row = &mut c[i * ldc..i * ldc + n];
        if beta == 0.0 {
            row.fill(0.0);
        } else if beta != 1.0 {
            row.iter_mut().for_each(|v| *v *= beta);
        }
    }
}

/// Grow-only, 64-byte aligned f32 scratch. One per thread ([`with_scratch`]).
#[derive(Default)]
pub(crate) struct Scratch {
    buf: Vec<f32>,
}

impl Scratch {
    /// A 64-byte aligned region of at least `n` floats (contents unspecified).
    pub(crate) fn region(&mut self, n: usize) -> *mut f32 {
        let need = n + 16;
        if self.buf.len() < need {
            self.buf = vec![0.0; need.next_power_of_two()];
        }
        let p = self.buf.as_mut_ptr();
        let off = p.align_offset(64);
        unsafe { p.add(off) }
    }
}

thread_local! {
    static PACK_SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// This thread's packing scratch, at least `n` floats, 64-byte aligned. The pointer stays valid until the next
/// call on this thread; a GEMM part never calls back into GEMM, so one region per thread suffices. (A raw
/// pointer, not a closure, so the SIMD bodies stay inside their `#[target_feature]` functions.)
pub(crate) fn scratch_region(n: usize) -> *mut f32 {
    PACK_SCRATCH.with(|s| s.borrow_mut().region(n))
}

/// The sequential blocked algorithm on one ISA.
#[allow(clippy::too_many_arguments)]
unsafe fn run_blocked(
    isa: Isa, blk: Blocking, m: usize, n: usize, k: usize, alpha: f32, a: View, b: View, beta: f32, c: *mut f32,
    ldc: usize,
) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => blocked_avx512(blk, m, n, k, alpha, a, b, beta, c, ldc),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => blocked_avx2(blk, m, n, k, alpha, a, b, beta, c, ldc),
        _ => blocked::<Scalar, { params::SCALAR_MR }, { params::SCALAR_NV }>(
            blk, m, n, k, alpha, a, b, beta, c, ldc, None, None,
        ),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn blocked_avx512(
    blk: Blocking, m: usize, n: usize, k: usize, alpha: f32, a: View, b: View, beta: f32, c: *mut f32, ldc: usize,
) {
    blocked::<crate::simd::Avx512, { params::AVX512_MR }, { params::AVX512_NV }>(
        blk,
        m,
        n,
        k,
        alpha,
        a,
        b,
        beta,
        c,
        ldc,
        Some((16, pack::transpose16_avx512)),
        Some(pack::transpose16_rows_avx512),
    )
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn blocked_avx2(
    blk: Blocking, m: usize, n: usize, k: usize, alpha: f32, a: View, b: View, beta: f32, c: *mut f32, ldc: usize,
) {
    blocked::<crate::simd::Avx2, { params::AVX2_MR }, { params::AVX2_NV }>(
        blk,
        m,
        n,
        k,
        alpha,
        a,
        b,
        beta,
        c,
        ldc,
        Some((8, pack::transpose8_avx2)),
        None,
    )
}

/// The five-loop macrokernel. `k > 0`, `m, n > 0`; C is `m x n` at `c` with stride `ldc`.
#[inline(always)]
#[allow(clippy::too_many_arguments, unused_labels)]
unsafe fn blocked<S: Simd, const MR: usize, const NV: usize>(
    blk: Blocking, m: usize, n: usize, k: usize, alpha: f32, a: View, b: View, beta: f32, c: *mut f32, ldc: usize,
    transpose: Option<(usize, pack::Transpose)>, transpose_rows: Option<pack::TransposeRows>,
) {
    let nr = NV * S::LANES;
    // Balance the row, depth and column blocks (`params::balanced_block`, `params::depth_block`): no thin last
    // block that pays a block's fixed costs for a fraction of its work.
    let blk = Blocking {
        mc: params::balanced_block(m, blk.mc, MR),
        kc: params::depth_block(k, blk.kc),
        nc: params::balanced_block(n, blk.nc, nr),
    };
    let kc_max = blk.kc.min(k);
    // With a single MC block (m <= MC: every batch-32..256 layer), each packed B micro-panel is used by that
    // block only, so it is packed right before use into one L1-sized slot and consumed while hot; packing the
    // whole KC x NC block first would send it through L2 or L3 (768 KiB to 4 MiB) and back.
    let one_mc_block = m <= blk.mc;
    let pa_len = blk.mc.min(m.div_ceil(MR) * MR) * kc_max;
    let pb_len = if one_mc_block { nr * kc_max } else { blk.nc.min(n.div_ceil(nr) * nr) * kc_max };
    let pa = scratch_region(pa_len + pb_len + 16);
    // B's region starts 64-byte aligned after A's.
    let pb = pa.add(pa_len.div_ceil(16) * 16);
    'nc: for jc in (0..n).step_by(blk.nc) {
        let ncb = blk.nc.min(n - jc);
        'kc: for pc in (0..k).step_by(blk.kc) {
            let kcb = blk.kc.min(k - pc);
            // C accumulates over the depth blocks: only the first applies the caller's beta.
            let beta_eff = if pc == 0 { beta } else { 1.0 };
            if one_mc_block {
                pack_a::<MR>(a, 0, m, pc, kcb, pa, transpose_rows);
                'nr: for jr in (0..ncb).step_by(nr) {
                    let nr_eff = nr.min(ncb - jr);
                    pack_b(nr, b, pc, kcb, jc + jr, nr_eff, pb, transpose);
                    'mr: for ir in (0..m).step_by(MR) {
                        let c_tile = c.add(ir * ldc + jc + jr);
                        let c_next =
                            if ir + MR < m { c_tile.wrapping_add(MR * ldc) } else { c.wrapping_add(jc + jr + nr) };
                        microkernel::<S, MR, NV>(
                            kcb,
                            pa.add(ir * kcb),
                            pb,
                            c_tile,
                            ldc,
                            alpha,
                            beta_eff,
                            MR.min(m - ir),
                            nr_eff,
                            c_next,
                        );
                    }
                }
                continue 'kc;
            }
            pack_b(nr, b, pc, kcb, jc, ncb, pb, transpose);
            'mc: for ic in (0..m).step_by(blk.mc) {
                let mcb = blk.mc.min(m - ic);
                pack_a::<MR>(a, ic, mcb, pc, kcb, pa, transpose_rows);
                if kcb * ncb.div_ceil(nr) * nr * 4 <= params::b_block_l2_bytes() {
                    // The packed B block fits L2 (short depth, e.g. weight gradients with k = batch): walk C
                    // row-strip by row-strip, so each A micro-panel stays in L1 and C is written as 14
                    // sequential streams rather than down 4 KiB-strided columns.
                    'mr: for ir in (0..mcb).step_by(MR) {
                        'nr: for jr in (0..ncb).step_by(nr) {
                            let c_tile = c.add((ic + ir) * ldc + jc + jr);
                            let c_next =
                                if jr + nr < ncb { c_tile.wrapping_add(nr) } else { c_tile.wrapping_add(MR * ldc) };
                            microkernel::<S, MR, NV>(
                                kcb,
                                pa.add(ir * kcb),
                                pb.add(jr * kcb),
                                c_tile,
                                ldc,
                                alpha,
                                beta_eff,
                                MR.min(mcb - ir),
                                nr.min(ncb - jr),
                                c_next,
                            );
                        }
                    }
                    continue 'mc;
                }
                'nr: for jr in (0..ncb).step_by(nr) {
                    let nr_eff = nr.min(ncb - jr);
                    let pb_panel = pb.add(jr * kcb);
                    'mr: for ir in (0..mcb).step_by(MR) {
                        let c_tile = c.add((ic + ir) * ldc + jc + jr);
                        let c_next = if ir + MR < mcb {
                            c_tile.wrapping_add(MR * ldc)
                        } else {
                            c.wrapping_add(ic * ldc + jc + jr + nr)
                        };
                        microkernel::<S, MR, NV>(
                            kcb,
                            pa.add(ir * kcb),
                            pb_panel,
                            c_tile,
                            ldc,
                            alpha,
                            beta_eff,
                            MR.min(mcb - ir),
                            nr_eff,
                            c_next,
                        );
                    }
                }
            }
        }
    }
}

/// Developer hook (the `tune` example): run one AVX-512 microkernel `reps` times over the same L1-resident
/// panels of depth `k`, so its speed can be told apart from packing and cache effects: `v = 1` the asm kernel
/// every product uses, `v = 0` its variant with separate broadcasts, `v = 99` the generic body (see
/// `ukernel_avx512` for what they measured). Returns a checksum; 0 at once without AVX-512.
#[doc(hidden)]
pub fn microkernel_variant_avx512(v: u32, k: usize, reps: usize) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if Isa::Avx512.available() {
        use params::{AVX512_MR as MR, AVX512_NR as NR, AVX512_NV as NV};
        let pa = vec![0.5f32; MR * k];
        let pb = vec![0.25f32; NR * k];
        let mut c = vec![0.0f32; MR * NR];
        #[target_feature(enable = "avx512f")]
        unsafe fn go(v: u32, k: usize, reps: usize, pa: &[f32], pb: &[f32], c: &mut [f32]) {
            let (pa, pb, cp) = (pa.as_ptr(), pb.as_ptr(), c.as_mut_ptr());
            for _ in 0..reps {
                match v {
                    99 => ukernel::microkernel_generic::<crate::simd::Avx512, MR, NV>(
                        k, pa, pb, cp, NR, 1.0, 1.0, MR, NR, cp,
                    ),
                    0 => ukernel_avx512::kernel_12x32::<0>(k, pa, pb, cp, NR, 1.0, 1.0, MR, NR, cp, std::ptr::null()),
                    _ => ukernel_avx512::kernel_12x32::<1>(k, pa, pb, cp, NR, 1.0, 1.0, MR, NR, cp, std::ptr::null()),
                }
            }
        }
        // SAFETY: the CPU has AVX-512F (checked above); the panels hold MR*k and NR*k floats, C one MR x NR tile.
        unsafe { go(v, k, reps, &pa, &pb, &mut c) };
        return c[0];
    }
    let _ = (v, k, reps);
    0.0
}

/// Test hook: one AVX-512 12 x 32 tile in the given broadcast form, `C[0..mr, 0..nr] = alpha * Apanel *
/// Bpanel + beta * C` (`pa`: packed `12 x k`, `pb`: packed `k x 32`, `c`: `mr` rows of stride `ldc`), so a
/// test can hold both forms to each other on every edge. Returns `false` (C untouched) without AVX-512 or
/// when a slice is too short for the tile.
#[doc(hidden)]
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub fn avx512_tile(
    form: BroadcastForm, k: usize, pa: &[f32], pb: &[f32], c: &mut [f32], ldc: usize, alpha: f32, beta: f32, mr: usize,
    nr: usize,
) -> bool {
    use params::{AVX512_MR as MR, AVX512_NR as NR};
    let c_needed = if mr == 0 { 0 } else { (mr - 1) * ldc + nr };
    if !Isa::Avx512.available()
        || !(1..=MR).contains(&mr)
        || !(1..=NR).contains(&nr)
        || ldc < nr
        || pa.len() < MR * k
        || pb.len() < NR * k
        || c.len() < c_needed
    {
        return false;
    }
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn go(
        form: BroadcastForm, k: usize, pa: *const f32, pb: *const f32, c: *mut f32, ldc: usize, alpha: f32, beta: f32,
        mr: usize, nr: usize,
    ) {
        match form {
            BroadcastForm::Folded => {
                ukernel_avx512::kernel_12x32::<1>(k, pa, pb, c, ldc, alpha, beta, mr, nr, c, std::ptr::null())
            }
            BroadcastForm::Separate => {
                ukernel_avx512::kernel_12x32::<0>(k, pa, pb, c, ldc, alpha, beta, mr, nr, c, std::ptr::null())
            }
        }
    }
    // SAFETY: AVX-512F checked; the panels hold 12k and 32k floats and C covers `mr` rows of `nr` columns at
    // stride `ldc` (checked above); the kernel touches nothing else of C.
    unsafe { go(form, k, pa.as_ptr(), pb.as_ptr(), c.as_mut_ptr(), ldc, alpha, beta, mr, nr) };
    true
}
