//! GEMM benchmark with its own harness (`cargo bench --bench gemm`): our SGEMM on every host path next to the
//! `matrixmultiply` crate, at the models' training shapes (batch 64), the PAE conv and squares 256..2048, with
//! 1 and 2 threads, as GFLOP/s and as a fraction of the FMA peak this binary measures itself.
//! Each configuration is validated against the f64 definition before it is timed (`phasewise_kernels::bench`).
//! The full table with bandwidth figures for batch 1 is `phasewise bench gemm`; this harness is the minimal,
//! dependency-free view of the same measurements. `cargo bench --bench gemm -- --quick` keeps it short.
//!
//! matrixmultiply is built without its `threading` feature (root dev-dependency), so it runs on one thread;
//! in the 2-thread rows it is still run on one thread (column `mm(1t)`); `phasewise bench gemm` instead splits it
//! in two row halves. Ours and matrixmultiply's calls are timed in alternation so both see the same load.

use phasewise_kernels::bench::{self as kb, Operands, Shape};
use phasewise_kernels::{Isa, Par};

/// matrixmultiply on one thread: `C = op(A) op(B)`.
fn mm_sgemm(s: &Shape, o: &mut Operands) {
    // SAFETY: `o` is `Operands::new(s)` (made just before each call), and matrixmultiply stays in its views.
    unsafe { kb::strided_sgemm(matrixmultiply::sgemm, s, o) }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let secs = if quick { 0.05 } else { 0.25 };
    let isas: Vec<Isa> = [Isa::Avx512, Isa::Avx2].into_iter().filter(|i| i.available()).collect();
    let threads = [1usize, 2];
    let mut shapes = kb::training_shapes(64);
    shapes.push(kb::pae_conv_shape());
    for n in if quick { vec![256, 1024] } else { vec![256, 512, 1024, 2048] } {
        shapes.push(kb::square(n));
    }
    println!(
        "{:<20} {:>5} {:>5} {:>5} {:>3} {:<7} {:>3} {:>9} {:>9} {:>6} {:>6}",
        "shape", "m", "n", "k", "op", "isa", "thr", "GFLOP/s", "mm(1t)", "x mm", "%peak"
    );
    for &isa in &isas {
        for &t in &threads {
            let peak = kb::fma_peak_gflops(isa, t, secs);
            println!("# {} FMA peak with {t} thread(s): {peak:.1} GFLOP/s", isa.name());
            for s in &shapes {
                let mut o = Operands::new(s);
                o.c.fill(f32::NAN);
                mm_sgemm(s, &mut o);
                if let Err(e) = kb::validate(s, &o, &o.c) {
                    panic!("matrixmultiply disagrees with the f64 reference: {e}");
                }
                let par = if t == 1 { Par::Seq } else { Par::Rayon(t) };
                let (g, mm) = kb::measure_against(s, &mut o, isa, par, secs, |o| mm_sgemm(s, o))
                    .unwrap_or_else(|e| panic!("validation failed: {e}"));
                println!(
                    "{:<20} {:>5} {:>5} {:>5} {:>3} {:<7} {:>3} {:>9.1} {:>9.1} {:>6.2} {:>5.0}%",
                    s.name,
                    s.m,
                    s.n,
                    s.k,
                    s.trans(),
                    isa.name(),
                    t,
                    g,
                    mm,
                    g / mm,
                    100.0 * g / peak
                );
            }
        }
    }
}
