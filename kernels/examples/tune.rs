//! Developer tool: single-thread GFLOP/s of one path on given shapes, timed by *thread CPU time* (so other
//! processes sharing the cores do not count), best of many calls. Usage:
//! `cargo run --release -p phasewise-kernels --example tune -- avx512 NT 64 4096 1024 [kc mc [nc]]`;
//! `... tune -- ukernel K [variant]` times the AVX-512 microkernel alone (variant 1 = the kernel used, 0 = separate
//! broadcasts, 99 = the generic body) against the FMA probe; `... tune -- ukernel-ab K [rounds]` alternates the
//! generic body and the asm kernel in one process; `... tune -- scale NN 1024 1024 1024 [kc mc [nc]]` times 1 against 2
//! threads by wall time; `... tune -- prefetch-ab NT 64 4096 1024` times the prepacked product with its B-panel
//! prefetch on against off; `... tune -- cold NN 32 2048 288` times the prepacked product with B in the caches
//! against B evicted before each call.
use phasewise_kernels::bench::{strided_sgemm, validate, Operands, Shape};
use phasewise_kernels::gemm::prepacked::PanelPrefetch;
use phasewise_kernels::gemm::{params, sgemm_with, Blocking, PackedB, Trans};
use phasewise_kernels::{Isa, Par};

use phasewise_kernels::bench::thread_cpu_seconds as thread_cpu;

/// `a[2..]` = `TT M N K [kc mc [nc]]`: the product's shape and the blocking (the ISA's default unless given).
fn shape_args(a: &[String], isa: Isa, name: &str) -> (Shape, Blocking) {
    let tr = |c: u8| if c == b'N' { Trans::N } else { Trans::T };
    let (ta, tb) = (tr(a[2].as_bytes()[0]), tr(a[2].as_bytes()[1]));
    let (m, n, k): (usize, usize, usize) = (a[3].parse().unwrap(), a[4].parse().unwrap(), a[5].parse().unwrap());
    let mut blk = params::blocking(isa);
    if a.len() > 7 {
        let nc = a.get(8).map(|s| s.parse().unwrap()).unwrap_or(blk.nc);
        blk = Blocking { kc: a[6].parse().unwrap(), mc: a[7].parse().unwrap(), nc };
    }
    (Shape { name: name.into(), ta, tb, m, n, k, prepacked: false }, blk)
}

/// The best path's product `a[2..]` with its operands and op(B) packed once (the `packed` and `prefetch-ab` modes).
fn prepacked_case(a: &[String], name: &str) -> (Isa, Shape, Blocking, Operands, PackedB) {
    let isa = phasewise_kernels::isa();
    let (s, blk) = shape_args(a, isa, name);
    let o = Operands::new(&s);
    let bp = PackedB::pack_isa(isa, s.tb, s.k, s.n, &o.b, o.ldb);
    (isa, s, blk, o, bp)
}

/// `C = op(A) B` with B prepacked, one thread.
fn run_prepacked(s: &Shape, o: &mut Operands, bp: &PackedB) {
    phasewise_kernels::gemm::sgemm_packed_isa(bp.isa(), Par::Seq, s.ta, s.m, 1.0, &o.a, o.lda, bp, 0.0, &mut o.c, o.ldc)
}

/// `avx512 NT 64x4096x1024 kc 192 mc 840 nc 1024`: what a line measured.
fn label(isa: Isa, s: &Shape, blk: Blocking) -> String {
    format!("{} {:?}{:?} {}x{}x{} kc {} mc {} nc {}", isa.name(), s.ta, s.tb, s.m, s.n, s.k, blk.kc, blk.mc, blk.nc)
}

/// Validates `first` and `second` (two ways of computing the product `s`), then runs them in turn for
/// about 3 s so both see the same machine load; the GFLOP/s of the best time of each by `clock` (seconds).
fn compare(
    s: &Shape, o: &mut Operands, clock: impl Fn() -> f64, mut first: impl FnMut(&mut Operands),
    mut second: impl FnMut(&mut Operands),
) -> (f64, f64) {
    for run in [&mut first as &mut dyn FnMut(&mut Operands), &mut second] {
        run(o);
        validate(s, o, &o.c).unwrap();
    }
    let (mut b1, mut b2) = (f64::INFINITY, f64::INFINITY);
    // A reading that did not advance is a clock glitch, not a zero-time call: this VM's thread CPU clock has
    // returned equal readings across an ~80 us product, which printed `inf GFLOP/s` before they were dropped.
    let keep = |best: &mut f64, t: f64| {
        if t > 0.0 {
            *best = best.min(t)
        }
    };
    let t0 = std::time::Instant::now();
    while t0.elapsed().as_secs_f64() < 3.0 {
        let c = clock();
        first(o);
        keep(&mut b1, clock() - c);
        let c = clock();
        second(o);
        keep(&mut b2, clock() - c);
    }
    let g = |t: f64| 2.0 * (s.m * s.n * s.k) as f64 / t / 1e9;
    (g(b1), g(b2))
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a[1].starts_with("ukernel") && !Isa::Avx512.available() {
        eprintln!("tune {}: this CPU has no AVX-512; the microkernel modes time the AVX-512 kernels only", a[1]);
        std::process::exit(1);
    }
    if a[1] == "ukernel" {
        // The microkernel alone on L1-resident panels, in alternation with a register-only FMA probe (24
        // independent chains, the bench's), both by thread CPU time on this thread: "% of probe" compares like
        // with like under the same load and clock.
        let k: usize = a[2].parse().unwrap();
        let v: u32 = a.get(3).map(|s| s.parse().unwrap()).unwrap_or(99);
        use phasewise_kernels::gemm::params::{AVX512_MR as MR, AVX512_NR as NR};
        let reps = 100_000_000 / (k * MR * NR);
        let probe_iters = 1u64 << 17;
        let (mut best, mut best_p) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..30 {
            let c0 = thread_cpu();
            std::hint::black_box(phasewise_kernels::gemm::microkernel_variant_avx512(v, k, reps));
            best = best.min(thread_cpu() - c0);
            let c0 = thread_cpu();
            std::hint::black_box(phasewise_kernels::bench::fma_probe_avx512_once(probe_iters));
            best_p = best_p.min(thread_cpu() - c0);
        }
        let g = 2.0 * (MR * NR * k * reps) as f64 / best / 1e9;
        let gp = probe_iters as f64 * 24.0 * 32.0 / best_p / 1e9;
        println!(
            "microkernel {MR}x{NR} variant {v} k={k}: {g:.1} GFLOP/s, probe {gp:.1}: {:.0}% of probe",
            100.0 * g / gp
        );
        return;
    }
    if a[1] == "ukernel-ab" {
        // The generic body (99) and the asm kernel (1) in alternation in one process, with the probe: best of
        // each, and the median over rounds of the per-round speed ratio asm / generic.
        let k: usize = a[2].parse().unwrap();
        let rounds: usize = a.get(3).map(|s| s.parse().unwrap()).unwrap_or(40);
        use phasewise_kernels::gemm::params::{AVX512_MR as MR, AVX512_NR as NR};
        let reps = 50_000_000 / (k * MR * NR);
        let probe_iters = 1u64 << 16;
        let time = |f: &mut dyn FnMut()| {
            let c0 = thread_cpu();
            f();
            thread_cpu() - c0
        };
        let (mut bg, mut ba, mut bp) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let (mut ratios, mut fg, mut fa) = (Vec::new(), Vec::new(), Vec::new());
        let flops = 2.0 * (MR * NR * k * reps) as f64;
        let pflops = probe_iters as f64 * 24.0 * 32.0;
        for _ in 0..rounds {
            let tg = time(&mut || {
                std::hint::black_box(phasewise_kernels::gemm::microkernel_variant_avx512(99, k, reps));
            });
            let ta = time(&mut || {
                std::hint::black_box(phasewise_kernels::gemm::microkernel_variant_avx512(1, k, reps));
            });
            let tp = time(&mut || {
                std::hint::black_box(phasewise_kernels::bench::fma_probe_avx512_once(probe_iters));
            });
            (bg, ba, bp) = (bg.min(tg), ba.min(ta), bp.min(tp));
            ratios.push(tg / ta);
            fg.push((flops / tg) / (pflops / tp));
            fa.push((flops / ta) / (pflops / tp));
        }
        for v in [&mut ratios, &mut fg, &mut fa] {
            v.sort_by(f64::total_cmp);
        }
        let g = |t: f64| 2.0 * (MR * NR * k * reps) as f64 / t / 1e9;
        let gp = probe_iters as f64 * 24.0 * 32.0 / bp / 1e9;
        println!(
            "k={k}, {rounds} rounds: generic {:.1} GFLOP/s ({:.0}% of probe), asm {:.1} ({:.0}%), probe {gp:.1}; \
             per round (median): generic {:.0}% of that round's probe, asm {:.0}%, \
             asm / generic {:.2} (range {:.2}-{:.2})",
            g(bg),
            100.0 * g(bg) / gp,
            g(ba),
            100.0 * g(ba) / gp,
            100.0 * fg[rounds / 2],
            100.0 * fa[rounds / 2],
            ratios[rounds / 2],
            ratios[0],
            ratios[rounds - 1]
        );
        return;
    }
    if a[1] == "peak" {
        let c0 = thread_cpu();
        let w0 = std::time::Instant::now();
        let g = phasewise_kernels::bench::fma_peak_gflops(Isa::Avx512, 1, 0.5);
        println!(
            "avx512 fma peak (wall, best) {g:.1} GFLOP/s; cpu {:.2}s of wall {:.2}s",
            thread_cpu() - c0,
            w0.elapsed().as_secs_f64()
        );
        return;
    }
    if a[1] == "packed" {
        // `tune packed TT M N K`: the product with op(B) packed on every call against op(B) packed once
        // (`PackedB`, what a weight reused over many calls could use), one thread, thread CPU time, alternating.
        let (isa, s, blk, mut o, bp) = prepacked_case(&a, "packed");
        let (ta, tb, m, n, k) = (s.ta, s.tb, s.m, s.n, s.k);
        let run = |o: &mut Operands| {
            sgemm_with(isa, blk, Par::Seq, ta, tb, m, n, k, 1.0, &o.a, o.lda, &o.b, o.ldb, 0.0, &mut o.c, o.ldc)
        };
        let (g1, g2) = compare(&s, &mut o, thread_cpu, run, |o| run_prepacked(&s, o, &bp));
        println!("{}: packed per call {g1:.1} GFLOP/s, prepacked {g2:.1}: {:.2}x", label(isa, &s, blk), g2 / g1);
        return;
    }
    if a[1] == "cold" {
        // `tune cold TT M N K`: the prepacked product with its packed B resident in the caches (the same call
        // repeated) against B evicted before each call (a 96 MiB buffer, three times the L3, read in between
        // and not timed), one thread, thread CPU time, alternating. A training step touches every weight once
        // per rollout frame and all the others in between, so its products meet the second case.
        let (isa, s, blk, mut o, bp) = prepacked_case(&a, "cold");
        let mut evict = vec![1.0f32; 24 << 20];
        let mut sink = 0.0f32;
        let hot = |o: &mut Operands| run_prepacked(&s, o, &bp);
        let (mut b_hot, mut b_cold) = (f64::INFINITY, f64::INFINITY);
        hot(&mut o);
        validate(&s, &o, &o.c).unwrap();
        let t0 = std::time::Instant::now();
        while t0.elapsed().as_secs_f64() < 4.0 {
            let c = thread_cpu();
            hot(&mut o);
            let t = thread_cpu() - c;
            if t > 0.0 {
                b_hot = b_hot.min(t);
            }
            for x in evict.iter_mut().step_by(16) {
                *x += 1.0;
                sink += *x;
            }
            let c = thread_cpu();
            hot(&mut o);
            let t = thread_cpu() - c;
            if t > 0.0 {
                b_cold = b_cold.min(t);
            }
        }
        std::hint::black_box(sink);
        let g = |t: f64| 2.0 * (s.m * s.n * s.k) as f64 / t / 1e9;
        let mb = bp.bytes() as f64 / (1 << 20) as f64;
        println!(
            "{} (packed B {mb:.2} MiB): B in cache {:.1} GFLOP/s, B evicted {:.1} ({:.1} GB/s of B): {:.2}x",
            label(isa, &s, blk),
            g(b_hot),
            g(b_cold),
            bp.bytes() as f64 / b_cold / 1e9,
            b_hot / b_cold
        );
        return;
    }
    if a[1] == "prefetch-ab" {
        // `tune prefetch-ab TT M N K [MODE_A MODE_B]`: the prepacked product with two B-panel prefetch modes
        // (`prepacked::panel_prefetch`; default spread against off), one thread, thread CPU time, alternating,
        // three rounds.
        let mode =
            |i: usize, d: PanelPrefetch| a.get(i).map_or(d, |s| PanelPrefetch::parse(s).expect("off|burst|spread"));
        let (ma, mb) = (mode(6, PanelPrefetch::Spread), mode(7, PanelPrefetch::Off));
        let (isa, s, blk, mut o, bp) = prepacked_case(&a[..6.min(a.len())], "prefetch-ab");
        let run = |o: &mut Operands, m: PanelPrefetch| {
            phasewise_kernels::gemm::prepacked::set_panel_prefetch_for_tuning(m);
            run_prepacked(&s, o, &bp)
        };
        for round in 0..3 {
            let (ga, gb) = compare(&s, &mut o, thread_cpu, |o| run(o, ma), |o| run(o, mb));
            println!(
                "{} round {round}: {} {ga:.1} GFLOP/s, {} {gb:.1}: {}/{} {:.3}",
                label(isa, &s, blk),
                ma.name(),
                mb.name(),
                ma.name(),
                mb.name(),
                ga / gb
            );
        }
        return;
    }
    if a[1] == "scale" {
        // `tune scale TT M N K [kc mc nc]`: one thread against two on the best path, by wall time (two threads
        // share nothing but the caches and memory, so thread CPU time would hide what this asks), alternating,
        // best of each over ~3 s; prints both rates and 2t / 1t.
        let isa = phasewise_kernels::isa();
        let (s, blk) = shape_args(&a, isa, "scale");
        let (ta, tb, m, n, k) = (s.ta, s.tb, s.m, s.n, s.k);
        let mut o = Operands::new(&s);
        let run = |o: &mut Operands, par: Par| {
            sgemm_with(isa, blk, par, ta, tb, m, n, k, 1.0, &o.a, o.lda, &o.b, o.ldb, 0.0, &mut o.c, o.ldc)
        };
        let t0 = std::time::Instant::now();
        let wall = || t0.elapsed().as_secs_f64();
        let (g1, g2) = compare(&s, &mut o, wall, |o| run(o, Par::Seq), |o| run(o, Par::Rayon(2)));
        println!("{}: 1 thread {g1:.1} GFLOP/s, 2 threads {g2:.1}: {:.2}x (wall time)", label(isa, &s, blk), g2 / g1);
        return;
    }
    let isa = Isa::parse(&a[1]).expect("isa");
    let (s, blk) = shape_args(&a, isa, "tune");
    let (ta, tb, m, n, k) = (s.ta, s.tb, s.m, s.n, s.k);
    let mut o = Operands::new(&s);
    let run = |o: &mut Operands| {
        sgemm_with(isa, blk, Par::Seq, ta, tb, m, n, k, 1.0, &o.a, o.lda, &o.b, o.ldb, 0.0, &mut o.c, o.ldc)
    };
    run(&mut o);
    validate(&s, &o, &o.c).unwrap();
    let mm = |o: &mut Operands| unsafe { strided_sgemm(matrixmultiply::sgemm, &s, o) };
    // Interleaved, so both see the same machine load.
    let (mut best, mut best_mm) = (f64::INFINITY, f64::INFINITY);
    let t0 = std::time::Instant::now();
    while t0.elapsed().as_secs_f64() < 1.5 {
        let c0 = thread_cpu();
        run(&mut o);
        best = best.min(thread_cpu() - c0);
        let c0 = thread_cpu();
        mm(&mut o);
        best_mm = best_mm.min(thread_cpu() - c0);
    }
    println!(
        "{}: {:.1} GFLOP/s, matrixmultiply {:.1} (thread CPU time)",
        label(isa, &s, blk),
        s.flops() / best / 1e9,
        s.flops() / best_mm / 1e9
    );
}
