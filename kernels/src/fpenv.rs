//! The floating-point environment of the calling thread: flushing subnormal numbers to zero.
//!
//! x86 cores handle a subnormal input or result of an SSE/AVX operation with a microcode assist that costs
//! on the order of a hundred cycles, so a GEMM whose operands hold many subnormals (small gradients of a
//! trained network: saturated gates, tails of `exp`) runs many times slower than the same GEMM on normal
//! numbers. Setting MXCSR's FTZ (results) and DAZ (inputs) bits makes the hardware treat them as zero, as
//! training frameworks do (`torch.set_flush_denormal`). The numbers affected are below 1.2e-38 in magnitude:
//! far under anything the models' losses can see.
//!
//! MXCSR is per thread: each thread that runs kernels must set it itself ([`FlushDenormals`] restores the
//! previous state when dropped). Off x86-64 these are no-ops.

/// MXCSR bit 15: flush subnormal results to zero.
const FTZ: u32 = 1 << 15;
/// MXCSR bit 6: treat subnormal inputs as zero.
const DAZ: u32 = 1 << 6;

#[cfg(target_arch = "x86_64")]
fn read_mxcsr() -> u32 {
    let mut v: u32 = 0;
    // SAFETY: stmxcsr writes the 4-byte register to the pointed-to local; SSE is part of x86-64.
    unsafe { core::arch::asm!("stmxcsr [{}]", in(reg) &mut v as *mut u32, options(nostack, preserves_flags)) };
    v
}

#[cfg(target_arch = "x86_64")]
fn write_mxcsr(v: u32) {
    // SAFETY: ldmxcsr loads a value read from MXCSR with only the FTZ/DAZ bits changed (valid bits only).
    unsafe { core::arch::asm!("ldmxcsr [{}]", in(reg) &v as *const u32, options(nostack, preserves_flags)) };
}

/// Whether the calling thread flushes subnormals (both FTZ and DAZ set).
pub fn flushing_denormals() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        read_mxcsr() & (FTZ | DAZ) == FTZ | DAZ
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Sets (or clears) FTZ and DAZ on the calling thread; returns the previous state of both bits.
pub fn set_flush_denormals(on: bool) -> u32 {
    #[cfg(target_arch = "x86_64")]
    {
        let old = read_mxcsr();
        write_mxcsr(if on { old | FTZ | DAZ } else { old & !(FTZ | DAZ) });
        old & (FTZ | DAZ)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = on;
        0
    }
}

/// Flushes subnormals on this thread while alive; restores the previous bits on drop.
pub struct FlushDenormals {
    old: u32,
}

impl FlushDenormals {
    pub fn new() -> Self {
        FlushDenormals { old: set_flush_denormals(true) }
    }
}

impl Default for FlushDenormals {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for FlushDenormals {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        write_mxcsr((read_mxcsr() & !(FTZ | DAZ)) | self.old);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_guard_flushes_subnormals_and_restores_the_previous_state() {
        let before = flushing_denormals();
        let tiny = std::hint::black_box(1e-39f32);
        {
            let _g = FlushDenormals::new();
            if cfg!(target_arch = "x86_64") {
                assert!(flushing_denormals());
                // DAZ: the subnormal input reads as zero; FTZ: a subnormal product is written as zero.
                assert_eq!(std::hint::black_box(tiny) * std::hint::black_box(1.0f32), 0.0);
                assert_eq!(std::hint::black_box(1e-20f32) * std::hint::black_box(1e-20f32), 0.0);
            }
        }
        assert_eq!(flushing_denormals(), before);
        if !before {
            assert!(std::hint::black_box(tiny) * std::hint::black_box(1.0f32) > 0.0);
        }
    }
}
