//! Developer tool: `x W^T` at batch B with the weights packed per call (`sgemm`) and prepacked once
//! (`sgemm_packed`), one thread, timed by *thread CPU time* (other processes sharing the cores do not count),
//! best of many calls, after checking both against the reference. Usage:
//! `cargo run --release -p phasewise-kernels --example packed -- [B=64] [out in]...`
//! (default: the paper config's batch-B layer shapes).
use phasewise_kernels::gemm::{reference, sgemm, sgemm_packed, PackedB, Trans};
use phasewise_kernels::Par;

use phasewise_kernels::bench::thread_cpu_seconds as thread_cpu;

fn best_of(mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    let t0 = std::time::Instant::now();
    let mut n = 0;
    while n < 5 || t0.elapsed().as_secs_f64() < 1.0 {
        let c0 = thread_cpu();
        f();
        best = best.min(thread_cpu() - c0);
        n += 1;
    }
    best
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let b: usize = a.first().and_then(|s| s.parse().ok()).unwrap_or(64);
    let mut shapes: Vec<(usize, usize)> =
        a[1.min(a.len())..].chunks(2).map(|p| (p[0].parse().unwrap(), p[1].parse().unwrap())).collect();
    if shapes.is_empty() {
        // (out, in): LSTM W_ih / W_hh, decoder, one expert of the 8, the style projections.
        shapes = vec![(4096, 544), (4096, 1024), (1024, 1024), (512, 512), (512, 263), (256, 256)];
    }
    let mut seed = 1u32;
    let mut rnd = move || {
        seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
        (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
    };
    println!("isa {}", phasewise_kernels::isa().name());
    for (o, i) in shapes {
        let x: Vec<f32> = (0..b * i).map(|_| rnd()).collect();
        let w: Vec<f32> = (0..o * i).map(|_| rnd()).collect();
        let mut want = vec![0.0; b * o];
        reference::sgemm(Trans::N, Trans::T, b, o, i, 1.0, &x, i, &w, i, 0.0, &mut want, o);
        let bp = PackedB::pack(Trans::T, i, o, &w, i);
        let (mut y1, mut y2) = (vec![0.0; b * o], vec![0.0; b * o]);
        sgemm(Par::Seq, Trans::N, Trans::T, b, o, i, 1.0, &x, i, &w, i, 0.0, &mut y1, o);
        sgemm_packed(Par::Seq, Trans::N, b, 1.0, &x, i, &bp, 0.0, &mut y2, o);
        let err = |y: &[f32]| y.iter().zip(&want).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
        assert!(err(&y1) < 1e-3 && err(&y2) < 1e-3, "mismatch {} {}", err(&y1), err(&y2));
        let t1 = best_of(|| sgemm(Par::Seq, Trans::N, Trans::T, b, o, i, 1.0, &x, i, &w, i, 0.0, &mut y1, o));
        let t2 = best_of(|| sgemm_packed(Par::Seq, Trans::N, b, 1.0, &x, i, &bp, 0.0, &mut y2, o));
        let gf = 2.0 * (b * o * i) as f64 / 1e9;
        println!(
            "B={b} out={o:5} in={i:5}: packing {:8.1} us {:6.1} GFLOP/s | prepacked {:8.1} us {:6.1} GFLOP/s | {:.2}x",
            t1 * 1e6,
            gf / t1,
            t2 * 1e6,
            gf / t2,
            t1 / t2
        );
    }
}
