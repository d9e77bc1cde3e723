//! RSMT's ATN: attention of a frame's feature vector over the style tokens (METHOD §4.3).
//!
//! Shapes: style tokens `s (B, N, D)` (N = 111, D = 512 in RSMT), frame features `x (B, D)`; f, g, h, k are
//! `Linear(D -> D)` (with bias, PyTorch's default).
//!
//! Once per sequence ([`StyleAttention::prepare`]):
//!   `ŝ = norm_all(s)` (each sample normalised over all N*D entries), `G = g(ŝ)`, `H = h(s)`, both `(B, N, D)`.
//! Per frame ([`StyleAttention::frame_forward`]):
//!   `x̂ = norm(x)` (over the D features), `q = f(x̂)` `(B, D)`;
//!   `z[b,n] = G[b,n] · q[b] / sqrt(D)`, `a = softmax_n(z)` `(B, N)`;
//!   `c[b] = Σ_n a[b,n] H[b,n]` (= `H_bᵀ a_b`) `(B, D)`; `y = k(c) + x`.
//!
//! Backward of a frame ([`StyleAttention::frame_backward`]), with `g_y = dL/dy`:
//!   `dx += g_y` (residual); `dc` from k's backward;
//!   `da[b,n] = H[b,n] · dc[b]`, `dH[b,n] += a[b,n] dc[b]`;
//!   `dz = a ⊙ (da - <da, a>)` (softmax), then with `dz' = dz / sqrt(D)`:
//!   `dG[b,n] += dz'[b,n] q[b]`, `dq[b] = Σ_n dz'[b,n] G[b,n]`; `dx̂` from f's backward; `dx` += norm backward.
//! The frame backward does not touch `dG`, `dH` itself: it appends its factors `a_b`, `dc_b`, `dz'_b`, `q_b`
//! to the sequence cache, and after every frame of the sequence is done [`StyleAttention::seq_backward`] sums
//! them per sample with two GEMMs over the F frames, `dH_b = A_bᵀ DC_b` and `dG_b = DZ'_bᵀ Q_b`
//! (`(N, F) x (F, D)`), then sends them back once:
//!   `ds += h-backward(dH)`, `dŝ = g-backward(dG)`, `ds += norm_all-backward(dŝ)`.
//! (Accumulating `dG`, `dH` frame by frame read and wrote all `2 N D` of them per sample and frame, about as
//! much memory traffic as the rest of the attention's backward; the GEMMs read only `2 F (N + D)` per sample.)
//! This split is what makes the sampler cheap: g and h (2 * N * D² MACs) run once per sequence, and only f, k
//! and the N-token attention run every frame.

use crate::kernels::gemm::gemv::gemv;
use crate::kernels::gemm::sgemm;
use crate::kernels::{vec as kv, Par, Trans};
use crate::nn::linear::{Linear, LinearCache};
use crate::nn::norm::{row_norm_backward, row_norm_forward, RowNormCache};
use crate::nn::{reuse, Mode};
use crate::params::{Grads, Params};
use crate::rng::Rng;

#[derive(Clone, Debug)]
pub struct StyleAttention {
    /// Feature width D.
    pub d: usize,
    /// Query from the frame.
    pub f: Linear,
    /// Keys from the normalised tokens.
    pub g: Linear,
    /// Values from the raw tokens.
    pub h: Linear,
    /// Output projection.
    pub k: Linear,
}

/// The once-per-sequence part: G, H and their gradient accumulators. Starts empty, grows on `prepare`.
#[derive(Clone, Debug, Default)]
pub struct AttnSeqCache {
    pub batch: usize,
    /// Tokens N.
    pub n: usize,
    norm: RowNormCache,
    /// `(B, N, D)` norm_all(s).
    s_norm: Vec<f32>,
    g_cache: LinearCache,
    h_cache: LinearCache,
    /// `(B, N, D)` keys and values.
    pub keys: Vec<f32>,
    pub values: Vec<f32>,
    /// `(B, N, D)` dL/dG and dL/dH over the sequence (computed by `seq_backward`).
    dkeys: Vec<f32>,
    dvalues: Vec<f32>,
    /// Frames whose backward has run since `prepare`, and their factors, frame-major: `(F, B, N)` a and dz'
    /// (the scaled logit gradients), `(F, B, D)` dc and q.
    frames_done: usize,
    stack_a: Vec<f32>,
    stack_dz: Vec<f32>,
    stack_dc: Vec<f32>,
    stack_q: Vec<f32>,
    /// `(B, N, D)` scratch for dŝ.
    ds_norm: Vec<f32>,
}

/// One frame's part. A BPTT rollout keeps one of these per frame. Starts empty, grows on first use.
#[derive(Clone, Debug, Default)]
pub struct AttnFrameCache {
    pub batch: usize,
    norm: RowNormCache,
    /// `(B, D)` x̂, q, the context c.
    x_norm: Vec<f32>,
    q: Vec<f32>,
    ctx: Vec<f32>,
    /// `(B, N)` attention weights.
    pub attn: Vec<f32>,
    f_cache: LinearCache,
    k_cache: LinearCache,
    /// Backward scratch: `(B, D)` dc, dq, dx̂ and `(B, N)` da, dz.
    dctx: Vec<f32>,
    dq: Vec<f32>,
    dx_norm: Vec<f32>,
    dattn: Vec<f32>,
    dlogits: Vec<f32>,
}

impl StyleAttention {
    /// Registers `"{name}.f"`, `"{name}.g"`, `"{name}.h"`, `"{name}.k"` (each `Linear(D, D)` with bias).
    pub fn new(p: &mut Params, name: &str, d: usize, rng: &mut Rng) -> Self {
        StyleAttention {
            d,
            f: Linear::new(p, &format!("{name}.f"), d, d, rng),
            g: Linear::new(p, &format!("{name}.g"), d, d, rng),
            h: Linear::new(p, &format!("{name}.h"), d, d, rng),
            k: Linear::new(p, &format!("{name}.k"), d, d, rng),
        }
    }

    /// The same block with the four projections' GEMMs run under `par`.
    pub fn with_par(mut self, par: Par) -> Self {
        for l in [&mut self.f, &mut self.g, &mut self.h, &mut self.k] {
            l.par = par;
        }
        self
    }

    /// Once per sequence: `s (B, N, D)` -> keys G and values H in `seq`; zeroes the sequence's dG, dH.
    pub fn prepare(&self, p: &Params, s: &[f32], batch: usize, n: usize, seq: &mut AttnSeqCache, mode: Mode) {
        let d = self.d;
        assert_eq!(s.len(), batch * n * d, "attention prepare: s is not (B={batch}, N={n}, D={d})");
        (seq.batch, seq.n) = (batch, n);
        for v in [&mut seq.s_norm, &mut seq.keys, &mut seq.values, &mut seq.dkeys, &mut seq.dvalues, &mut seq.ds_norm] {
            reuse(v, batch * n * d);
        }
        seq.frames_done = 0;
        for v in [&mut seq.stack_a, &mut seq.stack_dz, &mut seq.stack_dc, &mut seq.stack_q] {
            v.clear();
        }
        row_norm_forward(s, n * d, &mut seq.s_norm, &mut seq.norm);
        self.g.forward(p, &seq.s_norm, batch * n, &mut seq.keys, &mut seq.g_cache, mode);
        self.h.forward(p, s, batch * n, &mut seq.values, &mut seq.h_cache, mode);
    }

    /// One frame: `x (B, D)` -> `y (B, D)`, attending over the prepared tokens.
    #[allow(clippy::too_many_arguments)]
    pub fn frame_forward(
        &self, p: &Params, seq: &AttnSeqCache, x: &[f32], batch: usize, y: &mut [f32], fc: &mut AttnFrameCache,
        mode: Mode,
    ) {
        let (d, n) = (self.d, seq.n);
        assert_eq!(
            batch, seq.batch,
            "attention frame_forward: batch {batch} but the sequence was prepared for {}",
            seq.batch
        );
        assert!(
            x.len() == batch * d && y.len() == batch * d,
            "attention frame_forward: x and y must be (B={batch}, D={d})"
        );
        fc.batch = batch;
        for v in [&mut fc.x_norm, &mut fc.q, &mut fc.ctx, &mut fc.dctx, &mut fc.dq, &mut fc.dx_norm] {
            reuse(v, batch * d);
        }
        for v in [&mut fc.attn, &mut fc.dattn, &mut fc.dlogits] {
            reuse(v, batch * n);
        }
        row_norm_forward(x, d, &mut fc.x_norm, &mut fc.norm);
        self.f.forward(p, &fc.x_norm, batch, &mut fc.q, &mut fc.f_cache, mode);
        // Per sample, the G_b q_b and H_bᵀ a_b products: matrix-vector products with a different matrix per
        // sample, memory-bound. The kernels' gemv forms stream the token rows four at a time (one pass over
        // q, or over the context row, per four tokens instead of per token).
        let scale = 1.0 / (d as f32).sqrt();
        let keys = &seq.keys[..batch * n * d];
        let values = &seq.values[..batch * n * d];
        for b in 0..batch {
            let (rows, q) = (&keys[b * n * d..(b + 1) * n * d], &fc.q[b * d..(b + 1) * d]);
            let a = &mut fc.attn[b * n..(b + 1) * n];
            gemv(Par::Seq, n, d, scale, rows, d, q, 0.0, a);
            kv::softmax_rows(a, n);
            let c = &mut fc.ctx[b * d..(b + 1) * d];
            // c (1, D) = a (1, N) H_b (N, D): the kernels' axpy form of an m = 1 product.
            sgemm(Par::Seq, Trans::N, Trans::N, 1, d, n, 1.0, a, n, &values[b * n * d..(b + 1) * n * d], d, 0.0, c, d);
        }
        self.k.forward(p, &fc.ctx, batch, y, &mut fc.k_cache, mode);
        kv::axpy(1.0, x, y);
    }

    /// One frame's backward: accumulates f's and k's gradients into `g` and `dx (B, D)`, and appends the
    /// frame's share of dG, dH to the sequence (summed and sent on by [`seq_backward`](Self::seq_backward)).
    /// Run frames in any order, each once.
    pub fn frame_backward(
        &self, p: &Params, g: &mut Grads, seq: &mut AttnSeqCache, fc: &mut AttnFrameCache, dy: &[f32], dx: &mut [f32],
    ) {
        let (d, n, batch) = (self.d, seq.n, fc.batch);
        assert!(
            dy.len() == batch * d && dx.len() == batch * d,
            "attention frame_backward: dy and dx must be (B={batch}, D={d})"
        );
        kv::axpy(1.0, dy, dx); // residual
        fc.dctx.fill(0.0);
        self.k.backward(p, g, &fc.k_cache, dy, &mut fc.dctx);
        let scale = 1.0 / (d as f32).sqrt();
        fc.dlogits.fill(0.0);
        fc.dq.fill(0.0);
        for b in 0..batch {
            let (rn, rd) = (b * n..(b + 1) * n, b * d..(b + 1) * d);
            let dc = &fc.dctx[rd.clone()];
            // da = H_b dc  (dH_j += a_j dc is summed over the frames in seq_backward)
            gemv(Par::Seq, n, d, 1.0, &seq.values[b * n * d..(b + 1) * n * d], d, dc, 0.0, &mut fc.dattn[rn.clone()]);
            kv::softmax_rows_bwd(&fc.attn[rn.clone()], &fc.dattn[rn.clone()], &mut fc.dlogits[rn.clone()], n);
            // dz' = dz / sqrt(D), kept in dlogits;  dq += Σ_j dz'_j G_j  (dG_j += dz'_j q: in seq_backward)
            fc.dlogits[rn.clone()].iter_mut().for_each(|z| *z *= scale);
            let (dq, dz) = (&mut fc.dq[rd], &fc.dlogits[rn]);
            sgemm(
                Par::Seq,
                Trans::N,
                Trans::N,
                1,
                d,
                n,
                1.0,
                dz,
                n,
                &seq.keys[b * n * d..(b + 1) * n * d],
                d,
                1.0,
                dq,
                d,
            );
        }
        seq.stack_a.extend_from_slice(&fc.attn);
        seq.stack_dz.extend_from_slice(&fc.dlogits);
        seq.stack_dc.extend_from_slice(&fc.dctx);
        seq.stack_q.extend_from_slice(&fc.q);
        seq.frames_done += 1;
        fc.dx_norm.fill(0.0);
        self.f.backward(p, g, &fc.f_cache, &fc.dq, &mut fc.dx_norm);
        row_norm_backward(&fc.norm, &fc.dx_norm, dx);
    }

    /// After every frame's backward: accumulates g's and h's gradients and `ds (B, N, D)`.
    pub fn seq_backward(&self, p: &Params, g: &mut Grads, seq: &mut AttnSeqCache, ds: &mut [f32]) {
        assert_eq!(
            ds.len(),
            seq.batch * seq.n * self.d,
            "attention seq_backward: ds is not (B={}, N={}, D={})",
            seq.batch,
            seq.n,
            self.d
        );
        let (b, n, d, f) = (seq.batch, seq.n, self.d, seq.frames_done);
        // Per sample: dH_b (N, D) = A_bᵀ DC_b and dG_b = DZ'_bᵀ Q_b over the F frames; sample b's rows of
        // the frame-major stacks are B rows apart (lda = B * N, ldb = B * D). With no frame run, both are 0.
        for bi in 0..b {
            let (rows, out) = (bi * n..(bi + 1) * n, bi * n * d..(bi + 1) * n * d);
            for (fa, fb, dst) in [
                (&seq.stack_a, &seq.stack_dc, &mut seq.dvalues[out.clone()]),
                (&seq.stack_dz, &seq.stack_q, &mut seq.dkeys[out.clone()]),
            ] {
                sgemm(
                    Par::Seq,
                    Trans::T,
                    Trans::N,
                    n,
                    d,
                    f,
                    1.0,
                    &fa[rows.start.min(fa.len())..],
                    b * n,
                    &fb[(bi * d).min(fb.len())..],
                    b * d,
                    0.0,
                    dst,
                    d,
                );
            }
        }
        self.h.backward(p, g, &seq.h_cache, &seq.dvalues, ds);
        seq.ds_norm.fill(0.0);
        self.g.backward(p, g, &seq.g_cache, &seq.dkeys, &mut seq.ds_norm);
        row_norm_backward(&seq.norm, &seq.ds_norm, ds);
    }
}
