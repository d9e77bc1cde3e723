//! Fused epilogues for inference: one pass over an output instead of two or three.
//!
//! * [`bias_act_rows`]: `y[r, :] = act(y[r, :] + b)` (bias add and activation of a linear layer in one pass).
//! * [`expert_blend_rows`]: `y[r, :] = act(sum_k w[r, k] (u[r, k, :] + b[k, :]))`: the output blend of K
//!   experts whose outputs `u (R, K*O)` came from one product with the stacked weights, with the expert biases,
//!   the gate coefficients `w (R, K)` and the activation in one pass.
//! * [`lstm_cell_rows`]: the LSTM cell update from pre-activation gates `a (R, 4H)` (order i, f, g, o), with
//!   both biases: `c = σ(a_f) c + σ(a_i) tanh(a_g)`, `h = σ(a_o) tanh(c)`, `c` updated in place.
//! * [`blended_gemv`]: `y = (sum_k w_k M_k) x` for K stacked matrices `M (K*rows, cols)`: the weight-blended
//!   form of the expert product, blending each row in registers (never writing the blended matrix).
//!
//! Each is one generic body over [`Simd`] on the three paths, like [`crate::vec`], and computes the same
//! arithmetic in the same order as the unfused sequence of `vec` kernels it replaces (bias add, then the
//! activation of `vec`; blend terms added in expert order with an FMA), so fused and unfused agree to the
//! rounding of the activation's polynomial (identical on one path).

use crate::simd::{isa_fns, Simd};
use crate::vec::{elu, ld, plu, row_count, sigmoid, st, tanh};

/// The activation applied by a fused epilogue (the formulas of [`crate::vec`]'s forward kernels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Act {
    Identity,
    /// `x` for x > 0, `e^x - 1` else.
    Elu,
    /// `max(alpha (x + c) - c, min(alpha (x - c) + c, x))`.
    Plu {
        alpha: f32,
        c: f32,
    },
}

#[inline(always)]
unsafe fn apply<S: Simd>(act: Act, v: S::V) -> S::V {
    match act {
        Act::Identity => v,
        Act::Elu => elu::<S>(v),
        Act::Plu { alpha, c } => plu::<S>(S::splat(alpha), S::splat(c), v),
    }
}

/// `y[r, :] = act(y[r, :] + bias)` for `y (R, C)`, `bias (C)`.
pub fn bias_act_rows(y: &mut [f32], bias: &[f32], act: Act) {
    bias_act_rows_isa(crate::isa(), y, bias, act)
}
isa_fns!(
    /// [`bias_act_rows`] on a forced path.
    pub fn bias_act_rows_isa => bias_act_rows_g(y: &mut [f32], bias: &[f32], act: Act)
);
#[inline(always)]
unsafe fn bias_act_rows_g<S: Simd>(y: &mut [f32], bias: &[f32], act: Act) {
    let cols = bias.len();
    let rows = row_count("bias_act_rows", y.len(), cols);
    for r in 0..rows {
        let (yp, bp) = (y.as_mut_ptr().add(r * cols), bias.as_ptr());
        let mut j = 0;
        while j < cols {
            let c = (cols - j).min(S::LANES);
            let v = S::add(ld::<S>(yp.add(j), c), ld::<S>(bp.add(j), c));
            st::<S>(yp.add(j), c, apply::<S>(act, v));
            j += c;
        }
    }
}

/// `y[r, :] = act(sum_k w[r, k] (u[r, k*O..(k+1)*O] + bias[k*O..(k+1)*O]))` for `u (R, K*O)`, `bias (K*O)`,
/// `w (R, K)`, `y (R, O)`; the sum runs k = 0, 1, ... with one FMA per term from 0.
pub fn expert_blend_rows(u: &[f32], bias: &[f32], w: &[f32], experts: usize, y: &mut [f32], act: Act) {
    expert_blend_rows_isa(crate::isa(), u, bias, w, experts, y, act)
}
isa_fns!(
    /// [`expert_blend_rows`] on a forced path.
    pub fn expert_blend_rows_isa => expert_blend_rows_g(u: &[f32], bias: &[f32], w: &[f32], experts: usize,
        y: &mut [f32], act: Act)
);
#[inline(always)]
unsafe fn expert_blend_rows_g<S: Simd>(u: &[f32], bias: &[f32], w: &[f32], experts: usize, y: &mut [f32], act: Act) {
    let ko = bias.len();
    assert!(experts > 0 && ko.is_multiple_of(experts), "expert_blend_rows: bias of {ko} is not K={experts} experts");
    let o = ko / experts;
    let rows = row_count("expert_blend_rows", u.len(), ko);
    assert_eq!(w.len(), rows * experts, "expert_blend_rows: w is not (R={rows}, K={experts})");
    assert_eq!(y.len(), rows * o, "expert_blend_rows: y is not (R={rows}, O={o})");
    for r in 0..rows {
        let (up, yp) = (u.as_ptr().add(r * ko), y.as_mut_ptr().add(r * o));
        let mut j = 0;
        while j < o {
            let c = (o - j).min(S::LANES);
            let mut acc = S::zero();
            for k in 0..experts {
                let v = S::add(ld::<S>(up.add(k * o + j), c), ld::<S>(bias.as_ptr().add(k * o + j), c));
                acc = S::fma(S::splat(w[r * experts + k]), v, acc);
            }
            st::<S>(yp.add(j), c, apply::<S>(act, acc));
            j += c;
        }
    }
}

/// LSTM cell for `a (R, 4H)` pre-activations without bias (gate blocks i, f, g, o), `b_ih, b_hh (4H)`,
/// `c (R, H)` the cell state (updated in place) and `h (R, H)` the new hidden state:
/// `z = (a + b_ih) + b_hh`, `c = σ(z_f) c + σ(z_i) tanh(z_g)`, `h = σ(z_o) tanh(c)`.
pub fn lstm_cell_rows(a: &[f32], b_ih: &[f32], b_hh: &[f32], c: &mut [f32], h: &mut [f32]) {
    lstm_cell_rows_isa(crate::isa(), a, b_ih, b_hh, c, h)
}
isa_fns!(
    /// [`lstm_cell_rows`] on a forced path.
    pub fn lstm_cell_rows_isa => lstm_cell_rows_g(a: &[f32], b_ih: &[f32], b_hh: &[f32], c: &mut [f32],
        h: &mut [f32])
);
#[inline(always)]
unsafe fn lstm_cell_rows_g<S: Simd>(a: &[f32], b_ih: &[f32], b_hh: &[f32], c: &mut [f32], h: &mut [f32]) {
    let h4 = b_ih.len();
    assert!(h4.is_multiple_of(4) && b_hh.len() == h4, "lstm_cell_rows: biases are not (4H)");
    let hd = h4 / 4;
    let rows = row_count("lstm_cell_rows", a.len(), h4);
    assert!(c.len() == rows * hd && h.len() == rows * hd, "lstm_cell_rows: c/h are not (R={rows}, H={hd})");
    let (bi, bh) = (b_ih.as_ptr(), b_hh.as_ptr());
    for r in 0..rows {
        let (ap, cp, hp) = (a.as_ptr().add(r * h4), c.as_mut_ptr().add(r * hd), h.as_mut_ptr().add(r * hd));
        let mut j = 0;
        while j < hd {
            let n = (hd - j).min(S::LANES);
            // A macro, not a closure: a closure would be a function without the path's target features.
            macro_rules! z {
                ($q:expr) => {
                    S::add(
                        S::add(ld::<S>(ap.add($q * hd + j), n), ld::<S>(bi.add($q * hd + j), n)),
                        ld::<S>(bh.add($q * hd + j), n),
                    )
                };
            }
            let (ig, fg, gg, og) = (sigmoid::<S>(z!(0)), sigmoid::<S>(z!(1)), tanh::<S>(z!(2)), sigmoid::<S>(z!(3)));
            let cn = S::add(S::mul(fg, ld::<S>(cp.add(j), n)), S::mul(ig, gg));
            st::<S>(cp.add(j), n, cn);
            st::<S>(hp.add(j), n, S::mul(og, tanh::<S>(cn)));
            j += n;
        }
    }
}

/// `y = (sum_k w[k] M_k) x` for K row-major `rows x cols` matrices `M_k` starting `plane` floats apart in `m`
/// (`plane = rows * cols` for a tight stack; larger to take the same rows of each expert of a bigger stack),
/// `x (cols)`, `y (rows)`. Each row of the blend is formed in registers, chunk by chunk, and dotted with `x`.
pub fn blended_gemv(w: &[f32], m: &[f32], plane: usize, rows: usize, cols: usize, x: &[f32], y: &mut [f32]) {
    blended_gemv_isa(crate::isa(), w, m, plane, rows, cols, x, y)
}
isa_fns!(
    /// [`blended_gemv`] on a forced path.
    pub fn blended_gemv_isa => blended_gemv_g(w: &[f32], m: &[f32], plane: usize, rows: usize, cols: usize,
        x: &[f32], y: &mut [f32])
);
#[inline(always)]
unsafe fn blended_gemv_g<S: Simd>(
    w: &[f32], m: &[f32], plane: usize, rows: usize, cols: usize, x: &[f32], y: &mut [f32],
) {
    let k = w.len();
    assert!(
        k >= 1
            && plane >= rows * cols
            && m.len() >= (k - 1) * plane + rows * cols
            && x.len() == cols
            && y.len() == rows,
        "blended_gemv: M is not K={k} planes of {rows} x {cols} {plane} apart, or x, y do not fit"
    );
    for r in 0..rows {
        let row = m.as_ptr().add(r * cols);
        let mut acc = S::zero();
        let mut j = 0;
        while j < cols {
            let n = (cols - j).min(S::LANES);
            let mut blend = S::mul(S::splat(w[0]), ld::<S>(row.add(j), n));
            for q in 1..k {
                blend = S::fma(S::splat(w[q]), ld::<S>(row.add(q * plane + j), n), blend);
            }
            acc = S::fma(blend, ld::<S>(x.as_ptr().add(j), n), acc);
            j += n;
        }
        y[r] = S::reduce_sum(acc);
    }
}
