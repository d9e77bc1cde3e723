//! The AVX-512 12 x 32 microkernel written out in `asm!` (experiment variants while measuring).

#![cfg(target_arch = "x86_64")]

use std::arch::asm;
use std::arch::x86_64::*;

pub(crate) const MR: usize = 12;
pub(crate) const NR: usize = 32;
pub(crate) const DEFAULT: u32 = 1;

// One row `i` of step `s`, broadcast into a register `t` then two FMAs.
macro_rules! row_bc {
    ($s:literal, $i:literal, $lo:literal, $hi:literal, $t:literal) => {
        concat!(
            "vbroadcastss zmm",
            $t,
            ", dword ptr [{pa} + 48*",
            $s,
            " + 4*",
            $i,
            "]\n",
            "vfmadd231ps zmm",
            $lo,
            ", zmm24, zmm",
            $t,
            "\n",
            "vfmadd231ps zmm",
            $hi,
            ", zmm25, zmm",
            $t,
            "\n",
        )
    };
}
// One row `i` of step `s`, the broadcast folded into both FMAs' memory operand.
macro_rules! row_emb {
    ($s:literal, $i:literal, $lo:literal, $hi:literal, $t:literal) => {
        concat!(
            "vfmadd231ps zmm",
            $lo,
            ", zmm24, dword ptr [{pa} + 48*",
            $s,
            " + 4*",
            $i,
            "]{{1to16}}\n",
            "vfmadd231ps zmm",
            $hi,
            ", zmm25, dword ptr [{pa} + 48*",
            $s,
            " + 4*",
            $i,
            "]{{1to16}}\n",
        )
    };
}
// Rows 0..6 with separate broadcasts, 6..12 folded.
macro_rules! row_mix {
    ($s:literal, 0, $lo:literal, $hi:literal, $t:literal) => {
        row_bc!($s, 0, $lo, $hi, $t)
    };
    ($s:literal, 2, $lo:literal, $hi:literal, $t:literal) => {
        row_bc!($s, 2, $lo, $hi, $t)
    };
    ($s:literal, 4, $lo:literal, $hi:literal, $t:literal) => {
        row_bc!($s, 4, $lo, $hi, $t)
    };
    ($s:literal, 6, $lo:literal, $hi:literal, $t:literal) => {
        row_bc!($s, 6, $lo, $hi, $t)
    };
    ($s:literal, 8, $lo:literal, $hi:literal, $t:literal) => {
        row_bc!($s, 8, $lo, $hi, $t)
    };
    ($s:literal, 10, $lo:literal, $hi:literal, $t:literal) => {
        row_bc!($s, 10, $lo, $hi, $t)
    };
    ($s:literal, $i:literal, $lo:literal, $hi:literal, $t:literal) => {
        row_emb!($s, $i, $lo, $hi, $t)
    };
}
macro_rules! step {
    ($row:ident, $s:literal) => {
        concat!(
            "vmovups zmm24, zmmword ptr [{pb} + 128*",
            $s,
            "]\n",
            "vmovups zmm25, zmmword ptr [{pb} + 128*",
            $s,
            " + 64]\n",
            $row!($s, 0, 0, 1, 26),
            $row!($s, 1, 2, 3, 27),
            $row!($s, 2, 4, 5, 28),
            $row!($s, 3, 6, 7, 29),
            $row!($s, 4, 8, 9, 26),
            $row!($s, 5, 10, 11, 27),
            $row!($s, 6, 12, 13, 28),
            $row!($s, 7, 14, 15, 29),
            $row!($s, 8, 16, 17, 26),
            $row!($s, 9, 18, 19, 27),
            $row!($s, 10, 20, 21, 28),
            $row!($s, 11, 22, 23, 29),
        )
    };
}
macro_rules! zero_acc {
    () => {
        concat!(
            "vxorps xmm0, xmm0, xmm0\n",
            "vxorps xmm1, xmm1, xmm1\n",
            "vxorps xmm2, xmm2, xmm2\n",
            "vxorps xmm3, xmm3, xmm3\n",
            "vxorps xmm4, xmm4, xmm4\n",
            "vxorps xmm5, xmm5, xmm5\n",
            "vxorps xmm6, xmm6, xmm6\n",
            "vxorps xmm7, xmm7, xmm7\n",
            "vxorps xmm8, xmm8, xmm8\n",
            "vxorps xmm9, xmm9, xmm9\n",
            "vxorps xmm10, xmm10, xmm10\n",
            "vxorps xmm11, xmm11, xmm11\n",
            "vxorps xmm12, xmm12, xmm12\n",
            "vxorps xmm13, xmm13, xmm13\n",
            "vxorps xmm14, xmm14, xmm14\n",
            "vxorps xmm15, xmm15, xmm15\n",
            "vpxord zmm16, zmm16, zmm16\n",
            "vpxord zmm17, zmm17, zmm17\n",
            "vpxord zmm18, zmm18, zmm18\n",
            "vpxord zmm19, zmm19, zmm19\n",
            "vpxord zmm20, zmm20, zmm20\n",
            "vpxord zmm21, zmm21, zmm21\n",
            "vpxord zmm22, zmm22, zmm22\n",
            "vpxord zmm23, zmm23, zmm23\n",
        )
    };
}

macro_rules! kernel_asm {
    ($row:ident, $pf:literal, $k4:ident, $kr:ident, $pa:ident, $pb:ident, $acc:ident) => {
        asm!(
            zero_acc!(),
            "test {k4}, {k4}",
            "jz 3f",
            ".p2align 5",
            "2:",
            $pf,
            step!($row, 0),
            step!($row, 1),
            step!($row, 2),
            step!($row, 3),
            "add {pa}, 192",
            "add {pb}, 512",
            "dec {k4}",
            "jnz 2b",
            "3:",
            "test {kr}, {kr}",
            "jz 5f",
            "4:",
            step!($row, 0),
            "add {pa}, 48",
            "add {pb}, 128",
            "dec {kr}",
            "jnz 4b",
            "5:",
            k4 = inout(reg) $k4 => _,
            kr = inout(reg) $kr => _,
            pa = inout(reg) $pa => _,
            pb = inout(reg) $pb => _,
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

/// `C[0..mr, 0..nr] = alpha * Apanel * Bpanel + beta * C` (see `ukernel.rs`). `VARIANT`: 0 = separate
/// broadcasts, 1 = folded broadcasts, 2 = separate + A prefetch, 3 = folded + A prefetch.
#[target_feature(enable = "avx512f")]
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn kernel_12x32<const VARIANT: u32>(
    k: usize, pa: *const f32, pb: *const f32, c: *mut f32, ldc: usize, alpha: f32, beta: f32, mr: usize, nr: usize,
    c_next: *const f32,
) {
    for i in 0..MR {
        let row = c_next.wrapping_add(i * ldc) as *const i8;
        _mm_prefetch::<_MM_HINT_T0>(row);
        _mm_prefetch::<_MM_HINT_T0>(row.wrapping_add(4 * NR - 1));
    }
    let mut acc = [_mm512_setzero_ps(); 24];
    let (k4, kr) = (k / 4, k % 4);
    match VARIANT {
        0 => kernel_asm!(row_bc, "", k4, kr, pa, pb, acc),
        1 => kernel_asm!(row_emb, "", k4, kr, pa, pb, acc),
        4 => kernel_asm!(row_mix, "", k4, kr, pa, pb, acc),
        5 => kernel_asm!(
            row_emb,
            "prefetcht0 [{pa} + 1536]\nprefetcht0 [{pa} + 1600]\nprefetcht0 [{pa} + 1664]",
            k4,
            kr,
            pa,
            pb,
            acc
        ),
        2 => kernel_asm!(
            row_bc,
            "prefetcht0 [{pa} + 768]\nprefetcht0 [{pa} + 832]\nprefetcht0 [{pa} + 896]",
            k4,
            kr,
            pa,
            pb,
            acc
        ),
        _ => kernel_asm!(
            row_emb,
            "prefetcht0 [{pa} + 768]\nprefetcht0 [{pa} + 832]\nprefetcht0 [{pa} + 896]",
            k4,
            kr,
            pa,
            pb,
            acc
        ),
    }
    let va = _mm512_set1_ps(alpha);
    if mr == MR && nr == NR {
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
    // Edge tile: rows beyond `mr` skipped, the columns masked.
    let vb = _mm512_set1_ps(beta);
    let m0 = ((1u64 << nr.min(16)) - 1) as u16;
    let m1 = ((1u64 << nr.saturating_sub(16)) - 1) as u16;
    for i in 0..mr {
        let crow = c.add(i * ldc);
        let x0 = _mm512_mul_ps(acc[2 * i], va);
        let x1 = _mm512_mul_ps(acc[2 * i + 1], va);
        if beta == 0.0 {
            _mm512_mask_storeu_ps(crow, m0, x0);
            _mm512_mask_storeu_ps(crow.add(16), m1, x1);
        } else {
            let c0 = _mm512_maskz_loadu_ps(m0, crow);
            let c1 = _mm512_maskz_loadu_ps(m1, crow.wrapping_add(16));
            _mm512_mask_storeu_ps(crow, m0, _mm512_fmadd_ps(c0, vb, x0));
            _mm512_mask_storeu_ps(crow.wrapping_add(16), m1, _mm512_fmadd_ps(c1, vb, x1));
        }
    }
}
