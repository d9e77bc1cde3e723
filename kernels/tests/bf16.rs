//! bf16 conversion and the bf16 matrix-vector product on every path the host has, against f64 sums of the
//! same (exact) products and against the scalar oracle.

mod common;

use common::Rng;
use phasewise_kernels::bf16::{bf16_to_f32, f32_to_bf16, from_bf16, gemv_bf16, gemv_bf16_path, to_bf16, Bf16Path};
use phasewise_kernels::Par;

fn paths(test: &str) -> Vec<Bf16Path> {
    let mut v = Vec::new();
    for p in Bf16Path::ALL {
        if p.available() {
            v.push(p);
        } else {
            eprintln!("{test}: skipping the {} path: this CPU lacks its features", p.name());
        }
    }
    v
}

/// Round to nearest even by hand: 1 + 2^-8 is half-way between bf16 1.0 (0x3F80) and 1 + 2^-7 (0x3F81), so it
/// goes to the even 0x3F80; 1 + 3 * 2^-8 is half-way between 0x3F81 and 0x3F82 and goes to the even 0x3F82;
/// 1 + 2^-8 + 2^-20 is just above half-way and rounds up.
#[test]
fn conversion_rounds_to_nearest_even_and_keeps_specials() {
    assert_eq!(f32_to_bf16(1.0), 0x3F80);
    assert_eq!(f32_to_bf16(1.0 + 2f32.powi(-8)), 0x3F80);
    assert_eq!(f32_to_bf16(1.0 + 3.0 * 2f32.powi(-8)), 0x3F82);
    assert_eq!(f32_to_bf16(1.0 + 2f32.powi(-8) + 2f32.powi(-20)), 0x3F81);
    assert_eq!(f32_to_bf16(-2.0), 0xC000);
    assert_eq!(f32_to_bf16(f32::INFINITY), 0x7F80);
    assert!(bf16_to_f32(f32_to_bf16(f32::NAN)).is_nan());
    // The largest finite f32 rounds to infinity (as IEEE rounding does), not to a NaN.
    assert_eq!(f32_to_bf16(f32::MAX), 0x7F80);
    // Every bf16 value round-trips exactly, and the relative rounding error is at most half an ulp, 2^-8 (8 significant bits).
    let mut rng = Rng::new(5);
    let x = rng.vec(4096, 100.0);
    let mut h = vec![0u16; x.len()];
    let mut back = vec![0.0f32; x.len()];
    to_bf16(&x, &mut h);
    from_bf16(&h, &mut back);
    for (&a, &b) in x.iter().zip(&back) {
        assert!((a - b).abs() <= a.abs() * 2f32.powi(-8), "{a} -> {b}");
        assert_eq!(f32_to_bf16(b), f32_to_bf16(a));
    }
}

fn reference(rows: usize, cols: usize, w: &[u16], x: &[u16]) -> Vec<(f64, f64)> {
    (0..rows)
        .map(|r| {
            let (mut s, mut mag) = (0.0f64, 0.0f64);
            for p in 0..cols {
                let t = bf16_to_f32(w[r * cols + p]) as f64 * bf16_to_f32(x[p]) as f64;
                s += t;
                mag += t.abs();
            }
            (s, mag)
        })
        .collect()
}

/// Every product of two bf16 values is exact in f32, so each path differs from the f64 sum only by its f32
/// additions: at most (cols + 2) * 2^-24 * sum |terms| (the standard bound for a sum of `cols` terms, with room
/// for the final horizontal reduction).
#[test]
fn gemv_matches_f64_on_every_path_and_shape() {
    let mut rng = Rng::new(11);
    let shapes = [
        (0, 5),
        (1, 0),
        (1, 1),
        (3, 7),
        (4, 8),
        (5, 15),
        (7, 16),
        (8, 31),
        (9, 32),
        (13, 33),
        (17, 100),
        (64, 263),
        (33, 1027),
    ];
    for path in paths("gemv_bf16") {
        for &(rows, cols) in &shapes {
            let wf = rng.vec(rows * cols, 1.0);
            let xf = rng.vec(cols, 2.0);
            let (mut w, mut x) = (vec![0u16; wf.len()], vec![0u16; xf.len()]);
            to_bf16(&wf, &mut w);
            to_bf16(&xf, &mut x);
            let mut y = vec![f32::NAN; rows];
            gemv_bf16_path(path, Par::Seq, rows, cols, &w, cols, &x, &mut y);
            for (r, (want, mag)) in reference(rows, cols, &w, &x).into_iter().enumerate() {
                let tol = (cols as f64 + 2.0) * 2f64.powi(-24) * mag + 1e-30;
                let got = y[r] as f64;
                assert!(
                    (got - want).abs() <= tol,
                    "{} {rows}x{cols} row {r}: {got} vs {want} (tol {tol})",
                    path.name()
                );
            }
        }
    }
}

/// A leading dimension wider than the row, and the default path, agree with the oracle on a model shape.
#[test]
fn strided_rows_and_default_path_agree_with_the_oracle() {
    let mut rng = Rng::new(3);
    let (rows, cols, ld) = (96, 263, 300);
    let wf = rng.vec(rows * ld, 1.0);
    let xf = rng.vec(cols, 1.0);
    let (mut w, mut x) = (vec![0u16; wf.len()], vec![0u16; cols]);
    to_bf16(&wf, &mut w);
    to_bf16(&xf, &mut x);
    let mut want = vec![0.0f32; rows];
    gemv_bf16_path(Bf16Path::Scalar, Par::Seq, rows, cols, &w, ld, &x, &mut want);
    let mut got = vec![0.0f32; rows];
    gemv_bf16(Par::Seq, rows, cols, &w, ld, &x, &mut got);
    for r in 0..rows {
        let mag: f64 = (0..cols).map(|p| (bf16_to_f32(w[r * ld + p]) * bf16_to_f32(x[p])).abs() as f64).sum();
        assert!(((got[r] - want[r]) as f64).abs() <= 2.0 * (cols as f64 + 2.0) * 2f64.powi(-24) * mag, "row {r}");
    }
}

/// Two threads split rows only, so every row is computed by the same code as on one thread: bit-identical.
#[test]
fn two_threads_give_the_one_thread_result() {
    let mut rng = Rng::new(9);
    let (rows, cols) = (4096, 1024); // 8 MiB of bf16: above the threading threshold
    let wf = rng.vec(rows * cols, 1.0);
    let xf = rng.vec(cols, 1.0);
    let (mut w, mut x) = (vec![0u16; wf.len()], vec![0u16; cols]);
    to_bf16(&wf, &mut w);
    to_bf16(&xf, &mut x);
    let (mut a, mut b) = (vec![0.0f32; rows], vec![0.0f32; rows]);
    gemv_bf16(Par::Seq, rows, cols, &w, cols, &x, &mut a);
    gemv_bf16(Par::Rayon(2), rows, cols, &w, cols, &x, &mut b);
    assert_eq!(a, b);
}

/// The tolerance above is tight enough to see one wrong term: flipping the sign of one product in the middle of
/// a 1027-long row moves the sum by 2|t|, far outside (cols + 2) 2^-24 sum|t|.
#[test]
fn tolerance_catches_one_wrong_term() {
    let cols = 1027;
    let mut rng = Rng::new(21);
    let wf = rng.vec(cols, 1.0);
    let xf = rng.vec(cols, 1.0);
    let (mut w, mut x) = (vec![0u16; cols], vec![0u16; cols]);
    to_bf16(&wf, &mut w);
    to_bf16(&xf, &mut x);
    let (want, mag) = reference(1, cols, &w, &x)[0];
    let t = bf16_to_f32(w[500]) as f64 * bf16_to_f32(x[500]) as f64;
    let tol = (cols as f64 + 2.0) * 2f64.powi(-24) * mag;
    assert!(2.0 * t.abs() > tol, "term {t} too small for this check; pick another index");
    w[500] ^= 0x8000;
    let mut y = [0.0f32];
    gemv_bf16_path(Bf16Path::Scalar, Par::Seq, 1, cols, &w, cols, &x, &mut y);
    assert!((y[0] as f64 - want).abs() > tol);
}
