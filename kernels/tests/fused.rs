//! Fused epilogues against the unfused `vec` kernels they replace (bit-identical on the same path: same
//! operations in the same order) and against f64 maths.

mod common;

use common::{host_isas, Rng};
use phasewise_kernels::fused::{bias_act_rows_isa, blended_gemv_isa, expert_blend_rows_isa, lstm_cell_rows_isa, Act};
use phasewise_kernels::vec;

const ACTS: [Act; 3] = [Act::Identity, Act::Elu, Act::Plu { alpha: 0.1, c: 1.0 }];

fn unfused_act(isa: phasewise_kernels::Isa, act: Act, y: &mut [f32]) {
    let x = y.to_vec();
    match act {
        Act::Identity => {}
        Act::Elu => vec::elu_fwd_isa(isa, &x, y),
        Act::Plu { alpha, c } => vec::plu_fwd_isa(isa, alpha, c, &x, y),
    }
}

#[test]
fn bias_act_equals_bias_then_activation() {
    let mut rng = Rng::new(1);
    for isa in host_isas("bias_act_rows") {
        for &(rows, cols) in &[(1, 1), (3, 7), (2, 16), (5, 33), (1, 1024)] {
            for act in ACTS {
                let y0 = rng.vec(rows * cols, 3.0);
                let b = rng.vec(cols, 1.0);
                let mut fused = y0.clone();
                bias_act_rows_isa(isa, &mut fused, &b, act);
                let mut want = y0.clone();
                vec::add_bias_rows_isa(isa, &mut want, &b);
                unfused_act(isa, act, &mut want);
                assert_eq!(fused, want, "{} {rows}x{cols} {act:?}", isa.name());
            }
        }
    }
}

#[test]
fn expert_blend_equals_bias_then_axpy_blend() {
    let mut rng = Rng::new(2);
    for isa in host_isas("expert_blend_rows") {
        for &(rows, k, o) in &[(1, 1, 5), (1, 8, 512), (3, 8, 17), (4, 3, 33)] {
            for act in ACTS {
                let u = rng.vec(rows * k * o, 2.0);
                let b = rng.vec(k * o, 1.0);
                let w = rng.vec(rows * k, 1.0);
                let mut got = vec![f32::NAN; rows * o];
                expert_blend_rows_isa(isa, &u, &b, &w, k, &mut got, act);
                let mut ub = u.clone();
                vec::add_bias_rows_isa(isa, &mut ub, &b);
                let mut want = vec![0.0f32; rows * o];
                for r in 0..rows {
                    for e in 0..k {
                        let src = &ub[r * k * o + e * o..r * k * o + (e + 1) * o];
                        vec::axpy_isa(isa, w[r * k + e], src, &mut want[r * o..(r + 1) * o]);
                    }
                }
                unfused_act(isa, act, &mut want);
                assert_eq!(got, want, "{} rows {rows} K {k} O {o} {act:?}", isa.name());
            }
        }
    }
}

/// Against the cell equations in f64; the error is that of the exp polynomial (a few ulp) through two products.
#[test]
fn lstm_cell_matches_f64() {
    let mut rng = Rng::new(3);
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    for isa in host_isas("lstm_cell_rows") {
        for &(rows, hd) in &[(1, 1), (2, 7), (3, 16), (1, 1024), (4, 37)] {
            let a = rng.vec(rows * 4 * hd, 4.0);
            let (bi, bh) = (rng.vec(4 * hd, 1.0), rng.vec(4 * hd, 1.0));
            let c0 = rng.vec(rows * hd, 2.0);
            let mut c = c0.clone();
            let mut h = vec![f32::NAN; rows * hd];
            lstm_cell_rows_isa(isa, &a, &bi, &bh, &mut c, &mut h);
            for r in 0..rows {
                for j in 0..hd {
                    let z = |q: usize| ((a[r * 4 * hd + q * hd + j] + bi[q * hd + j]) + bh[q * hd + j]) as f64;
                    let cn = sig(z(1)) * c0[r * hd + j] as f64 + sig(z(0)) * z(2).tanh();
                    let hn = sig(z(3)) * cn.tanh();
                    let (gc, gh) = (c[r * hd + j] as f64, h[r * hd + j] as f64);
                    assert!((gc - cn).abs() <= 1e-6 * (1.0 + cn.abs()), "{} c[{r},{j}] {gc} vs {cn}", isa.name());
                    assert!((gh - hn).abs() <= 1e-6 * (1.0 + hn.abs()), "{} h[{r},{j}] {gh} vs {hn}", isa.name());
                }
            }
        }
    }
}

/// Against `(sum_k w_k M_k) x` in f64. Each blended weight carries K roundings and the dot `cols` more, so the
/// bound is (K + cols + 2) 2^-24 sum_p |x_p| sum_k |w_k M_k[r, p]|.
#[test]
fn blended_gemv_matches_f64() {
    let mut rng = Rng::new(4);
    for isa in host_isas("blended_gemv") {
        for &(k, rows, cols) in &[(1, 1, 1), (3, 5, 7), (8, 16, 33), (8, 33, 263)] {
            let w = rng.vec(k, 1.0);
            let m = rng.vec(k * rows * cols, 1.0);
            let x = rng.vec(cols, 1.0);
            let mut y = vec![f32::NAN; rows];
            blended_gemv_isa(isa, &w, &m, rows * cols, rows, cols, &x, &mut y);
            for r in 0..rows {
                let (mut s, mut mag) = (0.0f64, 0.0f64);
                for p in 0..cols {
                    for q in 0..k {
                        let t = w[q] as f64 * m[q * rows * cols + r * cols + p] as f64 * x[p] as f64;
                        s += t;
                        mag += t.abs();
                    }
                }
                let tol = (k + cols + 2) as f64 * 2f64.powi(-24) * mag;
                assert!((y[r] as f64 - s).abs() <= tol, "{} K {k} {rows}x{cols} row {r}: {} vs {s}", isa.name(), y[r]);
            }
            // The last rows of every plane, read through a wider plane stride, give the same rows.
            if rows > 2 {
                let mut part = vec![f32::NAN; 2];
                blended_gemv_isa(isa, &w, &m[(rows - 2) * cols..], rows * cols, 2, cols, &x, &mut part);
                assert_eq!(part, y[rows - 2..], "{} strided planes", isa.name());
            }
        }
    }
}
