//! Every GEMM path the host can run against the f64 reference, over a written list of shapes.
//!
//! Tolerance, per element: `|c - ref| <= 2 u (256 + k/256 + 4) * (|alpha| sum_p |a_ip b_pj| + |beta c_ij|)`,
//! `u = 2^-24`. Why: every kernel sums each output in chains of at most 256 sequential fused multiply-adds
//! (the largest KC; the gemv forms are shorter or, with random-sign data, far below it), then adds at most
//! k/256 such partial sums into C, then applies alpha and beta: the classic bound `gamma_n sum |a||b|` with
//! n the chain length. It is still tight enough to catch a single wrong, dropped or doubled term at the largest
//! k here (4209), where one term is about sum/k = 2.4e-4 sum, seven times the bound.

mod common;

use common::{host_isas, Rng};
use phasewise_kernels::gemm::{reference, sgemm_isa, sgemm_packed_cols, sgemm_packed_isa, PackedB, Trans};
use phasewise_kernels::{Isa, Par};

const U: f64 = 1.0 / (1u64 << 24) as f64;

struct Case {
    ta: Trans,
    tb: Trans,
    m: usize,
    n: usize,
    k: usize,
    pad: usize,
    alpha: f32,
    beta: f32,
}

/// Stored (rows, cols) of op(X) = rows x cols.
fn stored(t: Trans, rows: usize, cols: usize) -> (usize, usize) {
    match t {
        Trans::N => (rows, cols),
        Trans::T => (cols, rows),
    }
}

/// Builds the operands of a case, runs the reference once, then every (isa, par) against it, both the
/// packing product and the prepacked one (B packed once per ISA), and the prepacked column-range entry point.
/// Returns the number of (isa, par) runs compared.
fn check_case(cs: &Case, isas: &[Isa], pars: &[Par], rng: &mut Rng) -> usize {
    let (ar, ac) = stored(cs.ta, cs.m, cs.k);
    let (br, bc) = stored(cs.tb, cs.k, cs.n);
    let (lda, ldb, ldc) = (ac + cs.pad, bc + cs.pad, cs.n + cs.pad);
    let a = rng.vec(ar * lda, 1.0);
    let b = rng.vec(br * ldb, 1.0);
    // beta == 0 must ignore C entirely: fill it with NaN. C's padding columns hold a sentinel that must survive.
    let c0: Vec<f32> = (0..cs.m * ldc)
        .map(|idx| {
            if idx % ldc >= cs.n {
                777.0
            } else if cs.beta == 0.0 {
                f32::NAN
            } else {
                rng.uniform()
            }
        })
        .collect();
    let mut want = c0.clone();
    reference::sgemm(cs.ta, cs.tb, cs.m, cs.n, cs.k, cs.alpha, &a, lda, &b, ldb, cs.beta, &mut want, ldc);
    let tol_factor = 2.0 * U * (256.0 + (cs.k / 256) as f64 + 4.0);
    // |alpha| sum_p |a_ip b_pj| + |beta c_ij|, once per case.
    let mut scale = vec![0.0f64; cs.m * cs.n];
    for i in 0..cs.m {
        for j in 0..cs.n {
            let mut mag = 0.0f64;
            for p in 0..cs.k {
                let av = match cs.ta {
                    Trans::N => a[i * lda + p],
                    Trans::T => a[p * lda + i],
                };
                let bv = match cs.tb {
                    Trans::N => b[p * ldb + j],
                    Trans::T => b[j * ldb + p],
                };
                mag += (av as f64 * bv as f64).abs();
            }
            let old = if cs.beta == 0.0 { 0.0 } else { (cs.beta as f64 * c0[i * ldc + j] as f64).abs() };
            scale[i * cs.n + j] = cs.alpha.abs() as f64 * mag + old;
        }
    }
    let mut runs = 0;
    for &isa in isas {
        // B packed once per case and ISA, then used by every thread setting.
        let bp = PackedB::pack_isa(isa, cs.tb, cs.k, cs.n, &b, ldb);
        for &par in pars {
            let mut got = c0.clone();
            sgemm_isa(isa, par, cs.ta, cs.tb, cs.m, cs.n, cs.k, cs.alpha, &a, lda, &b, ldb, cs.beta, &mut got, ldc);
            compare(cs, &format!("{isa:?} {par:?}"), &got, &want, &scale, tol_factor, ldc);
            let mut got = c0.clone();
            sgemm_packed_isa(isa, par, cs.ta, cs.m, cs.alpha, &a, lda, &bp, cs.beta, &mut got, ldc);
            compare(cs, &format!("{isa:?} {par:?} prepacked"), &got, &want, &scale, tol_factor, ldc);
            runs += 2;
        }
        // The column-range entry point, as a caller with its own threads uses it: two NR-aligned halves
        // (the second empty when n fits one panel).
        let mut got = c0.clone();
        let split = (cs.n / 2).div_ceil(bp.nr()) * bp.nr();
        let split = split.min(cs.n);
        for cols in [0..split, split..cs.n] {
            unsafe {
                sgemm_packed_cols(cs.ta, cs.m, cols, cs.alpha, &a, lda, &bp, cs.beta, got.as_mut_ptr(), ldc);
            }
        }
        compare(
            cs,
            &format!("{isa:?} prepacked columns 0..{split}, {split}..{}", cs.n),
            &got,
            &want,
            &scale,
            tol_factor,
            ldc,
        );
        runs += 1;
    }
    runs
}

/// Checks `got` against the reference `want` (element tolerance `tol_factor * scale`) and that C's padding
/// columns still hold the sentinel; panics with the first failure and the worst relative error.
fn compare(cs: &Case, what: &str, got: &[f32], want: &[f32], scale: &[f64], tol_factor: f64, ldc: usize) {
    let mut first: Option<String> = None;
    let mut worst = 0.0f64;
    for i in 0..cs.m {
        for j in 0..ldc {
            let idx = i * ldc + j;
            if j >= cs.n {
                assert_eq!(
                    got[idx].to_bits(),
                    777.0f32.to_bits(),
                    "{what} wrote outside C at ({i}, {j}) for {}",
                    describe(cs)
                );
                continue;
            }
            let sc = scale[i * cs.n + j];
            let diff = (got[idx] as f64 - want[idx] as f64).abs();
            let rel = if diff.is_nan() { f64::INFINITY } else { diff / sc.max(1e-30) };
            worst = worst.max(rel);
            // Negated `<=` so that NaN fails.
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            let bad = !(diff <= tol_factor * sc + 1e-30);
            if bad && first.is_none() {
                first = Some(format!(
                    "C({i}, {j}): got {} want {} (|diff| {diff:.3e}, tol {:.3e})",
                    got[idx],
                    want[idx],
                    tol_factor * sc
                ));
            }
        }
    }
    if let Some(f) = first {
        panic!(
            "{what} {}: first failure at {f}; max |diff| / sum|a||b| over C = {worst:.3e} (allowed {tol_factor:.3e})",
            describe(cs)
        );
    }
}

fn describe(cs: &Case) -> String {
    format!(
        "{:?}{:?} m={} n={} k={} pad={} alpha={} beta={}",
        cs.ta, cs.tb, cs.m, cs.n, cs.k, cs.pad, cs.alpha, cs.beta
    )
}

const PARS: [Par; 2] = [Par::Seq, Par::Rayon(2)];
const TRANS: [(Trans, Trans); 4] =
    [(Trans::N, Trans::N), (Trans::N, Trans::T), (Trans::T, Trans::N), (Trans::T, Trans::T)];
const ALPHAS: [f32; 4] = [1.0, 0.5, 0.0, -1.3];
const BETAS: [f32; 3] = [0.0, 1.0, 0.7];

/// Degenerate, edge and prime shapes (m, n, k), crossed with both transposes, every alpha and beta, tight and
/// padded leading dimensions, every host ISA and 1 or 2 threads.
#[test]
fn small_shapes_all_transposes_alpha_beta() {
    let shapes: &[(usize, usize, usize)] = &[
        // empty and K = 0
        (0, 0, 0),
        (0, 5, 3),
        (5, 0, 3),
        (5, 3, 0),
        (0, 0, 4),
        // ones
        (1, 1, 1),
        (1, 1, 7),
        (1, 9, 1),
        (9, 1, 1),
        (2, 3, 4),
        // around the tiles: AVX-512 12 x 32, AVX2 6 x 16, scalar 4 x 4 (MR-1, MR, MR+1 with NR-1, NR, NR+1)
        (11, 31, 17),
        (12, 32, 16),
        (13, 33, 18),
        (24, 64, 9),
        (25, 65, 3),
        (23, 63, 2),
        (14, 32, 5),
        (5, 15, 9),
        (6, 16, 8),
        (7, 17, 10),
        (12, 48, 5),
        (3, 3, 5),
        (4, 4, 4),
        (5, 5, 3),
        // primes
        (17, 19, 23),
        (29, 31, 37),
        (37, 41, 43),
        (61, 67, 71),
        // depth over one KC block (192 / 256), batch-1 and single-column gemv forms
        (33, 65, 300),
        (3, 70, 513),
        (1, 200, 300),
        (1, 33, 17),
        (100, 1, 300),
        (2, 1, 40),
        // wide: more than one NR panel row of tiles with a tall depth
        (3, 129, 64),
    ];
    let isas = host_isas("small_shapes_all_transposes_alpha_beta");
    let mut rng = Rng::new(1);
    let mut runs = 0;
    for &(m, n, k) in shapes {
        for (ta, tb) in TRANS {
            for pad in [0, 3] {
                for alpha in ALPHAS {
                    for beta in BETAS {
                        runs += check_case(&Case { ta, tb, m, n, k, pad, alpha, beta }, &isas, &PARS, &mut rng);
                    }
                }
            }
        }
    }
    assert!(runs > 0);
}

/// Shapes above the threading threshold (4 MFLOP), so `Par::Rayon(2)` really splits: rows (m >= n) and
/// columns (n > m), with parts that are not multiples of the tiles, one shape crossing MC (840) and one
/// crossing both MC and the AVX-512 NC (1024), whose row and column blocks the macrokernel balances.
#[test]
fn threaded_split_shapes() {
    let shapes: &[(usize, usize, usize)] =
        &[(150, 70, 250), (100, 130, 200), (851, 9, 300), (5, 4100, 120), (1703, 1060, 40)];
    let isas = host_isas("threaded_split_shapes");
    let mut rng = Rng::new(2);
    for &(m, n, k) in shapes {
        for (ta, tb) in TRANS {
            for (alpha, beta) in [(1.0, 0.0), (-1.3, 0.7)] {
                check_case(&Case { ta, tb, m, n, k, pad: 1, alpha, beta }, &isas, &PARS, &mut rng);
            }
        }
    }
}

/// Every real layer shape of the models (METHOD.md), in the layout the layer uses, at batch 32 (training) and
/// batch 1 (inference). Forward `y = x W^T`: (B x in)(in x out)^T is NT; weight gradient `dW = dy^T x`:
/// (out x B)(B x in) is TN; input gradient `dx = dy W`: (B x out)(out x in) is NN; PAE conv
/// `W (23 x 69*61) col (69*61 x 61)` is NN.
#[test]
fn model_layer_shapes() {
    let b = 32;
    let layers: &[(usize, usize)] = &[(222, 512), (1024, 4096), (263, 4096), (544, 4096), (512, 1440)];
    let mut cases = Vec::new();
    for &(inp, out) in layers {
        cases.push((Trans::N, Trans::T, b, out, inp)); // forward
        cases.push((Trans::N, Trans::T, 1, out, inp)); // forward, one character
    }
    cases.push((Trans::T, Trans::N, 512, 222, b)); // dW of the 222 -> 512 layer
    cases.push((Trans::T, Trans::N, 4096, 1024, b)); // dW of the 1024 -> 4096 layer
    cases.push((Trans::N, Trans::N, b, 1024, 4096)); // dx of the 1024 -> 4096 layer
    cases.push((Trans::N, Trans::N, 1, 1024, 4096)); // dx at batch 1 (axpy form)
    cases.push((Trans::N, Trans::N, 23, 61, 69 * 61)); // PAE conv via im2col
    cases.push((Trans::T, Trans::N, 2048, 263, 24 * b)); // an expert layer's dW stacked over a BPMoE rollout
    let isas = host_isas("model_layer_shapes");
    let mut rng = Rng::new(3);
    for (ta, tb, m, n, k) in cases {
        check_case(&Case { ta, tb, m, n, k, pad: 0, alpha: 1.0, beta: 0.0 }, &isas, &PARS, &mut rng);
    }
    // Deeper than the prepacked product's A budget on any L2 up to 16 MiB (300 x 8000 floats = 9.6 MB of packed
    // A), so its depth is cut into chunks: beta must apply once, at the first chunk, and alpha to every one.
    for (ta, tb) in [(Trans::N, Trans::N), (Trans::N, Trans::T), (Trans::T, Trans::T)] {
        check_case(&Case { ta, tb, m: 300, n: 40, k: 8000, pad: 3, alpha: 0.5, beta: -1.5 }, &isas, &PARS, &mut rng);
    }
    // Accumulating into an existing gradient (beta = 1) on one large shape, and on a tall one over several MC
    // and depth blocks.
    for (m, n, k) in [(512, 222, b), (1000, 70, 700)] {
        check_case(
            &Case { ta: Trans::T, tb: Trans::N, m, n, k, pad: 0, alpha: 1.0, beta: 1.0 },
            &isas,
            &PARS,
            &mut rng,
        );
    }
}

/// A path that reads or writes the wrong element must fail this suite: planting a one-element error in the
/// result (what a wrong edge store would do) is caught at the tolerance used above.
#[test]
fn tolerance_catches_one_wrong_term_at_largest_k() {
    let (m, n, k) = (2, 3, 69 * 61);
    let mut rng = Rng::new(4);
    let a = rng.vec(m * k, 1.0);
    let b = rng.vec(k * n, 1.0);
    let mut want = vec![0.0; m * n];
    reference::sgemm(Trans::N, Trans::N, m, n, k, 1.0, &a, k, &b, n, 0.0, &mut want, n);
    let mag: f64 = (0..k).map(|p| (a[k + p] as f64 * b[p * n + 2] as f64).abs()).sum();
    let tol = 2.0 * U * (256.0 + (k / 256) as f64 + 4.0) * mag;
    // Drop the term of average magnitude (mag / k) from C(1, 2): a kernel that skipped one depth step.
    let term = |p: usize| a[k + p] as f64 * b[p * n + 2] as f64;
    let p_avg = (0..k)
        .min_by(|&x, &y| (term(x).abs() - mag / k as f64).abs().total_cmp(&(term(y).abs() - mag / k as f64).abs()))
        .unwrap();
    let planted = (want[n + 2] as f64 - term(p_avg)) as f32;
    let diff = (planted as f64 - want[n + 2] as f64).abs();
    assert!(diff > 3.0 * tol, "a dropped term ({diff:.3e}) would pass the tolerance {tol:.3e}");
}

/// matrixmultiply-style guard: when PHASEWISE_ISA names a path, that is the path the kernels take.
#[test]
fn ensure_requested_isa_is_used() {
    match std::env::var("PHASEWISE_ISA") {
        Ok(v) if !v.is_empty() => {
            let want = Isa::parse(&v).unwrap_or_else(|| panic!("PHASEWISE_ISA={v:?} is not scalar|avx2|avx512"));
            assert!(want.available(), "PHASEWISE_ISA={v} requested, but this CPU cannot run it: the test of that path would be silently skipped");
            assert_eq!(phasewise_kernels::isa(), want);
        }
        _ => eprintln!(
            "ensure_requested_isa_is_used: PHASEWISE_ISA not set; the best path is {:?}",
            phasewise_kernels::isa()
        ),
    }
}

/// The register transposes used when packing W^T (AVX-512 16 x 16, AVX2 8 x 8), over every position.
#[test]
fn register_transposes_are_transposes() {
    let src: Vec<f32> = (0..256).map(|i| i as f32).collect();
    for isa in [Isa::Avx512, Isa::Avx2] {
        match phasewise_kernels::gemm::transpose_block_for_test(isa, &src) {
            Some((t, out)) => {
                for r in 0..t {
                    for q in 0..t {
                        assert_eq!(
                            out[q * t + r],
                            src[r * t + q],
                            "{isa:?} {t}x{t} transpose wrong at row {q}, col {r}"
                        );
                    }
                }
            }
            None => {
                eprintln!("register_transposes_are_transposes: skipped {isa:?}, the CPU lacks it")
            }
        }
    }
}

/// The explicit `gemv` entry point (dot form) against the reference, with a padded leading dimension, both
/// thread settings (512 x 300 x 4 B is below the 2-thread threshold; 1024 x 700 above it), beta 0 (NaN y) and 0.7.
#[test]
fn explicit_gemv_matches_reference() {
    use phasewise_kernels::gemm::gemv::gemv;
    let mut rng = Rng::new(5);
    for &(rows, cols) in &[(0usize, 5usize), (7, 0), (1, 1), (33, 17), (512, 300), (1024, 700)] {
        let ldw = cols + 3;
        let w = rng.vec(rows * ldw, 1.0);
        let x = rng.vec(cols, 1.0);
        for beta in [0.0f32, 0.7] {
            let y0: Vec<f32> = (0..rows).map(|_| if beta == 0.0 { f32::NAN } else { rng.uniform() }).collect();
            let mut want = y0.clone();
            reference::sgemm(Trans::N, Trans::T, 1, rows, cols, 1.5, &x, cols, &w, ldw, beta, &mut want, rows.max(1));
            for par in PARS {
                let mut y = y0.clone();
                gemv(par, rows, cols, 1.5, &w, ldw, &x, beta, &mut y);
                for r in 0..rows {
                    let mag: f64 = (0..cols).map(|p| (w[r * ldw + p] as f64 * x[p] as f64).abs()).sum::<f64>() * 1.5
                        + if beta == 0.0 { 0.0 } else { (beta * y0[r]).abs() as f64 };
                    assert!(
                        (y[r] as f64 - want[r] as f64).abs() <= 2.0 * U * 260.0 * mag + 1e-30,
                        "gemv {par:?} {rows}x{cols} beta {beta} at row {r}: {} vs {}",
                        y[r],
                        want[r]
                    );
                }
            }
        }
    }
}

/// A B packed for one path is refused by a product on another (the panel widths differ), with the fix in the
/// message.
#[test]
fn prepacked_refuses_another_isa() {
    let isas = host_isas("prepacked_refuses_another_isa");
    let b = vec![1.0f32; 8 * 40];
    let a = vec![1.0f32; 3 * 8];
    for &packed_for in &isas {
        for &run_on in &isas {
            let bp = PackedB::pack_isa(packed_for, Trans::T, 8, 40, &b, 8);
            assert_eq!(bp.isa(), packed_for);
            let mut c = vec![0.0f32; 3 * 40];
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                sgemm_packed_isa(run_on, Par::Seq, Trans::N, 3, 1.0, &a, 8, &bp, 0.0, &mut c, 40)
            }));
            if packed_for == run_on {
                assert!(r.is_ok(), "{packed_for:?} on its own path failed");
                assert!(c.iter().all(|&v| v == 8.0), "{packed_for:?}: 3x8 ones times 8x40 ones is 8 everywhere");
            } else {
                let msg = r.expect_err("a mismatched path must be refused");
                let msg = msg.downcast_ref::<String>().cloned().unwrap_or_default();
                assert!(msg.contains("pack it again"), "{packed_for:?} on {run_on:?}: message {msg:?}");
            }
        }
    }
}

/// The balanced depth blocks (`params::depth_block`) cut every k into ceil(k / KC) blocks of at most KC,
/// the last never thinner than the others by more than the rounding unit, so no block is a thin leftover.
#[test]
fn depth_blocks_are_balanced_and_never_above_kc() {
    use phasewise_kernels::gemm::params::depth_block;
    for kc in [1usize, 3, 7, 12, 128, 192, 256] {
        for k in 1..=1200usize {
            let kcb = depth_block(k, kc);
            assert!((1..=kc).contains(&kcb), "k {k} kc {kc}: block {kcb} outside 1..=KC");
            let blocks = k.div_ceil(kcb);
            assert_eq!(blocks, k.div_ceil(kc), "k {k} kc {kc}: {blocks} blocks of {kcb}, more than needed");
            let last = k - (blocks - 1) * kcb;
            let unit = if kc.is_multiple_of(4) { 4 } else { 1 };
            // Equal blocks up to the rounding: the leftover is at most `unit` per block shorter.
            assert!(
                last + unit * blocks > kcb,
                "k {k} kc {kc}: last block {last} of {blocks} x {kcb} is a thin leftover"
            );
        }
    }
    // The models' ragged depths at the AVX-512 KC: what the docs of `depth_block` promise.
    assert_eq!(depth_block(263, 192), 132);
    assert_eq!(depth_block(222, 192), 112);
    assert_eq!(depth_block(1024, 192), 172);
    assert_eq!(depth_block(64, 192), 64);
}

/// The packing product under explicit blockings whose KC does not divide k and is not a multiple of 4 (the
/// asm kernel's unroll), with MC and NC cutting several blocks too, against the f64 reference.
#[test]
fn explicit_blockings_with_ragged_depth_blocks() {
    use phasewise_kernels::gemm::{sgemm_with, Blocking};
    let isas = host_isas("explicit_blockings_with_ragged_depth_blocks");
    let mut rng = Rng::new(9);
    for blk in
        [Blocking { mc: 24, kc: 7, nc: 64 }, Blocking { mc: 12, kc: 13, nc: 32 }, Blocking { mc: 36, kc: 20, nc: 96 }]
    {
        for &(m, n, k) in &[(37usize, 70usize, 61usize), (25, 33, 200), (13, 129, 29)] {
            let (ta, tb) = (Trans::N, Trans::T);
            let (lda, ldb, ldc) = (k, k, n);
            let a = rng.vec(m * lda, 1.0);
            let b = rng.vec(n * ldb, 1.0);
            let c0 = rng.vec(m * ldc, 1.0);
            let mut want = c0.clone();
            reference::sgemm(ta, tb, m, n, k, 0.9, &a, lda, &b, ldb, 0.3, &mut want, ldc);
            for &isa in &isas {
                let mut got = c0.clone();
                sgemm_with(isa, blk, Par::Seq, ta, tb, m, n, k, 0.9, &a, lda, &b, ldb, 0.3, &mut got, ldc);
                let worst = got.iter().zip(&want).map(|(g, w)| (g - w).abs() / (1.0 + w.abs())).fold(0.0f32, f32::max);
                // Sums of <= 200 products of values in [-1, 1]: f32 rounding stays far below 1e-4 relative.
                assert!(worst < 1e-4, "{isa:?} {blk:?} {m}x{n}x{k}: worst relative difference {worst:e}");
            }
        }
    }
}

/// The AVX-512 kernel has two schedules of the same FMAs (`BroadcastForm`), one chosen per CPU. Whichever this
/// host picks, the other must compute exactly the same tile: both forms, bit for bit, on every row and column
/// edge (including the 8- and 4-row loops), depths around the 4-step unroll, beta 0 over NaN and beta != 0,
/// and neither may write outside the tile. Both are also held to the f64 product.
#[cfg(target_arch = "x86_64")]
#[test]
fn avx512_broadcast_forms_agree_on_every_edge() {
    use phasewise_kernels::gemm::{avx512_tile, broadcast_form, BroadcastForm};
    if !Isa::Avx512.available() {
        eprintln!("avx512_broadcast_forms_agree_on_every_edge: skipped: this CPU lacks AVX-512F");
        return;
    }
    eprintln!("this CPU's default form: {:?} (vendor {})", broadcast_form(), phasewise_kernels::gemm::cpu_vendor());
    const MR: usize = 12;
    const NR: usize = 32;
    let ldc = NR + 5;
    let mut rng = Rng::new(71);
    let mut tiles = 0;
    for &k in &[0usize, 1, 3, 4, 5, 8, 13, 192] {
        let pa = rng.vec(MR * k, 1.0);
        let pb = rng.vec(NR * k, 1.0);
        for mr in 1..=MR {
            for nr in 1..=NR {
                for &(alpha, beta) in &[(1.0f32, 0.0f32), (-0.75, 0.5)] {
                    let c0: Vec<f32> = if beta == 0.0 { vec![f32::NAN; MR * ldc] } else { rng.vec(MR * ldc, 1.0) };
                    let mut got = [c0.clone(), c0.clone()];
                    for (g, form) in got.iter_mut().zip([BroadcastForm::Folded, BroadcastForm::Separate]) {
                        assert!(avx512_tile(form, k, &pa, &pb, g, ldc, alpha, beta, mr, nr));
                    }
                    for i in 0..MR {
                        for j in 0..ldc {
                            let at = i * ldc + j;
                            let (f, s) = (got[0][at], got[1][at]);
                            if i >= mr || j >= nr {
                                assert!(
                                    f.to_bits() == c0[at].to_bits() && s.to_bits() == c0[at].to_bits(),
                                    "k {k} mr {mr} nr {nr}: C[{i}][{j}] outside the tile was written"
                                );
                                continue;
                            }
                            assert_eq!(f.to_bits(), s.to_bits(), "k {k} mr {mr} nr {nr} C[{i}][{j}]: {f} vs {s}");
                            let (mut want, mut mag) = (0.0f64, 0.0f64);
                            for p in 0..k {
                                let t = pa[p * MR + i] as f64 * pb[p * NR + j] as f64;
                                want += t;
                                mag += t.abs();
                            }
                            let cb = if beta == 0.0 { 0.0 } else { beta as f64 * c0[at] as f64 };
                            let want = alpha as f64 * want + cb;
                            let tol = 2.0 * U * (k as f64 + 4.0) * (alpha.abs() as f64 * mag + cb.abs()) + 1e-30;
                            assert!(
                                (f as f64 - want).abs() <= tol,
                                "k {k} mr {mr} nr {nr} C[{i}][{j}]: {f}, want {want} (tol {tol:.2e})"
                            );
                        }
                    }
                    tiles += 1;
                }
            }
        }
    }
    assert_eq!(tiles, 8 * MR * NR * 2);
}

/// The broadcast form follows the documented policy: the override when `PHASEWISE_AVX512_BROADCAST` is set to a
/// known value, else separate broadcasts on AMD and folded ones elsewhere; the names round-trip.
#[cfg(target_arch = "x86_64")]
#[test]
fn broadcast_form_follows_the_vendor_policy() {
    use phasewise_kernels::gemm::{broadcast_form, cpu_vendor, BroadcastForm};
    for f in [BroadcastForm::Folded, BroadcastForm::Separate] {
        assert_eq!(BroadcastForm::parse(f.name()), Some(f));
        assert_eq!(BroadcastForm::parse(&format!(" {} ", f.name().to_uppercase())), Some(f));
    }
    assert_eq!(BroadcastForm::parse("fold"), None);
    let vendor = cpu_vendor();
    assert_eq!(vendor.len(), 12, "cpuid leaf 0 vendor string {vendor:?}");
    let default = if vendor == "AuthenticAMD" { BroadcastForm::Separate } else { BroadcastForm::Folded };
    let want = match std::env::var("PHASEWISE_AVX512_BROADCAST") {
        Ok(v) if !v.is_empty() => BroadcastForm::parse(&v).unwrap_or(default),
        _ => default,
    };
    assert_eq!(broadcast_form(), want, "vendor {vendor}");
}

/// The prepacked product's B-panel prefetch (`prepacked::panel_prefetch`) follows its documented policy (the
/// override when `PHASEWISE_PREPACKED_PREFETCH` is off|burst|spread, else spread), and it changes no value: the
/// three modes give bit-identical C on every host path, over shapes with several depth blocks, several column
/// panels, row edges and a depth chunk (k = 4096), one and two threads. No other test flips it, so the first
/// read here is the policy's.
#[test]
fn prepacked_panel_prefetch_follows_its_policy_and_changes_no_value() {
    use phasewise_kernels::gemm::prepacked::{panel_prefetch, set_panel_prefetch_for_tuning, PanelPrefetch};
    let want = std::env::var("PHASEWISE_PREPACKED_PREFETCH")
        .ok()
        .and_then(|v| PanelPrefetch::parse(&v))
        .unwrap_or(PanelPrefetch::Spread);
    assert_eq!(panel_prefetch(), want);
    let isas = host_isas("prepacked_panel_prefetch_follows_its_policy_and_changes_no_value");
    let mut rng = Rng::new(907);
    let mut cases = 0;
    let modes = [PanelPrefetch::Spread, PanelPrefetch::Burst, PanelPrefetch::Off];
    for &(m, n, k) in &[(64usize, 200usize, 700usize), (13, 70, 530), (1, 33, 300), (37, 96, 4096)] {
        let a = rng.vec(m * k, 1.0);
        let b = rng.vec(n * k, 1.0);
        for &isa in &isas {
            let bp = PackedB::pack_isa(isa, Trans::T, k, n, &b, k);
            for par in [Par::Seq, Par::Rayon(2)] {
                let mut got = [vec![0.0f32; m * n], vec![0.0f32; m * n], vec![0.0f32; m * n]];
                for (g, mode) in got.iter_mut().zip(modes) {
                    set_panel_prefetch_for_tuning(mode);
                    sgemm_packed_isa(isa, par, Trans::N, m, 1.0, &a, k, &bp, 0.0, g, n);
                }
                for (g, mode) in got[1..].iter().zip(&modes[1..]) {
                    let same = got[0].iter().zip(g).all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(same, "{isa:?} {par:?} {m}x{n}x{k}: {mode:?} gave another C than Spread");
                }
                assert!(got[0].iter().any(|x| *x != 0.0), "{isa:?} {m}x{n}x{k}: C was not written");
                cases += 1;
            }
        }
    }
    set_panel_prefetch_for_tuning(want);
    assert_eq!(cases, 4 * 2 * isas.len());
}
