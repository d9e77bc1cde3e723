//! Register blocking (MR x NR) and cache blocking (MC, KC, NC) per ISA: the one place these numbers live.
//!
//! The machine they are derived for (`lscpu`, Xeon "Emerald Rapids" class, KVM): per core L1d 48 KiB,
//! L2 2 MiB; L3 300 MiB shared; 2 cores; 2 FMA units of 512 bits per core. The two L2 budgets below
//! ([`b_block_l2_bytes`], [`prepacked_a_block_bytes`]) follow the L2 of the CPU the code runs on
//! ([`caches`]). Checked on a second machine (AMD EPYC Zen 5, KVM: L1d 48 KiB, L2 1 MiB, L3 32
//! MiB; `tune`, alternating): MC = 420 against 840 on 1024^3, 2048^3 and `TN 4096 x 1024 x 64` measured
//! within noise either way, so MC, KC and NC stay as derived here.
//!
//! Loop order of the macrokernel (see `gemm/mod.rs`): NC (columns of C) -> KC (depth) -> MC (rows of C) ->
//! NR (micro-panel of packed B) -> MR (micro-panel of packed A). Who lives where:
//! * one packed B micro-panel, `KC x NR`, is reused by every A micro-panel of the MC block: it must stay in
//!   **L1**, together with the A micro-panel `MR x KC` that streams past it;
//! * the packed A block, `MC x KC`, is reused by every B micro-panel of the NC block: it lives in **L2**;
//! * the packed B block, `KC x NC`, is reused by every MC block: it lives in L2/L3 (here L3 is huge; what
//!   matters is that it is packed once per KC step, so NC large amortises the A packing).
//!
//! AVX-512 (MR = 12, NR = 32: 24 zmm accumulators + 2 for B; the broadcasts of A are folded into the FMAs'
//! memory operands, see `ukernel_avx512.rs`). 14 x 32 (31 registers) was the first choice; measured side by
//! side (alternating runs, ratio to matrixmultiply timed in the same process) 12 x 32 was as fast on squares
//! and faster at batch 32-64, where 14-row tiles waste more rows. The row-edge tiles (4 rows of the sixth
//! tile at batch 64, 8 at batch 32) run 4- and 8-row copies of the kernel's loop, so MR = 12 costs nothing
//! there either. 8 x 48 and 6 x 64 (also 24 accumulators) were tried with the generic body (perf64 session, root
//! docs/BENCHMARKS.md) and were within noise of 12 x 32; not retried with the asm kernel.
//! * KC = 192: B micro-panel 192 * 32 * 4 B = 24 KiB (half of L1d) + A micro-panel 12 * 192 * 4 B = 9 KiB:
//!   33 KiB < 48 KiB, leaving room for the C tile lines and the next A panel's prefetch. (KC 128..384 measured
//!   within noise of each other on this shared machine, again with the asm kernel at 2048^3; 192 keeps the
//!   L1 budget with margin.)
//! * MC = 840 (= 70 * MR): A block 840 * 192 * 4 B = 630 KiB, about a third of the 2 MiB L2, so the B block's
//!   current panels and C tiles do not evict it. The macrokernel balances the blocks of a call (m = 1024: two
//!   of 516 rows, not 840 + 184, whose small block would stream every B panel again for a fifth of the work).
//! * NC = 1024 (= 32 * NR): B block 192 * 1024 * 4 B = 768 KiB, under [`b_block_l2_bytes`], so with more than
//!   one MC block (large squares, `dW` with m = 4096) the B block stays in L2 next to the A block and C is
//!   walked by row strips of 12 rows (each tile's C rows on the same pages as the previous tile's). With
//!   NC = 4096 the 2048^3 square had a 1.5 MiB B block, walked C down 840-row columns (12 new pages per tile)
//!   and ran 3-19% slower (thread CPU time, alternating runs). Layers with m <= MC (every batch-32..256
//!   product) pack A once per KC step and NC block: at n = 4096 four times a 64 x 192 block, nothing.
//!
//! AVX2 (MR = 6, NR = 16: 12 ymm accumulators + 2 for B + 1 broadcast = 15 of 16 registers):
//! * KC = 256: B micro-panel 256 * 16 * 4 B = 16 KiB + A micro-panel 6 KiB = 22 KiB < 48 KiB.
//! * MC = 720 (= 120 * MR): A block 720 KiB. NC = 4096 (B block 4 MiB).
//!
//! Scalar (MR = 4, NR = 4: 16 accumulators the compiler keeps in registers): KC = 256, MC = 256, NC = 4096.
//!
//! `phasewise bench gemm --sweep` re-measures KC in {128, 192, 256, 384} x MC in {35, 70, 105} * MR on any
//! machine; `cargo run --release -p phasewise-kernels --example tune` times one shape by thread CPU time.

use crate::Isa;

/// Cache blocking of the macrokernel. `mc` must be a multiple of the ISA's MR and `nc` of its NR.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Blocking {
    pub mc: usize,
    pub kc: usize,
    pub nc: usize,
}

pub const AVX512_MR: usize = 12;
/// Vectors of 16 lanes per microkernel row.
pub const AVX512_NV: usize = 2;
pub const AVX512_NR: usize = AVX512_NV * 16;

pub const AVX2_MR: usize = 6;
pub const AVX2_NV: usize = 2;
pub const AVX2_NR: usize = AVX2_NV * 8;

pub const SCALAR_MR: usize = 4;
pub const SCALAR_NV: usize = 4;
pub const SCALAR_NR: usize = SCALAR_NV;

/// The per-core data caches the blocking is sized from, read once from `cpuid`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Caches {
    /// L1 data cache, bytes.
    pub l1d: usize,
    /// L2 (unified), bytes.
    pub l2: usize,
    /// Whether the sizes came from `cpuid` (false: the defaults of the machine the blocking was tuned on).
    pub detected: bool,
}

/// The machine the constants below were first tuned on (Xeon, module docs): 48 KiB L1d, 2 MiB L2.
pub const TUNED_CACHES: Caches = Caches { l1d: 48 << 10, l2: 2 << 20, detected: false };

static CACHES: std::sync::OnceLock<Caches> = std::sync::OnceLock::new();

/// This CPU's L1d and L2 per core, from the deterministic cache parameters of `cpuid` (leaf 4 on Intel, leaf
/// 0x8000_001D on AMD; the same format). Falls back to [`TUNED_CACHES`] when the leaf is missing or reports
/// something implausible (a hypervisor may hide it): the blocking then is the one measured on that machine.
pub fn caches() -> Caches {
    *CACHES.get_or_init(|| detect_caches().unwrap_or(TUNED_CACHES))
}

#[cfg(target_arch = "x86_64")]
fn detect_caches() -> Option<Caches> {
    use std::arch::x86_64::{__cpuid, __cpuid_count};
    let vendor = crate::gemm::cpu_vendor();
    let leaf = if vendor == "AuthenticAMD" || vendor == "HygonGenuine" {
        // Leaf 0x8000_001D exists with the topology extensions (cpuid 0x8000_0001 ecx bit 22).
        if __cpuid(0x8000_0000).eax < 0x8000_001D || __cpuid(0x8000_0001).ecx & (1 << 22) == 0 {
            return None;
        }
        0x8000_001D
    } else {
        if __cpuid(0).eax < 4 {
            return None;
        }
        4
    };
    let (mut l1d, mut l2) = (0usize, 0usize);
    for sub in 0..16 {
        let r = __cpuid_count(leaf, sub);
        let kind = r.eax & 0x1f; // 0 none (end of list), 1 data, 2 instruction, 3 unified
        if kind == 0 {
            break;
        }
        let level = (r.eax >> 5) & 0x7;
        let ways = ((r.ebx >> 22) & 0x3ff) as usize + 1;
        let partitions = ((r.ebx >> 12) & 0x3ff) as usize + 1;
        let line = (r.ebx & 0xfff) as usize + 1;
        let sets = r.ecx as usize + 1;
        let size = ways * partitions * line * sets;
        match (level, kind) {
            (1, 1) => l1d = size,
            (2, 1) | (2, 3) => l2 = size,
            _ => {}
        }
    }
    let plausible = |x: usize, lo: usize, hi: usize| (lo..=hi).contains(&x);
    (plausible(l1d, 16 << 10, 256 << 10) && plausible(l2, 256 << 10, 16 << 20)).then_some(Caches {
        l1d,
        l2,
        detected: true,
    })
}

#[cfg(not(target_arch = "x86_64"))]
fn detect_caches() -> Option<Caches> {
    None
}

/// When the packed B block (`KC x NC` floats) is at most this many bytes, the macrokernel walks C by row strips
/// (MR loop outside the NR loop): B is then read from L2 by every A micro-panel, which stays in L1, and C is
/// written as sequential row streams. Half of this core's L2 (1 MiB on the 2 MiB Xeon, 512 KiB on the 1 MiB
/// Zen 5), leaving room for the A block. This covers the weight gradients (`dW = dy^T x`, depth = batch <=
/// 256) whose C is large and written once.
pub fn b_block_l2_bytes() -> usize {
    caches().l2 / 2
}

/// Bytes of packed A the prepacked product ([`super::prepacked`]) keeps resident over its depth loop: half of
/// this core's L2, like [`b_block_l2_bytes`]. It was a constant 1 MiB, half the Xeon's L2 but all of Zen 5's,
/// where the LSTM `dx` at batch 256 (`NN 256 x 1024 x 4096`, B prepacked) then ran at 60% of the FMA peak
/// against 72% unpacked (docs/BENCHMARKS.md).
pub fn prepacked_a_block_bytes() -> usize {
    caches().l2 / 2
}

/// Splits `len` into equal blocks of at most about `blk_len`, each a multiple of `unit`: the block length to
/// step by. `m = 1024` with MC = 840 gives two blocks of 516 rows, not 840 + 184, whose small block would
/// stream every packed B panel again for a fifth of the work.
pub fn balanced_block(len: usize, blk_len: usize, unit: usize) -> usize {
    let blk_len = blk_len.max(1);
    len.div_ceil(len.div_ceil(blk_len).max(1)).div_ceil(unit) * unit
}

/// The depth block both the packing product and [`super::prepacked::PackedB`] step by: KC balanced over `k`
/// (never above KC, a multiple of 4 where KC is: the asm kernel's depth loop runs 4 steps per iteration).
///
/// Why balanced: with KC = 192 the models' ragged depths leave thin last blocks (k = 263: 192 + 71; k = 222:
/// 192 + 30; k = 1024: 5 x 192 + 64). A thin block pays a whole C tile's load and store, the prefetches and the
/// loop entry for few FMAs. Balanced, 263 is 132 + 131, 222 is 112 + 110, 1024 is 5 x 172 + 164, 4096 is
/// 21 x 188 + 148 (was 21 x 192 + 64). Measured (`tune` before and after alternating, thread CPU
/// time, two rounds, background training stopped; docs/BENCHMARKS.md): `NN 64x1024x4096` (the LSTM's `dx`
/// at paper size) 74.7 / 72.6 -> 83.1 / 81.4 GFLOP/s; the other training shapes moved within this VM's noise
/// (about 10%), either way.
pub fn depth_block(k: usize, kc: usize) -> usize {
    let kc = kc.max(1);
    if k <= kc {
        return k.max(1);
    }
    let unit = if kc.is_multiple_of(4) { 4 } else { 1 };
    balanced_block(k, kc, unit).min(kc)
}

/// Register tile `(MR, NR)` of an ISA's microkernel.
pub fn tile(isa: Isa) -> (usize, usize) {
    match isa {
        Isa::Avx512 => (AVX512_MR, AVX512_NR),
        Isa::Avx2 => (AVX2_MR, AVX2_NR),
        Isa::Scalar => (SCALAR_MR, SCALAR_NR),
    }
}

/// The default cache blocking of an ISA (derivation in the module docs).
pub fn blocking(isa: Isa) -> Blocking {
    match isa {
        Isa::Avx512 => Blocking { mc: 70 * AVX512_MR, kc: 192, nc: 32 * AVX512_NR },
        Isa::Avx2 => Blocking { mc: 120 * AVX2_MR, kc: 256, nc: 256 * AVX2_NR },
        Isa::Scalar => Blocking { mc: 64 * SCALAR_MR, kc: 256, nc: 1024 * SCALAR_NR },
    }
}
