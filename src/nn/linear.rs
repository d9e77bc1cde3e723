//! Fully connected layer (PyTorch `nn.Linear` semantics): the worked example of the layer convention.
//!
//! Shapes: `x` is `(B, in)`, `W` is stored `(out, in)` (PyTorch's layout, so checkpoints map one to one),
//! `b` is `(out)`, `y` is `(B, out)`, all row-major.
//!
//! Forward:   `y[n,o] = sum_i x[n,i] W[o,i] + b[o]`, i.e. `Y = X Wᵀ + 1 bᵀ` (one GEMM for the whole batch).
//!
//! Backward, with `dY = dL/dY` `(B, out)`:
//! * `dL/dW[o,i] = sum_n dY[n,o] x[n,i]`  ->  `dW += dYᵀ X`   `(out, in)` (GEMM with A transposed)
//! * `dL/db[o]   = sum_n dY[n,o]`          ->  `db += column sums of dY`
//! * `dL/dx[n,i] = sum_o dY[n,o] W[o,i]`  ->  `dX += dY W`    `(B, in)`
//!
//! All three accumulate (GEMMs with `beta = 1`). Initialisation is PyTorch's default (see [`crate::params`]).

use phasewise_kernels::{vec, Par};

use super::{matmul, reuse, Mode};
use crate::params::{Grads, Init, ParamId, Params};
use crate::rng::Rng;

/// `y = x Wᵀ + b`.
#[derive(Clone, Debug)]
pub struct Linear {
    pub in_dim: usize,
    pub out_dim: usize,
    /// `"{name}.w"`, shape `(out, in)`.
    pub w: ParamId,
    /// `"{name}.b"`, shape `(out)`; `None` for a bias-free layer.
    pub b: Option<ParamId>,
    /// Threads for the GEMMs (default `Par::Seq`; the training loop may pass more for large batches).
    pub par: Par,
}

/// What backward needs: a copy of the input `(B, in)`.
#[derive(Clone, Debug, Default)]
pub struct LinearCache {
    pub x: Vec<f32>,
    pub batch: usize,
}

impl Linear {
    /// A layer with weight and bias, initialised as PyTorch does.
    pub fn new(p: &mut Params, name: &str, in_dim: usize, out_dim: usize, rng: &mut Rng) -> Self {
        let w = p.add(&format!("{name}.w"), &[out_dim, in_dim], Init::KaimingUniform { fan_in: in_dim }, rng);
        let b = p.add(&format!("{name}.b"), &[out_dim], Init::bias_for(in_dim), rng);
        Linear { in_dim, out_dim, w, b: Some(b), par: Par::Seq }
    }

    /// A layer without bias (`y = x Wᵀ`), e.g. attention projections.
    pub fn new_no_bias(p: &mut Params, name: &str, in_dim: usize, out_dim: usize, rng: &mut Rng) -> Self {
        let w = p.add(&format!("{name}.w"), &[out_dim, in_dim], Init::KaimingUniform { fan_in: in_dim }, rng);
        Linear { in_dim, out_dim, w, b: None, par: Par::Seq }
    }

    /// The same layer with its GEMMs run under `par`.
    pub fn with_par(mut self, par: Par) -> Self {
        self.par = par;
        self
    }

    /// Forward without a cache (inference): `y (B, out) = x (B, in) Wᵀ + b`.
    pub fn infer(&self, p: &Params, x: &[f32], batch: usize, y: &mut [f32]) {
        assert_eq!(
            x.len(),
            batch * self.in_dim,
            "Linear: x is {} floats, expected B={batch} x in={}",
            x.len(),
            self.in_dim
        );
        assert_eq!(
            y.len(),
            batch * self.out_dim,
            "Linear: y is {} floats, expected B={batch} x out={}",
            y.len(),
            self.out_dim
        );
        // Y (B x out) = X (B x in) * op(W) where W is stored out x in, so op = T.
        matmul::x_wt(self.par, p, self.w, batch, self.out_dim, self.in_dim, x, 0.0, y);
        if let Some(b) = self.b {
            vec::add_bias_rows(y, p.value(b));
        }
    }

    /// Forward for training: as [`Linear::infer`], and keeps `x` for backward.
    pub fn forward(&self, p: &Params, x: &[f32], batch: usize, y: &mut [f32], cache: &mut LinearCache, _mode: Mode) {
        self.infer(p, x, batch, y);
        reuse(&mut cache.x, x.len());
        cache.x.copy_from_slice(x);
        cache.batch = batch;
    }

    /// Accumulates `dW += dYᵀ X`, `db += Σ_n dY`, and `dx += dY W` (`dx (B, in)`; pass an empty `dx` to skip it,
    /// e.g. for a first layer whose input is data).
    pub fn backward(&self, p: &Params, g: &mut Grads, cache: &LinearCache, dy: &[f32], dx: &mut [f32]) {
        let (bsz, o, i) = (cache.batch, self.out_dim, self.in_dim);
        assert_eq!(dy.len(), bsz * o, "Linear backward: dy is {} floats, expected B={bsz} x out={o}", dy.len());
        assert!(
            dx.is_empty() || dx.len() == bsz * i,
            "Linear backward: dx is {} floats, expected 0 or B={bsz} x in={i}",
            dx.len()
        );
        // dW (out x in) += dYᵀ (out x B) X (B x in); deferred to one GEMM per rollout if `g` defers.
        g.add_outer(self.par, self.w, o, i, bsz, dy, &cache.x);
        if let Some(b) = self.b {
            vec::sum_rows_into(dy, g.get_mut(b));
        }
        if !dx.is_empty() {
            // dX (B x in) += dY (B x out) * W (out x in).
            matmul::dy_w(self.par, p, self.w, bsz, o, i, dy, 1.0, dx);
        }
    }

    /// The input gradient only, `dx += dY W`, for a frozen layer (no weight or bias gradient: the `dYᵀ X`
    /// product a frozen layer would throw away is skipped). `dx (B, in)`.
    pub fn backward_input(&self, p: &Params, cache: &LinearCache, dy: &[f32], dx: &mut [f32]) {
        let (bsz, o, i) = (cache.batch, self.out_dim, self.in_dim);
        assert_eq!(dy.len(), bsz * o, "Linear backward_input: dy is {} floats, expected B={bsz} x out={o}", dy.len());
        assert_eq!(dx.len(), bsz * i, "Linear backward_input: dx is {} floats, expected B={bsz} x in={i}", dx.len());
        matmul::dy_w(self.par, p, self.w, bsz, o, i, dy, 1.0, dx);
    }

    /// Packs W for both of its products until the weights next change (`Params::prepack_matrix`).
    pub fn prepack(&self, p: &mut Params) {
        p.prepack_matrix(self.w, self.out_dim, self.in_dim);
    }
}
