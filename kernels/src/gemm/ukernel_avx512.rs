//! The AVX-512 microkernel, 12 x 32, written out in `asm!` (the generic `microkernel::<Avx512, 12, 2>` body is
//! kept for the other ISAs and as the comparison, [`super::microkernel_variant_avx512`]).
//!
//! Why asm. The generic body compiles (objdump of the `tune` example) to a depth loop of one step per
//! iteration, accumulators in registers and no spills: 2 `vmovups` of B, 12 `vbroadcastss zmm, [a]`, 24
//! register-only `vfmadd231ps`, 2 pointer increments and the loop branch, 41 instructions and 38 fused-domain
//! uops per 24 FMAs. Here each broadcast is folded into the FMA's memory operand,
//! `vfmadd231ps zmm, zmm, dword ptr [a]{1to16}`: 2 loads + 24 micro-fused FMAs per step, 26 uops per 24 FMAs
//! (the minimum for this tile), the loop unrolled by 4.
//!
//! Measured on L1-resident panels (k = 192, `tune ukernel-ab`: generic body and this kernel alternating in one
//! process with the register-only FMA probe, thread CPU time, 9 runs of 20-40 rounds, load average 3.8-5): in
//! the median round the generic body ran at 67-84% of that round's probe (median of the runs 71%) and this
//! kernel at 77-93% (80%), 1.10-1.22x faster (1.14x). In the best round of a run the generic body reached
//! 70-98% and this kernel 79-99%: on a quiet core the generic body is not far off. This VM has no hardware counters (`perf stat`: cycles not supported), so the reason the extra
//! uops cost that much when the machine is busy is not measured; the figures are consistent with the core's
//! issue slots (or the host's other hyperthread) being shared. A variant with the broadcasts separate
//! (variant 0, the generic schedule in this asm, unrolled) measured like the generic body (70-82%), so the
//! unrolling is not what helps: the folded broadcasts are. Software prefetch of the A panel 1 KiB ahead (3
//! `prefetcht0` per iteration) measured within noise on the GEMM shapes and was left out.
//!
//! **Which form runs depends on the core** ([`broadcast_form`]). The figures above are from the Intel Xeon
//! (Emerald Rapids class) the kernel was written on. On AMD Zen 5 (EPYC, family 26, KVM; machine
//! otherwise idle, `tune ukernel 192 V` and `tune ukernel-ab 192 10`) it is the other way round: the folded
//! form ran at 79-80% of the FMA probe, the separate broadcasts (variant 0) at 98%, and the generic body at
//! 94-95%; in 10 alternating rounds the folded form was 0.74-0.93x the generic body. Through whole products
//! the separate form lifted the training shapes by 7-13% and the 1024^3 and 2048^3 squares by 10-15% on
//! that machine (docs/BENCHMARKS.md). So AMD gets `Separate` and every other vendor `Folded`;
//! `PHASEWISE_AVX512_BROADCAST=folded|separate` overrides the choice, and the two forms give bit-identical
//! results (test `avx512_broadcast_forms_agree_on_every_edge`), so the choice is never a numerical one.
//!
//! Registers: accumulators zmm0..zmm23 (row `i` in zmm(2i), zmm(2i+1): columns 0..16 and 16..32), B row in
//! zmm24/zmm25; the folded broadcasts need no register, the separate ones use zmm26..zmm29 in turn. The depth loop runs 4 steps per iteration (A advances
//! 4 * 48 bytes, B 4 * 128), then the `k % 4` rest one step at a time.
//!
//! Row edges: a tile of `mr <= 8` (or `<= 4`) rows runs an 8-row (4-row) copy of the loop that skips the FMAs of
//! the zero-padded rows, reading the same MR = 12 packed A panel: at batch 64 the sixth tile of every column
//! has 4 rows, and computing it as a full 12-row tile was 1/9 of the work for nothing (1/9 at batch 32,
//! 3 + 8 rows). Column edges (`nr < 32`) compute the full width on the zero-padded B panel and store masked.
//! C outside the tile is never touched; `beta == 0` stores `alpha * acc` without reading C.

#![cfg(target_arch = "x86_64")]

use std::arch::asm;
use std::arch::x86_64::*;

pub(crate) const MR: usize = 12;
pub(crate) const NR: usize = 32;

// One row `i` of step `s`, the broadcast folded into both FMAs' memory operand (`{{1to16}}` is `{1to16}` once
// asm! has read its template).
#[rustfmt::skip]
macro_rules! row_emb {
    ($s:literal, $i:literal, $lo:literal, $hi:literal, $t:literal) => { concat!(
        "vfmadd231ps zmm", $lo, ", zmm24, dword ptr [{pa} + 48*", $s, " + 4*", $i, "]{{1to16}}\n",
        "vfmadd231ps zmm", $hi, ", zmm25, dword ptr [{pa} + 48*", $s, " + 4*", $i, "]{{1to16}}\n",
    ) };
}
// The same row with a separate broadcast into register `t` (what the generic body compiles to; variant 0).
#[rustfmt::skip]
macro_rules! row_bc {
    ($s:literal, $i:literal, $lo:literal, $hi:literal, $t:literal) => { concat!(
        "vbroadcastss zmm", $t, ", dword ptr [{pa} + 48*", $s, " + 4*", $i, "]\n",
        "vfmadd231ps zmm", $lo, ", zmm24, zmm", $t, "\n",
        "vfmadd231ps zmm", $hi, ", zmm25, zmm", $t, "\n",
    ) };
}
// Depth step `s` of the unrolled loop over the first 4, 8 or 12 rows.
#[rustfmt::skip]
macro_rules! step {
    ($row:ident, $s:literal, 4) => { concat!(
        "vmovups zmm24, zmmword ptr [{pb} + 128*", $s, "]\n",
        "vmovups zmm25, zmmword ptr [{pb} + 128*", $s, " + 64]\n",
        $row!($s, 0, 0, 1, 26), $row!($s, 1, 2, 3, 27), $row!($s, 2, 4, 5, 28), $row!($s, 3, 6, 7, 29),
    ) };
    ($row:ident, $s:literal, 8) => { concat!(
        step!($row, $s, 4),
        $row!($s, 4, 8, 9, 26), $row!($s, 5, 10, 11, 27), $row!($s, 6, 12, 13, 28), $row!($s, 7, 14, 15, 29),
    ) };
    ($row:ident, $s:literal, 12) => { concat!(
        step!($row, $s, 8),
        $row!($s, 8, 16, 17, 26), $row!($s, 9, 18, 19, 27), $row!($s, 10, 20, 21, 28), $row!($s, 11, 22, 23, 29),
    ) };
}
#[rustfmt::skip]
macro_rules! zero_acc {
    () => { concat!(
        "vxorps xmm0, xmm0, xmm0\n", "vxorps xmm1, xmm1, xmm1\n", "vxorps xmm2, xmm2, xmm2\n",
        "vxorps xmm3, xmm3, xmm3\n", "vxorps xmm4, xmm4, xmm4\n", "vxorps xmm5, xmm5, xmm5\n",
        "vxorps xmm6, xmm6, xmm6\n", "vxorps xmm7, xmm7, xmm7\n", "vxorps xmm8, xmm8, xmm8\n",
        "vxorps xmm9, xmm9, xmm9\n", "vxorps xmm10, xmm10, xmm10\n", "vxorps xmm11, xmm11, xmm11\n",
        "vxorps xmm12, xmm12, xmm12\n", "vxorps xmm13, xmm13, xmm13\n", "vxorps xmm14, xmm14, xmm14\n",
        "vxorps xmm15, xmm15, xmm15\n", "vpxord zmm16, zmm16, zmm16\n", "vpxord zmm17, zmm17, zmm17\n",
        "vpxord zmm18, zmm18, zmm18\n", "vpxord zmm19, zmm19, zmm19\n", "vpxord zmm20, zmm20, zmm20\n",
        "vpxord zmm21, zmm21, zmm21\n", "vpxord zmm22, zmm22, zmm22\n", "vpxord zmm23, zmm23, zmm23\n",
    ) };
}

// The whole depth loop: zero the 24 accumulators (all of them, so every output register is written), `k4`
// iterations of 4 steps, then `kr` single steps. Reads memory only. The second form also asks for two cache
// lines at `pf` into L2 in every 4-step iteration (`pf` advancing 128 bytes), spreading the prefetch of the
// next B panel through the FMAs instead of issuing it as one burst before the tile.
macro_rules! depth_loop {
    ($row:ident, $rows:tt, $k4:ident, $kr:ident, $pa:ident, $pb:ident, $acc:ident) => {
        depth_loop!(@asm $row, $rows, $k4, $kr, $pa, $pb, $acc, "", ;)
    };
    ($row:ident, $rows:tt, $k4:ident, $kr:ident, $pa:ident, $pb:ident, $acc:ident, $pf:ident) => {
        depth_loop!(@asm $row, $rows, $k4, $kr, $pa, $pb, $acc,
            "prefetcht1 byte ptr [{pf}]\nprefetcht1 byte ptr [{pf} + 64]\nadd {pf}, 128\n",
            ; pf = inout(reg) $pf => _,)
    };
    (@asm $row:ident, $rows:tt, $k4:ident, $kr:ident, $pa:ident, $pb:ident, $acc:ident, $pfi:expr, ; $($pfop:tt)*) => {
        asm!(
            zero_acc!(),
            "test {k4}, {k4}",
            "jz 3f",
            ".p2align 5",
            "2:",
            step!($row, 0, $rows),
            step!($row, 1, $rows),
            $pfi,
            step!($row, 2, $rows),
            step!($row, 3, $rows),
            "add {pa}, 192",
            "add {pb}, 512",
            "dec {k4}",
            "jnz 2b",
            "3:",
            "test {kr}, {kr}",
            "jz 5f",
            "4:",
            step!($row, 0, $rows),
            "add {pa}, 48",
            "add {pb}, 128",
            "dec {kr}",
            "jnz 4b",
            "5:",
            k4 = inout(reg) $k4 => _,
            kr = inout(reg) $kr => _,
            pa = inout(reg) $pa => _,
            pb = inout(reg) $pb => _,
            $($pfop)*
            out("zmm0") $acc[0], out("zmm1") $acc[1], out("zmm2") $acc[2], out("zmm3") $acc[3],
            out("zmm4") $acc[4], out("zmm5") $acc[5], out("zmm6") $acc[6], out("zmm7") $acc[7],
            out("zmm8") $acc[8], out("zmm9") $acc[9], out("zmm10") $acc[10], out("zmm11") $acc[11],
            out("zmm12") $acc[12], out("zmm13") $acc[13], out("zmm14") $acc[14], out("zmm15") $acc[15],
            out("zmm16") $acc[16], out("zmm17") $acc[17], out("zmm18") $acc[18], out("zmm19") $acc[19],
            out("zmm20") $acc[20], out("zmm21") $acc[21], out("zmm22") $acc[22], out("zmm23") $acc[23],
            out("zmm24") _, out("zmm25") _, out("zmm26") _, out("zmm27") _, out("zmm28") _, out("zmm29") _,
            options(nostack, readonly),
        )
    };
}

/// How the kernel gets each A value into the 16 lanes: two schedules of the same 24 FMAs per depth step, with
/// bit-identical results (each lane is `fma(a_i, b_j, acc)` either way). Which is faster depends on the core
/// (module docs), so it is chosen once per process by [`broadcast_form`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BroadcastForm {
    /// `vfmadd231ps zmm, zmm, [a]{1to16}`: 26 uops per step. Faster on the Intel cores measured.
    Folded,
    /// `vbroadcastss zmm, [a]` then two register FMAs: 38 uops per step. Faster on AMD Zen 5.
    Separate,
}

impl BroadcastForm {
    pub fn name(self) -> &'static str {
        match self {
            BroadcastForm::Folded => "folded",
            BroadcastForm::Separate => "separate",
        }
    }

    pub fn parse(s: &str) -> Option<BroadcastForm> {
        match s.trim().to_ascii_lowercase().as_str() {
            "folded" => Some(BroadcastForm::Folded),
            "separate" => Some(BroadcastForm::Separate),
            _ => None,
        }
    }
}

/// The CPU vendor string of `cpuid` leaf 0 (`"GenuineIntel"`, `"AuthenticAMD"`, ...).
pub fn cpu_vendor() -> String {
    // Leaf 0 exists on every x86-64 CPU (and `__cpuid` is a safe function on this toolchain).
    let r = __cpuid(0);
    let mut v = Vec::with_capacity(12);
    for w in [r.ebx, r.edx, r.ecx] {
        v.extend_from_slice(&w.to_le_bytes());
    }
    String::from_utf8_lossy(&v).into_owned()
}

static FORM: std::sync::OnceLock<BroadcastForm> = std::sync::OnceLock::new();

/// The broadcast form every AVX-512 product uses: `PHASEWISE_AVX512_BROADCAST=folded|separate` if set, else
/// `Separate` on AMD and `Folded` elsewhere (the measurements behind the default are in the module docs).
/// Chosen once and cached; an unknown value falls back to the default with a warning on stderr.
pub fn broadcast_form() -> BroadcastForm {
    *FORM.get_or_init(|| {
        let default = if cpu_vendor() == "AuthenticAMD" { BroadcastForm::Separate } else { BroadcastForm::Folded };
        match std::env::var("PHASEWISE_AVX512_BROADCAST") {
            Ok(v) if !v.is_empty() => BroadcastForm::parse(&v).unwrap_or_else(|| {
                eprintln!(
                    "warning: PHASEWISE_AVX512_BROADCAST={v:?} is not one of folded|separate; using {}",
                    default.name()
                );
                default
            }),
            _ => default,
        }
    })
}

/// `C[0..mr, 0..nr] = alpha * Apanel * Bpanel + beta * C` for one 12 x 32 tile, with the contract of
/// [`super::ukernel::microkernel`] (`pa`: packed `12 x k`, `pb`: packed `k x 32`, both zero-padded).
/// `VARIANT` 1 is [`BroadcastForm::Folded`], 0 is [`BroadcastForm::Separate`].
#[target_feature(enable = "avx512f")]
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn kernel_12x32<const VARIANT: u32>(
    k: usize, pa: *const f32, pb: *const f32, c: *mut f32, ldc: usize, alpha: f32, beta: f32, mr: usize, nr: usize,
    c_next: *const f32, pf: *const f32,
) {
    debug_assert!((1..=MR).contains(&mr) && (1..=NR).contains(&nr));
    // Ask for the next tile's C now (see `microkernel_generic`): prefetches never fault.
    for i in 0..MR {
        let row = c_next.wrapping_add(i * ldc) as *const i8;
        _mm_prefetch::<_MM_HINT_T0>(row);
        _mm_prefetch::<_MM_HINT_T0>(row.wrapping_add(4 * NR - 1));
    }
    let mut acc = [_mm512_setzero_ps(); 24];
    let (k4, kr) = (k / 4, k % 4);
    if !pf.is_null() {
        let pf = pf as *const i8;
        if VARIANT == 0 {
            if mr > 8 {
                depth_loop!(row_bc, 12, k4, kr, pa, pb, acc, pf);
            } else if mr > 4 {
                depth_loop!(row_bc, 8, k4, kr, pa, pb, acc, pf);
            } else {
                depth_loop!(row_bc, 4, k4, kr, pa, pb, acc, pf);
            }
        } else if mr > 8 {
            depth_loop!(row_emb, 12, k4, kr, pa, pb, acc, pf);
        } else if mr > 4 {
            depth_loop!(row_emb, 8, k4, kr, pa, pb, acc, pf);
        } else {
            depth_loop!(row_emb, 4, k4, kr, pa, pb, acc, pf);
        }
    } else if VARIANT == 0 {
        if mr > 8 {
            depth_loop!(row_bc, 12, k4, kr, pa, pb, acc);
        } else if mr > 4 {
            depth_loop!(row_bc, 8, k4, kr, pa, pb, acc);
        } else {
            depth_loop!(row_bc, 4, k4, kr, pa, pb, acc);
        }
    } else if mr > 8 {
        depth_loop!(row_emb, 12, k4, kr, pa, pb, acc);
    } else if mr > 4 {
        depth_loop!(row_emb, 8, k4, kr, pa, pb, acc);
    } else {
        depth_loop!(row_emb, 4, k4, kr, pa, pb, acc);
    }
    let va = _mm512_set1_ps(alpha);
    if mr == MR && nr == NR {
        // Full tile: constant indices, so the accumulators stay in their registers.
        if beta == 0.0 {
            for i in 0..MR {
                let crow = c.add(i * ldc);
                _mm512_storeu_ps(crow, _mm512_mul_ps(acc[2 * i], va));
                _mm512_storeu_ps(crow.add(16), _mm512_mul_ps(acc[2 * i + 1], va));
            }
        } else {
            let vb = _mm512_set1_ps(beta);
            for i in 0..MR {
                let crow = c.add(i * ldc);
                let x0 = _mm512_mul_ps(acc[2 * i], va);
                let x1 = _mm512_mul_ps(acc[2 * i + 1], va);
                _mm512_storeu_ps(crow, _mm512_fmadd_ps(_mm512_loadu_ps(crow), vb, x0));
                _mm512_storeu_ps(crow.add(16), _mm512_fmadd_ps(_mm512_loadu_ps(crow.add(16)), vb, x1));
            }
        }
        return;
    }
    // Edge tile: rows from `mr` on are not stored; columns from `nr` on are masked off (a masked-off lane is
    // neither read nor written, and faults are suppressed for it).
    let vb = _mm512_set1_ps(beta);
    let m0 = ((1u32 << nr.min(16)) - 1) as u16;
    let m1 = ((1u32 << (nr.max(16) - 16)) - 1) as u16;
    for i in 0..mr {
        let c0 = c.add(i * ldc);
        let c1 = c0.wrapping_add(16);
        let x0 = _mm512_mul_ps(acc[2 * i], va);
        let x1 = _mm512_mul_ps(acc[2 * i + 1], va);
        if beta == 0.0 {
            _mm512_mask_storeu_ps(c0, m0, x0);
            _mm512_mask_storeu_ps(c1, m1, x1);
        } else {
            _mm512_mask_storeu_ps(c0, m0, _mm512_fmadd_ps(_mm512_maskz_loadu_ps(m0, c0), vb, x0));
            _mm512_mask_storeu_ps(c1, m1, _mm512_fmadd_ps(_mm512_maskz_loadu_ps(m1, c1), vb, x1));
        }
    }
}
