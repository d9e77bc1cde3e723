//! The two products every weight matrix takes part in, through its prepacked operands when it has them.
//!
//! A weight slot `W (rows, cols)` (PyTorch's `(out, in)`, row-major) is multiplied as
//! * `y = x Wᵀ` (`x (m, cols)`, `y (m, rows)`): the forward of `Linear`, the LSTM's gate products, the
//!   experts' stacked outputs;
//! * `dx = dY W` (`dY (m, rows)`, `dx (m, cols)`): their input gradients.
//!
//! With `Params::prepack_matrix(w, rows, cols)` done since the last change of the weights, both run
//! `sgemm_packed` on the packs and skip packing `W` on every call; without, they are the plain `sgemm`
//! calls. The two give the same products up to the order of the additions within a KC block (the tests in
//! `tests/nn_equivalence.rs` bound the difference). The weight gradient `dW += dYᵀ x` has no weight operand
//! and stays a plain `sgemm` in the layers.

use phasewise_kernels::gemm::{sgemm, sgemm_packed};
use phasewise_kernels::{Par, Trans};

use crate::params::{ParamId, Params};

/// `y = x Wᵀ + beta y`, `x (m, cols)`, `y (m, rows)`, `W = p[w] (rows, cols)`.
#[allow(clippy::too_many_arguments)]
pub fn x_wt(par: Par, p: &Params, w: ParamId, m: usize, rows: usize, cols: usize, x: &[f32], beta: f32, y: &mut [f32]) {
    match p.packs(w) {
        Some(pk) if pk.rows == rows && pk.cols == cols => {
            sgemm_packed(par, Trans::N, m, 1.0, x, cols, &pk.wt, beta, y, rows)
        }
        _ => sgemm(par, Trans::N, Trans::T, m, rows, cols, 1.0, x, cols, p.value(w), cols, beta, y, rows),
    }
}

/// `dx += dY W` (`beta = 1`) or `dx = dY W` (`beta = 0`), `dY (m, rows)`, `dx (m, cols)`, `W = p[w] (rows, cols)`.
#[allow(clippy::too_many_arguments)]
pub fn dy_w(
    par: Par, p: &Params, w: ParamId, m: usize, rows: usize, cols: usize, dy: &[f32], beta: f32, dx: &mut [f32],
) {
    match p.packs(w) {
        Some(pk) if pk.rows == rows && pk.cols == cols => {
            sgemm_packed(par, Trans::N, m, 1.0, dy, rows, &pk.w, beta, dx, cols)
        }
        _ => sgemm(par, Trans::N, Trans::N, m, cols, rows, 1.0, dy, rows, p.value(w), cols, beta, dx, cols),
    }
}
