//! Prepacked B: op(B) packed once into the microkernel's B-panel layout, then multiplied many times without
//! packing it again. For inference, where B is a weight matrix (`x W^T`) and every frame would otherwise read
//! all of W, transpose it into panels and write the panels, before the product reads them once more.
//!
//! Layout of [`PackedB`] (`k x n`, packed for one ISA's NR and depth block `kc`, the ISA's KC balanced over k
//! by [`super::params::depth_block`]): depth block `pc` (a multiple of `kc`, `kcb` rows
//! deep) starts at `pc * n_pad` (`n_pad` = n rounded up to NR) and holds `n_pad / NR` panels of
//! `kcb x NR`, panel `jp` at `jp * NR * kcb`, element `(p, j)` at `p * NR + j`: exactly what
//! `pack::pack_b` writes for one `KC x NC` block with NC = n, so the microkernel is the same.
//! Columns past `n` are zero.
//!
//! A `PackedB` records the ISA and KC it was packed for; a product on another ISA is refused (panic with the
//! fix: pack again with [`PackedB::pack_isa`]), since the panel width differs.
//!
//! The product, [`sgemm_packed`]: pack A for a depth chunk (MC rows at a time; the chunk as deep as keeps it
//! within half of L2, all of k for most layers), then for each B column panel run the chunk's depth blocks
//! against the A micro-panels: each B panel block (24 KiB on AVX-512) is read once per MC block, from memory
//! or L3, and reused from L1 by all `m / MR` row tiles, while that panel's strip of C stays in L1 over the
//! chunk. Threads split the columns (each
//! streams its share of B) or, when B has a single panel, the rows. [`sgemm_packed_cols`] is the sequential
//! product over a range of columns, for callers that run their own parallel sections.

use super::pack::{pack_a, pack_b, View};
use super::{params, scale_c, scratch_region, ukernel::microkernel_pf, SendPtr, Trans};
use crate::simd::{Scalar, Simd};
use crate::{par, Isa, Par};
use std::ops::Range;

/// op(B) (`k x n`) in the microkernel's panel layout for one ISA (see the module docs).
#[derive(Clone, Debug)]
pub struct PackedB {
    isa: Isa,
    nr: usize,
    kc: usize,
    k: usize,
    n: usize,
    n_pad: usize,
    buf: Vec<f32>,
    /// Start of the panels in `buf` (64-byte aligned).
    off: usize,
}

impl PackedB {
    /// Packs op(B) for the path every kernel call takes ([`crate::isa()`]).
    /// `tb == Trans::T` packs `B^T` for `B` stored `n x k` (a weight matrix `W (out, in)` of `x W^T`).
    pub fn pack(tb: Trans, k: usize, n: usize, b: &[f32], ldb: usize) -> PackedB {
        PackedB::pack_isa(crate::isa(), tb, k, n, b, ldb)
    }

    /// [`PackedB::pack`] for a named path. Panics if the CPU lacks it or `b` is too short for the shape.
    pub fn pack_isa(isa: Isa, tb: Trans, k: usize, n: usize, b: &[f32], ldb: usize) -> PackedB {
        assert!(isa.available(), "PackedB: the CPU does not support the {} path", isa.name());
        super::check_operand("B", b.len(), tb, k, n, ldb);
        let (_, nr) = params::tile(isa);
        // The same balanced depth blocks as the packing product (`params::depth_block`).
        let kc = params::depth_block(k, params::blocking(isa).kc);
        let n_pad = n.div_ceil(nr) * nr;
        let len = k * n_pad;
        let mut buf = vec![0.0f32; len + 16];
        let off = buf.as_ptr().align_offset(64).min(16);
        if len > 0 {
            let transpose: Option<(usize, super::pack::Transpose)> = match isa {
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => Some((16, super::pack::transpose16_avx512)),
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => Some((8, super::pack::transpose8_avx2)),
                _ => None,
            };
            let bv = View::op(b.as_ptr(), ldb, tb);
            let dst = unsafe { buf.as_mut_ptr().add(off) };
            for pc in (0..k).step_by(kc) {
                let kcb = kc.min(k - pc);
                // The transposes are `#[target_feature]` functions of `isa`, which the CPU has (asserted).
                unsafe { pack_b(nr, bv, pc, kcb, 0, n, dst.add(pc * n_pad), transpose) };
            }
        }
        PackedB { isa, nr, kc, k, n, n_pad, buf, off }
    }

    /// The path the panels were packed for.
    pub fn isa(&self) -> Isa {
        self.isa
    }
    /// Depth (rows of op(B)).
    pub fn k(&self) -> usize {
        self.k
    }
    /// Columns of op(B).
    pub fn n(&self) -> usize {
        self.n
    }
    /// Panel width NR: column ranges of [`sgemm_packed_cols`] start at multiples of it.
    pub fn nr(&self) -> usize {
        self.nr
    }
    /// Depth block KC the panels were cut with.
    pub fn kc(&self) -> usize {
        self.kc
    }
    /// Bytes of the packed panels (what one product reads).
    pub fn bytes(&self) -> usize {
        self.k * self.n_pad * 4
    }
    fn ptr(&self) -> *const f32 {
        unsafe { self.buf.as_ptr().add(self.off) }
    }
}

/// `C = alpha * op(A) * B + beta * C` with B prepacked; `op(A)` is `m x bp.k()`, C is `m x bp.n()` (row-major,
/// leading dimension `ldc`). Runs on the path `bp` was packed for. With `beta == 0` C is not read.
///
/// Panics if a slice is too short for the shape, or the CPU lacks `bp.isa()`.
#[allow(clippy::too_many_arguments)]
pub fn sgemm_packed(
    par: Par, ta: Trans, m: usize, alpha: f32, a: &[f32], lda: usize, bp: &PackedB, beta: f32, c: &mut [f32],
    ldc: usize,
) {
    let t0 = super::profile::start();
    sgemm_packed_body(par, ta, m, alpha, a, lda, bp, beta, c, ldc);
    let kind = super::profile::GemmKind::Prepacked;
    super::profile::record(t0, || super::profile::GemmShape { kind, ta, tb: Trans::N, m, n: bp.n, k: bp.k });
}

/// [`sgemm_packed`] without the tally.
#[allow(clippy::too_many_arguments)]
fn sgemm_packed_body(
    par: Par, ta: Trans, m: usize, alpha: f32, a: &[f32], lda: usize, bp: &PackedB, beta: f32, c: &mut [f32],
    ldc: usize,
) {
    let (n, k) = (bp.n, bp.k);
    assert!(bp.isa.available(), "sgemm_packed: the CPU does not support the {} path", bp.isa.name());
    super::check_operand("A", a.len(), ta, m, k, lda);
    super::check_operand("C", c.len(), Trans::N, m, n, ldc);
    if m == 0 || n == 0 {
        return;
    }
    let (mr, nr) = (params::tile(bp.isa).0, bp.nr);
    let flops = 2.0 * m as f64 * n as f64 * k as f64;
    let panels = n.div_ceil(nr);
    let split_cols = panels >= 2;
    let parts_possible = if split_cols { panels } else { m.div_ceil(mr) };
    let threads = par::threads_for(par, flops, par::GEMM_PAR_MIN_FLOPS, parts_possible);
    let a_v = View::op(a.as_ptr(), lda, ta);
    let c_ptr = SendPtr(c.as_mut_ptr());
    par::for_each_part(threads, |t| {
        #[allow(clippy::redundant_locals)]
        let c_ptr = c_ptr;
        // Each part is a disjoint block of C (columns or rows); the shapes were checked above.
        unsafe {
            if split_cols {
                let r = par::split_aligned(n, threads, nr, t);
                if !r.is_empty() {
                    packed_cols(bp, m, r, alpha, a_v, beta, c_ptr.0, ldc);
                }
            } else {
                let r = par::split_aligned(m, threads, mr, t);
                if !r.is_empty() {
                    let a_part = View { ptr: a_v.at(r.start, 0), ..a_v };
                    packed_cols(bp, r.len(), 0..n, alpha, a_part, beta, c_ptr.0.add(r.start * ldc), ldc);
                }
            }
        }
    });
}

/// [`sgemm_packed`] on a named path: refuses (panics, saying to pack again) if `bp` was packed for another.
#[allow(clippy::too_many_arguments)]
pub fn sgemm_packed_isa(
    isa: Isa, par: Par, ta: Trans, m: usize, alpha: f32, a: &[f32], lda: usize, bp: &PackedB, beta: f32, c: &mut [f32],
    ldc: usize,
) {
    assert!(
        bp.isa == isa,
        "sgemm_packed: B was packed for the {} path, not {}; pack it again with PackedB::pack_isa",
        bp.isa.name(),
        isa.name()
    );
    sgemm_packed(par, ta, m, alpha, a, lda, bp, beta, c, ldc)
}

/// Columns `cols` of [`sgemm_packed`], on the calling thread: `C[:, cols] = alpha * op(A) * B[:, cols] +
/// beta * C[:, cols]`; nothing outside those columns is read or written. `cols.start` must be a multiple of
/// [`PackedB::nr`] (or equal `n`).
///
/// # Safety
/// `c` must be valid for `m` rows of stride `ldc` over the columns `cols`, and no other thread may access
/// those elements during the call. `a` is checked as in [`sgemm_packed`].
#[allow(clippy::too_many_arguments)]
pub unsafe fn sgemm_packed_cols(
    ta: Trans, m: usize, cols: Range<usize>, alpha: f32, a: &[f32], lda: usize, bp: &PackedB, beta: f32, c: *mut f32,
    ldc: usize,
) {
    assert!(bp.isa.available(), "sgemm_packed_cols: the CPU does not support the {} path", bp.isa.name());
    assert!(
        cols.start <= cols.end && cols.end <= bp.n && (cols.start % bp.nr == 0 || cols.start == bp.n),
        "sgemm_packed_cols: columns {cols:?} of {} (starts must be multiples of NR = {})",
        bp.n,
        bp.nr
    );
    super::check_operand("A", a.len(), ta, m, bp.k, lda);
    assert!(m == 0 || cols.is_empty() || ldc >= cols.end, "sgemm_packed_cols: ldc {ldc} < {} columns", cols.end);
    if m == 0 || cols.is_empty() {
        return;
    }
    let t0 = super::profile::start();
    let n = cols.len();
    packed_cols(bp, m, cols, alpha, View::op(a.as_ptr(), lda, ta), beta, c, ldc);
    let kind = super::profile::GemmKind::Prepacked;
    super::profile::record(t0, || super::profile::GemmShape { kind, ta, tb: Trans::N, m, n, k: bp.k });
}

/// Dispatch of the product over `cols` (non-empty, start aligned), `m > 0`.
#[allow(clippy::too_many_arguments)]
unsafe fn packed_cols(
    bp: &PackedB, m: usize, cols: Range<usize>, alpha: f32, a: View, beta: f32, c: *mut f32, ldc: usize,
) {
    if bp.k == 0 || alpha == 0.0 {
        for i in 0..m {
            let row = std::slice::from_raw_parts_mut(c.add(i * ldc + cols.start), cols.len());
            scale_c(1, row.len(), beta, row, row.len());
        }
        return;
    }
    let mc = params::blocking(bp.isa).mc;
    match bp.isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => packed_avx512(bp, mc, m, cols, alpha, a, beta, c, ldc),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => packed_avx2(bp, mc, m, cols, alpha, a, beta, c, ldc),
        _ => packed_blocked::<Scalar, { params::SCALAR_MR }, { params::SCALAR_NV }>(
            bp, mc, m, cols, alpha, a, beta, c, ldc, None,
        ),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn packed_avx512(
    bp: &PackedB, mc: usize, m: usize, cols: Range<usize>, alpha: f32, a: View, beta: f32, c: *mut f32, ldc: usize,
) {
    packed_blocked::<crate::simd::Avx512, { params::AVX512_MR }, { params::AVX512_NV }>(
        bp,
        mc,
        m,
        cols,
        alpha,
        a,
        beta,
        c,
        ldc,
        Some(super::pack::transpose16_rows_avx512),
    )
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn packed_avx2(
    bp: &PackedB, mc: usize, m: usize, cols: Range<usize>, alpha: f32, a: View, beta: f32, c: *mut f32, ldc: usize,
) {
    packed_blocked::<crate::simd::Avx2, { params::AVX2_MR }, { params::AVX2_NV }>(
        bp, mc, m, cols, alpha, a, beta, c, ldc, None,
    )
}

/// MC -> depth chunk -> NR -> KC -> MR over prepacked B panels (module docs). `k, m > 0`, `cols` non-empty,
/// NR-aligned start.
///
/// Unlike the packing product, A is packed for a whole depth chunk up front (per MC block) and the depth loop
/// runs *inside* the column loop: the `mcb x NR` strip of C a column panel produces (8 KiB at m = 64) then
/// stays in L1 over the chunk's depth blocks, instead of the whole `m x n` C (1 MiB for a 64 x 4096 layer)
/// going back and forth to L2 once per depth block.
///
/// The chunk is as deep as keeps the packed A block within [`params::prepacked_a_block_bytes`] (half of L2),
/// in whole depth blocks: all of k for the models' layers on a 2 MiB L2. When k is deeper than that (the LSTM's
/// `dx`, k = 4096) C goes to L2 once per chunk, but every panel of B is still read once per MC block. Before,
/// the MC block shrank instead (to 64 rows at k = 4096), so at batch 256 the 16 MiB of B were streamed four
/// times.
#[inline(always)]
#[allow(clippy::too_many_arguments, unused_labels)]
unsafe fn packed_blocked<S: Simd, const MR: usize, const NV: usize>(
    bp: &PackedB, mc: usize, m: usize, cols: Range<usize>, alpha: f32, a: View, beta: f32, c: *mut f32, ldc: usize,
    transpose_rows: Option<super::pack::TransposeRows>,
) {
    let nr = NV * S::LANES;
    debug_assert_eq!(nr, bp.nr);
    let (k, kc) = (bp.k, bp.kc);
    let mc = mc.div_ceil(MR) * MR;
    let mc_pad = mc.min(m.div_ceil(MR) * MR);
    // Depth chunk: whole depth blocks (the panels are laid out per block of `kc`), at least one.
    let chunk = ((params::prepacked_a_block_bytes() / (4 * mc_pad)) / kc).max(1) * kc;
    let pa = scratch_region(mc_pad * chunk.min(k));
    let mode = panel_prefetch();
    let (prefetch, spread) = (mode != PanelPrefetch::Off, mode == PanelPrefetch::Spread);
    'mc: for ic in (0..m).step_by(mc) {
        let mcb = mc.min(m - ic);
        let mcb_pad = mcb.div_ceil(MR) * MR;
        'chunk: for k0 in (0..k).step_by(chunk) {
            let k1 = (k0 + chunk).min(k);
            // Depth block pc of the A block at pa + (pc - k0) * mcb_pad (MR-row panels of kcb, panel ir at
            // ir * kcb).
            for pc in (k0..k1).step_by(kc) {
                pack_a::<MR>(a, ic, mcb, pc, kc.min(k - pc), pa.add((pc - k0) * mcb_pad), transpose_rows);
            }
            'nr: for jr in cols.clone().step_by(nr) {
                let nr_eff = nr.min(cols.end - jr);
                'kc: for pc in (k0..k1).step_by(kc) {
                    let kcb = kc.min(k - pc);
                    // C accumulates over the depth blocks: only the first applies the caller's beta.
                    let beta_eff = if pc == 0 { beta } else { 1.0 };
                    let panel = bp.ptr().add(pc * bp.n_pad + jr * kcb);
                    let pa_block = pa.add((pc - k0) * mcb_pad);
                    // The panel used next (this column panel's next depth block, else the next column panel's
                    // first of this chunk) is not adjacent in memory, and the hardware prefetchers stop at 4 KiB
                    // pages: ask for it into L2 while this one computes, each row tile a share of its cache lines
                    // ([`panel_prefetch`]: spread through the tile's depth loop, or as a burst before it; `lines`
                    // is 0 when off).
                    let (next, next_kcb) = if !prefetch {
                        (bp.ptr(), 0)
                    } else if pc + kc < k1 {
                        let nk = kc.min(k - pc - kc);
                        (bp.ptr().wrapping_add((pc + kc) * bp.n_pad + jr * nk), nk)
                    } else if jr + nr < cols.end {
                        let nk = kc.min(k - k0);
                        (bp.ptr().wrapping_add(k0 * bp.n_pad + (jr + nr) * nk), nk)
                    } else {
                        (bp.ptr(), 0)
                    };
                    let (lines, tiles) = (next_kcb * nr / 16, mcb.div_ceil(MR));
                    'mr: for ir in (0..mcb).step_by(MR) {
                        let t = ir / MR;
                        #[cfg(target_arch = "x86_64")]
                        if !spread {
                            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T1};
                            for l in (t * lines / tiles)..((t + 1) * lines / tiles) {
                                _mm_prefetch::<_MM_HINT_T1>(next.wrapping_add(l * 16) as *const i8);
                            }
                        }
                        let pf = if spread && lines > 0 {
                            next.wrapping_add(t * lines / tiles * 16)
                        } else {
                            std::ptr::null()
                        };
                        let c_tile = c.add((ic + ir) * ldc + jr);
                        let c_next = if ir + MR < mcb {
                            c_tile.wrapping_add(MR * ldc)
                        } else {
                            c.wrapping_add(ic * ldc + jr + if pc + kc < k1 { 0 } else { nr })
                        };
                        microkernel_pf::<S, MR, NV>(
                            kcb,
                            pa_block.add(ir * kcb),
                            panel,
                            c_tile,
                            ldc,
                            alpha,
                            beta_eff,
                            MR.min(mcb - ir),
                            nr_eff,
                            c_next,
                            pf,
                        );
                    }
                }
            }
        }
    }
}

/// How [`sgemm_packed`] software-prefetches the next B panel into L2 while the current one computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PanelPrefetch {
    /// No software prefetch of B.
    Off,
    /// A share of the next panel's cache lines as one run of prefetches before each row tile.
    Burst,
    /// The same share, two lines every 4 depth steps inside the microkernel's loop, between the FMAs.
    Spread,
}

impl PanelPrefetch {
    pub fn name(self) -> &'static str {
        match self {
            PanelPrefetch::Off => "off",
            PanelPrefetch::Burst => "burst",
            PanelPrefetch::Spread => "spread",
        }
    }

    /// `off`, `burst` (also `on`, its earlier name) or `spread`, any case.
    pub fn parse(s: &str) -> Option<PanelPrefetch> {
        match s.trim().to_ascii_lowercase().as_str() {
            "off" => Some(PanelPrefetch::Off),
            "burst" | "on" => Some(PanelPrefetch::Burst),
            "spread" => Some(PanelPrefetch::Spread),
            _ => None,
        }
    }
}

/// The B-panel prefetch of [`sgemm_packed`] ([`PanelPrefetch`]): `PHASEWISE_PREPACKED_PREFETCH=off|burst|spread`
/// if set, else `Spread`.
///
/// The panels of the depth-inside-columns order are not adjacent and the hardware prefetchers stop at 4 KiB
/// pages, so the next panel is asked for while the current one computes. As a burst (up to 85 prefetches
/// before each of the 6 row tiles of a 64-row block) it helped on the Xeon of the first sessions but cost on
/// AMD Zen 5, where the burst seems to queue behind the tile's own demand loads: off was 1.06-1.19x faster on
/// the LSTM-sized products. Spread through the depth loop, on the same Zen 5 (`tune prefetch-ab TT M N K
/// spread off`, prepacked B, one thread, thread CPU time, 3-6 alternating rounds a shape over two runs, training
/// stopped, the VM's neighbours not), it is faster than off in nearly every round: 1.14-1.59x at 64 x 4096 x
/// 1024 (the LSTM forward), 1.12-1.49x at the LSTM's `dx` (64 x 1024 x 4096), 1.18-1.40x at 64 x 4096 x 544,
/// 1.07-1.59x at batch 32, 1.05-1.15x at 256 x 4096 x 1024 and 0.96-1.10x at 256 x 4096 x 544, 1.00-1.03x on
/// the small layers whose B stays in cache; the AVX2 kernel on that machine 1.14-1.35x at batch 64 and
/// 1.00-1.04x at 256. (Limiting the prefetch to the first tiles that cover the panel, so that no tile repeats
/// another's lines at batch 256, measured no better.)
/// Spread against burst has not been measured on Intel. Chosen on first use and cached; an unknown value
/// falls back to the default with a warning on stderr. Results do not depend on it (a prefetch changes no
/// value).
pub fn panel_prefetch() -> PanelPrefetch {
    use std::sync::atomic::Ordering::Relaxed;
    if let Some(m) = from_code(PANEL_PREFETCH.load(Relaxed)) {
        return m;
    }
    let default = PanelPrefetch::Spread;
    let mode = match std::env::var("PHASEWISE_PREPACKED_PREFETCH") {
        Ok(v) if !v.is_empty() => PanelPrefetch::parse(&v).unwrap_or_else(|| {
            eprintln!(
                "warning: PHASEWISE_PREPACKED_PREFETCH={v:?} is not one of off|burst|spread; using {}",
                default.name()
            );
            default
        }),
        _ => default,
    };
    // A race of two first calls stores the same value twice.
    PANEL_PREFETCH.store(code(mode), Relaxed);
    mode
}

fn code(m: PanelPrefetch) -> u8 {
    match m {
        PanelPrefetch::Off => 1,
        PanelPrefetch::Burst => 2,
        PanelPrefetch::Spread => 3,
    }
}

fn from_code(c: u8) -> Option<PanelPrefetch> {
    match c {
        1 => Some(PanelPrefetch::Off),
        2 => Some(PanelPrefetch::Burst),
        3 => Some(PanelPrefetch::Spread),
        _ => None,
    }
}

/// 0: not chosen yet; else [`code`] of the mode.
static PANEL_PREFETCH: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

/// Sets [`panel_prefetch`] for the rest of the process (the `tune` A/B; not for library users).
#[doc(hidden)]
pub fn set_panel_prefetch_for_tuning(mode: PanelPrefetch) {
    PANEL_PREFETCH.store(code(mode), std::sync::atomic::Ordering::Relaxed);
}
