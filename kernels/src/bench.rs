//! Measurement support shared by `phasewise bench gemm` and `benches/gemm.rs`: the machine's own FMA peak and
//! read bandwidth, the named shapes of the models, and validate-then-time of one configuration.
//!
//! Nothing here asserts a time; it only measures. Every configuration is validated against the f64 definition
//! of the product *before* it is timed, on sampled entries (all four corners, the last row and column, which
//! exercise the edge tiles, and pseudo-random interior entries), so a fast wrong kernel never reaches a table.

use crate::gemm::{sgemm_isa, sgemm_packed_isa, PackedB, Trans};
use crate::{Isa, Par};
use std::time::Instant;

/// One GEMM configuration of the benchmark.
#[derive(Clone, Debug)]
pub struct Shape {
    /// What it is, e.g. `moe263x4096.fwd` or `square`.
    pub name: String,
    pub ta: Trans,
    pub tb: Trans,
    pub m: usize,
    pub n: usize,
    pub k: usize,
    /// B is a weight packed once beforehand ([`crate::gemm::PackedB`], outside the timing) and multiplied with
    /// [`crate::gemm::sgemm_packed_isa`]: what the models run, since a weight is packed once per optimizer
    /// step (training) or once at load (inference) and then used by every product of that step or frame.
    pub prepacked: bool,
}

impl Shape {
    fn new(name: &str, ta: Trans, tb: Trans, m: usize, n: usize, k: usize) -> Shape {
        Shape { name: name.to_string(), ta, tb, m, n, k, prepacked: false }
    }
    pub fn flops(&self) -> f64 {
        2.0 * self.m as f64 * self.n as f64 * self.k as f64
    }
    /// `NT` etc.
    pub fn trans(&self) -> String {
        format!("{:?}{:?}", self.ta, self.tb)
    }
    /// Bytes of the matrix operand a batch-1 product streams (the weights).
    pub fn matrix_bytes(&self) -> usize {
        if self.m == 1 {
            self.n * self.k * 4
        } else {
            self.m * self.k * 4
        }
    }
    /// Stored dimensions and leading dimensions (tight) of A, B, C.
    pub fn layout(&self) -> [(usize, usize); 3] {
        let a = match self.ta {
            Trans::N => (self.m, self.k),
            Trans::T => (self.k, self.m),
        };
        let b = match self.tb {
            Trans::N => (self.k, self.n),
            Trans::T => (self.n, self.k),
        };
        [a, b, (self.m, self.n)]
    }
}

/// The linear layers of the models (METHOD.md): (name, in, out).
pub const LAYERS: [(&str, usize, usize); 5] = [
    ("enc222x512", 222, 512),
    ("lstm1024x4096", 1024, 4096),
    ("moe263x4096", 263, 4096),
    ("dec544x4096", 544, 4096),
    ("head512x1440", 512, 1440),
];

/// Training shapes at batch `b`: the forward `x W^T` of every layer (NT), and the backward
/// `dW = dy^T x` (TN) and `dx = dy W` (NN) of the largest one; plus the PAE conv through im2col.
pub fn training_shapes(b: usize) -> Vec<Shape> {
    let mut v: Vec<Shape> = LAYERS
        .iter()
        .map(|&(name, inp, out)| Shape::new(&format!("{name}.fwd"), Trans::N, Trans::T, b, out, inp))
        .collect();
    v.push(Shape::new("lstm1024x4096.dW", Trans::T, Trans::N, 4096, 1024, b));
    v.push(Shape::new("lstm1024x4096.dx", Trans::N, Trans::N, b, 1024, 4096));
    v
}

/// The training shapes whose B is a weight (the forward `x W^T` of every layer and the LSTM's `dx = dy W`), as
/// the models run them: B prepacked. Named `<shape>+pk`.
pub fn prepacked_training_shapes(b: usize) -> Vec<Shape> {
    training_shapes(b)
        .into_iter()
        .filter(|s| s.name.ends_with(".fwd") || s.name.ends_with(".dx"))
        .map(|s| Shape { name: format!("{}+pk", s.name), prepacked: true, ..s })
        .collect()
}

/// PAE conv as one GEMM per sample: W (23 x 69*61) times col (69*61 x 61).
pub fn pae_conv_shape() -> Shape {
    Shape::new("pae_conv", Trans::N, Trans::N, 23, 61, 69 * 61)
}

/// Batch-1 (one character) shapes: matrix-vector products that stream the weights.
pub fn gemv_shapes() -> Vec<Shape> {
    let mut v: Vec<Shape> = LAYERS
        .iter()
        .map(|&(name, inp, out)| Shape::new(&format!("{name}.fwd"), Trans::N, Trans::T, 1, out, inp))
        .collect();
    v.push(Shape::new("lstm1024x4096.dx", Trans::N, Trans::N, 1, 1024, 4096));
    v
}

pub fn square(n: usize) -> Shape {
    Shape::new("square", Trans::N, Trans::N, n, n, n)
}

/// Operands of a shape, filled deterministically in [-1, 1).
pub struct Operands {
    pub a: Vec<f32>,
    pub b: Vec<f32>,
    pub c: Vec<f32>,
    pub lda: usize,
    pub ldb: usize,
    pub ldc: usize,
}

impl Operands {
    pub fn new(s: &Shape) -> Operands {
        let [a, b, c] = s.layout();
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut fill = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
                })
                .collect()
        };
        Operands { a: fill(a.0 * a.1), b: fill(b.0 * b.1), c: vec![0.0; c.0 * c.1], lda: a.1, ldb: b.1, ldc: c.1 }
    }
}

/// The signature of `matrixmultiply::sgemm`, `(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc)`: a
/// GEMM over (row stride, column stride) views, the reference the benchmarks time ours against. This crate does
/// not depend on matrixmultiply; the benchmark binaries pass its function in.
pub type StridedSgemm = unsafe fn(
    usize,
    usize,
    usize,
    f32,
    *const f32,
    isize,
    isize,
    *const f32,
    isize,
    isize,
    f32,
    *mut f32,
    isize,
    isize,
);

/// Rows `rows` of `C = op(A) op(B)` (alpha 1, beta 0) by the strided GEMM `sgemm`, for the operands of `s` at
/// `a`, `b`, `c` with leading dimensions `ld = [lda, ldb, ldc]` (an [`Operands`]' buffers, as raw pointers so
/// that threads can each write their own rows of C).
///
/// # Safety
/// `a`, `b`, `c` point to buffers laid out as [`Operands::new`] lays them out for `s`, `rows` lies in `0..s.m`,
/// no one else touches those rows of C during the call, and `sgemm` only reads and writes inside the views.
#[allow(clippy::too_many_arguments)]
pub unsafe fn strided_sgemm_rows(
    sgemm: StridedSgemm, s: &Shape, a: *const f32, b: *const f32, c: *mut f32, ld: [usize; 3],
    rows: std::ops::Range<usize>,
) {
    let strides = |t: Trans, ld: usize| match t {
        Trans::N => (ld as isize, 1),
        Trans::T => (1, ld as isize),
    };
    let ((rsa, csa), (rsb, csb), ldc) = (strides(s.ta, ld[0]), strides(s.tb, ld[1]), ld[2]);
    let r0 = rows.start;
    sgemm(
        rows.len(),
        s.k,
        s.n,
        1.0,
        a.offset(r0 as isize * rsa),
        rsa,
        csa,
        b,
        rsb,
        csb,
        0.0,
        c.add(r0 * ldc),
        ldc as isize,
        1,
    )
}

/// All of `o.c = op(A) op(B)` by the strided GEMM `sgemm` on the calling thread.
///
/// # Safety
/// `o` was made by `Operands::new(s)`, and `sgemm` only reads and writes inside the views it is given.
pub unsafe fn strided_sgemm(sgemm: StridedSgemm, s: &Shape, o: &mut Operands) {
    let ld = [o.lda, o.ldb, o.ldc];
    strided_sgemm_rows(sgemm, s, o.a.as_ptr(), o.b.as_ptr(), o.c.as_mut_ptr(), ld, 0..s.m)
}

/// Check `c` (= op(A) op(B), alpha 1, beta 0) on sampled entries against f64 sums, with the tolerance of the
/// test suite (`kernels/tests/gemm.rs`, where it is derived). Returns the first failure.
pub fn validate(s: &Shape, o: &Operands, c: &[f32]) -> Result<(), String> {
    let (m, n, k) = (s.m, s.n, s.k);
    if m == 0 || n == 0 {
        return Ok(());
    }
    let mut pts = vec![(0, 0), (0, n - 1), (m - 1, 0), (m - 1, n - 1)];
    for t in 0..n.min(64) {
        pts.push((m - 1, n - 1 - t));
    }
    for t in 0..m.min(64) {
        pts.push((m - 1 - t, n - 1));
    }
    let mut h = 12345usize;
    for _ in 0..192 {
        h = h.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        pts.push(((h >> 33) % m, (h >> 13) % n));
    }
    let tol_factor = 2.0 * (256.0 + (k / 256) as f64 + 4.0) / (1u64 << 24) as f64;
    for (i, j) in pts {
        let (mut acc, mut mag) = (0.0f64, 0.0f64);
        for p in 0..k {
            let av = match s.ta {
                Trans::N => o.a[i * o.lda + p],
                Trans::T => o.a[p * o.lda + i],
            } as f64;
            let bv = match s.tb {
                Trans::N => o.b[p * o.ldb + j],
                Trans::T => o.b[j * o.ldb + p],
            } as f64;
            acc += av * bv;
            mag += (av * bv).abs();
        }
        let got = c[i * o.ldc + j] as f64;
        // Written as a negated `<=` so that NaN fails.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        let bad = !((got - acc).abs() <= tol_factor * mag + 1e-30);
        if bad {
            return Err(format!("{} {}x{}x{} {}: C({i}, {j}) = {got}, expected {acc}", s.name, m, n, k, s.trans()));
        }
    }
    Ok(())
}

/// Best (minimum) seconds per call of `f` over repeated batches lasting at least `min_seconds` in total,
/// after one warm-up call. The minimum is the right statistic on a shared machine: noise only adds time.
pub fn time_best(min_seconds: f64, mut f: impl FnMut()) -> f64 {
    f();
    let start = Instant::now();
    let mut best = f64::INFINITY;
    let mut reps = 1usize;
    while start.elapsed().as_secs_f64() < min_seconds || best == f64::INFINITY {
        let t = Instant::now();
        for _ in 0..reps {
            f();
        }
        let per = t.elapsed().as_secs_f64() / reps as f64;
        best = best.min(per);
        // Batches of at least ~1 ms, so timer resolution does not matter for tiny products, yet short enough
        // that on a shared machine some batches run without being preempted.
        if per * (reps as f64) < 0.001 {
            reps *= 2;
        }
    }
    best
}

/// Best seconds per call of `f` and of `g`, timed in alternation (one batch of each in turn) so that both see
/// the same machine load: the ratio of the two is then meaningful even on a busy machine.
pub fn time_best_pair(min_seconds: f64, mut f: impl FnMut(), mut g: impl FnMut()) -> (f64, f64) {
    f();
    g();
    let start = Instant::now();
    let (mut best_f, mut best_g) = (f64::INFINITY, f64::INFINITY);
    let mut reps = 1usize;
    while start.elapsed().as_secs_f64() < 2.0 * min_seconds || best_f == f64::INFINITY {
        let t = Instant::now();
        for _ in 0..reps {
            f();
        }
        let per_f = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps {
            g();
        }
        let per_g = t.elapsed().as_secs_f64() / reps as f64;
        best_f = best_f.min(per_f);
        best_g = best_g.min(per_g);
        if per_f.max(per_g) * (reps as f64) < 0.001 {
            reps *= 2;
        }
    }
    (best_f, best_g)
}

/// Validate, then time `sgemm_isa(isa, par, ..)` on `s` in alternation with `other` (validated by the caller;
/// pass a no-op for none); returns (our GFLOP/s, other's GFLOP/s).
pub fn measure_against(
    s: &Shape, o: &mut Operands, isa: Isa, par: Par, min_seconds: f64, mut other: impl FnMut(&mut Operands),
) -> Result<(f64, f64), String> {
    let packed = s.prepacked.then(|| PackedB::pack_isa(isa, s.tb, s.k, s.n, &o.b, o.ldb));
    let run = |o: &mut Operands| match &packed {
        Some(bp) => sgemm_packed_isa(isa, par, s.ta, s.m, 1.0, &o.a, o.lda, bp, 0.0, &mut o.c, o.ldc),
        None => sgemm_isa(isa, par, s.ta, s.tb, s.m, s.n, s.k, 1.0, &o.a, o.lda, &o.b, o.ldb, 0.0, &mut o.c, o.ldc),
    };
    o.c.fill(f32::NAN);
    run(o);
    validate(s, o, &o.c).map_err(|e| format!("{} path, {par:?}: {e}", isa.name()))?;
    // Both closures need the operands; they run one after the other, never together.
    let cell = std::cell::RefCell::new(o);
    let (ours, theirs) = time_best_pair(min_seconds, || run(&mut cell.borrow_mut()), || other(&mut cell.borrow_mut()));
    Ok((s.flops() / ours / 1e9, s.flops() / theirs / 1e9))
}

/// Validate, then time `sgemm_isa(isa, par, ..)` on `s`; returns GFLOP/s.
pub fn measure_ours(s: &Shape, o: &mut Operands, isa: Isa, par: Par, min_seconds: f64) -> Result<f64, String> {
    let packed = s.prepacked.then(|| PackedB::pack_isa(isa, s.tb, s.k, s.n, &o.b, o.ldb));
    let run = |o: &mut Operands| match &packed {
        Some(bp) => sgemm_packed_isa(isa, par, s.ta, s.m, 1.0, &o.a, o.lda, bp, 0.0, &mut o.c, o.ldc),
        None => sgemm_isa(isa, par, s.ta, s.tb, s.m, s.n, s.k, 1.0, &o.a, o.lda, &o.b, o.ldb, 0.0, &mut o.c, o.ldc),
    };
    o.c.fill(f32::NAN);
    run(o);
    validate(s, o, &o.c).map_err(|e| format!("{} path, {par:?}: {e}", isa.name()))?;
    let secs = time_best(min_seconds, || run(o));
    Ok(s.flops() / secs / 1e9)
}

/// Run `f(0..threads)` on that many fresh OS threads (the probes do not depend on the rayon pool).
fn spawn_threads<R: Send>(threads: usize, f: impl Fn(usize) -> R + Sync) -> Vec<R> {
    std::thread::scope(|sc| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let f = &f;
                sc.spawn(move || f(t))
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("probe thread panicked")).collect()
    })
}

/// This CPU's fused multiply-add peak on `isa`, GFLOP/s, with `threads` threads each running a register-only
/// loop of independent FMA chains (enough chains to cover latency x ports: 24 vectors). Best of a few runs.
pub fn fma_peak_gflops(isa: Isa, threads: usize, seconds: f64) -> f64 {
    assert!(isa.available(), "fma_peak_gflops: the CPU lacks {}", isa.name());
    // About 1 ms per call at peak: short enough that on a shared machine some calls run unpreempted.
    let iters = 1u64 << 18;
    // The scalar path is baseline x86-64 code, which the compiler vectorises with SSE2 (4 lanes, separate
    // multiply and add): its probe is that instruction mix, so "fraction of peak" compares like with like.
    let lanes = match isa {
        Isa::Avx512 => 16,
        Isa::Avx2 => 8,
        Isa::Scalar => {
            if cfg!(target_arch = "x86_64") {
                4
            } else {
                1
            }
        }
    };
    let flops_per_thread = iters as f64 * 24.0 * lanes as f64 * 2.0;
    let mut best = 0.0f64;
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds || best == 0.0 {
        let t = Instant::now();
        let sums = spawn_threads(threads, |_| fma_loop(isa, iters));
        let dt = t.elapsed().as_secs_f64();
        std::hint::black_box(sums);
        best = best.max(flops_per_thread * threads as f64 / dt / 1e9);
    }
    best
}

fn fma_loop(isa: Isa, iters: u64) -> f32 {
    #[cfg(target_arch = "x86_64")]
    unsafe {
        match isa {
            Isa::Avx512 => probes::fma_avx512(iters),
            Isa::Avx2 => probes::fma_avx2(iters),
            Isa::Scalar => probes::mul_add_sse2(iters),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = isa;
        let mut acc = [1.0f32; 24];
        let (m, a) = (std::hint::black_box(0.999_999_9f32), std::hint::black_box(1e-7f32));
        for _ in 0..iters {
            for v in acc.iter_mut() {
                *v = *v * m + a;
            }
        }
        acc.iter().sum()
    }
}

/// Streaming read bandwidth, GB/s: `threads` threads each summing their share of a `bytes` buffer (touched
/// once beforehand), best of repeated passes for at least `seconds`.
pub fn read_bandwidth_gbps(bytes: usize, threads: usize, seconds: f64) -> f64 {
    let n = bytes / 4;
    let buf = vec![1.0f32; n];
    let per = n.div_ceil(threads);
    let mut best = 0.0f64;
    let start = Instant::now();
    let mut passes = 0;
    while start.elapsed().as_secs_f64() < seconds || passes < 2 {
        let t = Instant::now();
        let sums = spawn_threads(threads, |i| {
            let part = &buf[(i * per).min(n)..((i + 1) * per).min(n)];
            crate::vec::sum(part)
        });
        let dt = t.elapsed().as_secs_f64();
        std::hint::black_box(sums);
        // The first pass warms the cache level the buffer fits in (or faults in pages): not counted.
        if passes > 0 {
            best = best.max(bytes as f64 / dt / 1e9);
        }
        passes += 1;
    }
    best
}

/// One call of the AVX-512 FMA probe loop of [`fma_peak_gflops`] (24 independent chains, `iters` steps of
/// 2 x 16 x 24 flops), for tools that time it against their own kernels on one thread (the `tune` example).
/// Returns 0 at once where the CPU has no AVX-512.
#[doc(hidden)]
pub fn fma_probe_avx512_once(iters: u64) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if Isa::Avx512.available() {
        // SAFETY: the CPU has AVX-512F (checked just above).
        return unsafe { probes::fma_avx512(iters) };
    }
    let _ = iters;
    0.0
}

#[cfg(target_arch = "x86_64")]
mod probes {
    use std::arch::x86_64::*;

    /// 24 chains of SSE2 multiply then add (no FMA on baseline x86-64): 2 flops per lane per step.
    pub fn mul_add_sse2(iters: u64) -> f32 {
        unsafe {
            let mut acc = [_mm_set1_ps(1.0); 12];
            let m = _mm_set1_ps(std::hint::black_box(0.999_999_9));
            let a = _mm_set1_ps(std::hint::black_box(1e-7));
            // 12 registers x 2 passes = 24 chains' worth of work per step, within the 16 xmm registers.
            for _ in 0..2 * iters {
                for v in acc.iter_mut() {
                    *v = _mm_add_ps(_mm_mul_ps(*v, m), a);
                }
            }
            let mut s = _mm_setzero_ps();
            for v in acc {
                s = _mm_add_ps(s, v);
            }
            let mut out = [0.0f32; 4];
            _mm_storeu_ps(out.as_mut_ptr(), s);
            out.iter().sum()
        }
    }

    #[target_feature(enable = "avx512f")]
    pub unsafe fn fma_avx512(iters: u64) -> f32 {
        let mut acc = [_mm512_set1_ps(1.0); 24];
        let m = _mm512_set1_ps(std::hint::black_box(0.999_999_9));
        let a = _mm512_set1_ps(std::hint::black_box(1e-7));
        for _ in 0..iters {
            for v in acc.iter_mut() {
                *v = _mm512_fmadd_ps(*v, m, a);
            }
        }
        let mut s = _mm512_setzero_ps();
        for v in acc {
            s = _mm512_add_ps(s, v);
        }
        _mm512_reduce_add_ps(s)
    }

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn fma_avx2(iters: u64) -> f32 {
        // 12 chains: 16 ymm registers leave no room for 24 without spilling; 12 >= latency 4 x 2 ports.
        let mut acc = [_mm256_set1_ps(1.0); 12];
        let m = _mm256_set1_ps(std::hint::black_box(0.999_999_9));
        let a = _mm256_set1_ps(std::hint::black_box(1e-7));
        for _ in 0..2 * iters {
            for v in acc.iter_mut() {
                *v = _mm256_fmadd_ps(*v, m, a);
            }
        }
        let mut s = _mm256_setzero_ps();
        for v in acc {
            s = _mm256_add_ps(s, v);
        }
        let mut out = [0.0f32; 8];
        _mm256_storeu_ps(out.as_mut_ptr(), s);
        out.iter().sum()
    }
}

/// CPU seconds this thread has run (Linux's CLOCK_THREAD_CPUTIME_ID): time that other processes sharing the
/// cores do not inflate, for the developer tools that time one thread. 0 on other systems.
pub fn thread_cpu_seconds() -> f64 {
    #[cfg(target_os = "linux")]
    {
        #[repr(C)]
        struct Timespec {
            sec: i64,
            nsec: i64,
        }
        extern "C" {
            fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
        }
        const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
        let mut t = Timespec { sec: 0, nsec: 0 };
        // SAFETY: `t` is a valid, writable timespec for the call's duration.
        if unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut t) } == 0 {
            return t.sec as f64 + t.nsec as f64 * 1e-9;
        }
    }
    0.0
}
