//! The blended-expert linear layer (MANN / DeepPhase / RSMT mixture of experts, METHOD §6).
//!
//! Shapes: `x (B, In)`, gating coefficients `ω (B, K)`, expert weights stacked `W (K*Out, In)` (rows
//! `k*Out .. (k+1)*Out` are expert k's `W_k (Out, In)`), biases `b (K*Out)`, `y (B, Out)`.
//!
//! Forward, **output-blended** (training path; a batch is one GEMM):
//!   `U = x Wᵀ + 1 bᵀ`  (B, K*Out), i.e. `u_k = W_k x + b_k` for every expert;
//!   `y = Σ_k ω_k u_k`.
//! Backward (g = dL/dy):
//!   `S[b, k*Out + o] = ω[b,k] g[b,o]`  (B, K*Out), the per-expert scaled gradient;
//!   `dW += Sᵀ x` (one GEMM), `db += Σ_b S`, `dx += S W` (one GEMM; equals `Σ_k ω_k W_kᵀ g`),
//!   `dω[b,k] += g[b] · u_k[b]`.
//!
//! **Weight-blended** inference for batch 1 ([`ExpertLinear::infer_blended`]): `W(ω) = Σ ω_k W_k`,
//! `b(ω) = Σ ω_k b_k`, `y = W(ω) x + b(ω)`. For one linear layer this is the same function (the sum moves
//! through the product); it reads each expert weight once and does one matvec, which wins at batch 1.

use crate::kernels::gemm::sgemm;
use crate::kernels::{vec as kv, Par, Trans};
use crate::nn::{matmul, reuse, Mode};
use crate::params::{Grads, Init, ParamId, Params};
use crate::rng::Rng;

#[derive(Clone, Debug)]
pub struct ExpertLinear {
    /// Experts K.
    pub experts: usize,
    pub input: usize,
    pub output: usize,
    /// `(K*Out, In)` stacked expert weights.
    pub w: ParamId,
    /// `(K*Out)` stacked expert biases.
    pub b: ParamId,
    /// Threads for the GEMMs (default `Par::Seq`).
    pub par: Par,
}

/// Starts empty (`Default`), grows on the first forward of a batch size, then is reused.
#[derive(Clone, Debug, Default)]
pub struct ExpertLinearCache {
    pub batch: usize,
    /// `(B, In)`
    x: Vec<f32>,
    /// `(B, K)`
    omega: Vec<f32>,
    /// `(B, K*Out)` every expert's output u_k.
    u: Vec<f32>,
    /// `(B, K*Out)` scratch for the scaled gradient S.
    scaled: Vec<f32>,
}

/// Scratch of the weight-blended path: `W(ω) (Out, In)` and `b(ω) (Out)`. Starts empty.
#[derive(Clone, Debug, Default)]
pub struct BlendScratch {
    w: Vec<f32>,
    b: Vec<f32>,
}

impl ExpertLinear {
    /// Registers `"{name}.w"` `(K, Out, In)` and `"{name}.b"` `(K, Out)`; each expert gets PyTorch's
    /// Linear init, U(±1/sqrt(In)) for weights and biases.
    pub fn new(p: &mut Params, name: &str, experts: usize, input: usize, output: usize, rng: &mut Rng) -> Self {
        assert!(experts >= 1 && input >= 1 && output >= 1, "expert_linear {name}: empty dims");
        let w = p.add(&format!("{name}.w"), &[experts, output, input], Init::KaimingUniform { fan_in: input }, rng);
        let b = p.add(&format!("{name}.b"), &[experts, output], Init::Uniform(1.0 / (input as f32).sqrt()), rng);
        ExpertLinear { experts, input, output, w, b, par: Par::Seq }
    }

    /// The same layer with its GEMMs run under `par`.
    pub fn with_par(mut self, par: Par) -> Self {
        self.par = par;
        self
    }

    /// Output-blended forward: `x (B, In)`, `omega (B, K)` -> `y (B, Out)`. The mode does not matter here.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self, p: &Params, x: &[f32], omega: &[f32], batch: usize, y: &mut [f32], cache: &mut ExpertLinearCache,
        _mode: Mode,
    ) {
        let (bsz, kx, o) = (batch, self.experts, self.output);
        let ko = kx * o;
        cache.batch = bsz;
        reuse(&mut cache.x, bsz * self.input);
        reuse(&mut cache.omega, bsz * kx);
        reuse(&mut cache.u, bsz * ko);
        reuse(&mut cache.scaled, bsz * ko);
        assert_eq!(x.len(), bsz * self.input, "expert_linear forward: x is not (B={bsz}, In={})", self.input);
        assert_eq!(omega.len(), bsz * kx, "expert_linear forward: omega is not (B={bsz}, K={kx})");
        assert_eq!(y.len(), bsz * o, "expert_linear forward: y is not (B={bsz}, Out={o})");
        cache.x.copy_from_slice(x);
        cache.omega.copy_from_slice(omega);
        // U (B, K*Out) = x (B, In) · Wᵀ (In, K*Out), then + b on every row.
        matmul::x_wt(self.par, p, self.w, bsz, ko, self.input, x, 0.0, &mut cache.u);
        kv::add_bias_rows(&mut cache.u, p.value(self.b));
        y.fill(0.0);
        for s in 0..bsz {
            let ys = &mut y[s * o..(s + 1) * o];
            for k in 0..kx {
                kv::axpy(omega[s * kx + k], &cache.u[s * ko + k * o..s * ko + (k + 1) * o], ys);
            }
        }
    }

    /// Accumulates dW, db into `g`, `dx (B, In)` and `domega (B, K)`. Pass an empty `dx` to skip the input
    /// gradient. Takes the cache `&mut` for the scaled-gradient scratch.
    pub fn backward(
        &self, p: &Params, g: &mut Grads, cache: &mut ExpertLinearCache, dy: &[f32], dx: &mut [f32], domega: &mut [f32],
    ) {
        self.backward_impl(p, Some(g), cache, dy, dx, domega)
    }

    /// The input and gate gradients only (`dx`, `dω`), for a frozen layer: the `Sᵀ x` weight-gradient
    /// product and the bias sums a frozen layer would throw away are skipped.
    pub fn backward_input(
        &self, p: &Params, cache: &mut ExpertLinearCache, dy: &[f32], dx: &mut [f32], domega: &mut [f32],
    ) {
        self.backward_impl(p, None, cache, dy, dx, domega)
    }

    fn backward_impl(
        &self, p: &Params, g: Option<&mut Grads>, cache: &mut ExpertLinearCache, dy: &[f32], dx: &mut [f32],
        domega: &mut [f32],
    ) {
        let (bsz, kx, o) = (cache.batch, self.experts, self.output);
        let ko = kx * o;
        assert_eq!(dy.len(), bsz * o, "expert_linear backward: dy shape");
        assert!(
            dx.is_empty() || dx.len() == bsz * self.input,
            "expert_linear backward: dx is not (B={bsz}, In={}) or empty",
            self.input
        );
        assert_eq!(domega.len(), bsz * kx, "expert_linear backward: domega shape");
        for s in 0..bsz {
            let gs = &dy[s * o..(s + 1) * o];
            for k in 0..kx {
                let w = cache.omega[s * kx + k];
                let uk = &cache.u[s * ko + k * o..s * ko + (k + 1) * o];
                domega[s * kx + k] += kv::dot(gs, uk);
                let sk = &mut cache.scaled[s * ko + k * o..s * ko + (k + 1) * o];
                for (d, &gv) in sk.iter_mut().zip(gs) {
                    *d = w * gv;
                }
            }
        }
        if let Some(g) = g {
            // dW (K*Out, In) += Sᵀ (K*Out, B) · x (B, In): now, or stacked with the other frames' when the
            // caller defers the weight-gradient products (one deep GEMM per rollout instead of one of depth B
            // per frame, which reads and writes all of dW each time).
            g.add_outer(self.par, self.w, ko, self.input, bsz, &cache.scaled, &cache.x);
            kv::sum_rows_into(&cache.scaled, g.get_mut(self.b));
        }
        if dx.is_empty() {
            return;
        }
        // dx (B, In) += S (B, K*Out) · W (K*Out, In)
        matmul::dy_w(self.par, p, self.w, bsz, ko, self.input, &cache.scaled, 1.0, dx);
    }

    /// Packs the stacked expert weights `(K*Out, In)` for both products until they next change.
    pub fn prepack(&self, p: &mut Params) {
        p.prepack_matrix(self.w, self.experts * self.output, self.input);
    }

    /// Weight-blended batch-1 inference: `x (In)`, `omega (K)` -> `y (Out)`. No cache, no backward.
    pub fn infer_blended(&self, p: &Params, x: &[f32], omega: &[f32], y: &mut [f32], scratch: &mut BlendScratch) {
        let (kx, o, i) = (self.experts, self.output, self.input);
        assert!(
            x.len() == i && omega.len() == kx && y.len() == o,
            "expert_linear infer_blended: shapes (In={i}, K={kx}, Out={o})"
        );
        let (w, b) = (p.value(self.w), p.value(self.b));
        reuse(&mut scratch.w, o * i);
        reuse(&mut scratch.b, o);
        scratch.w.fill(0.0);
        scratch.b.fill(0.0);
        for k in 0..kx {
            kv::axpy(omega[k], &w[k * o * i..(k + 1) * o * i], &mut scratch.w);
            kv::axpy(omega[k], &b[k * o..(k + 1) * o], &mut scratch.b);
        }
        y.copy_from_slice(&scratch.b);
        // y (Out, 1) += W(ω) (Out, In) · x (In, 1)
        sgemm(self.par, Trans::N, Trans::N, o, 1, i, 1.0, &scratch.w, i, x, 1, 1.0, y, 1);
    }
}
