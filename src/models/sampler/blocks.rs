//! The sampler's building blocks: the PLU encoder MLP, and the style block (AdaIN from the mean style token,
//! then ELU, attention over the style tokens, ELU).
//!
//! **Encoder** (RSMT `StateEncoder`): `y = PLU(W2 PLU(W1 x + b1) + b2)`. Backward runs the chain in reverse;
//! each piece is an `nn` layer with its own derivation.
//!
//! **Style block**, once per sequence: `s̄ = mean_n tokens[n]` `(B, D)`, `(γ, β) = W_b ELU(W_a s̄ + a) + b`
//! (rows `[γ | β]`, the FiLM layout of `nn::norm::adain_forward`), attention keys/values from the tokens (`nn::attention::prepare`). RSMT's dropout
//! 0.1 in this MLP is left out (a fixed network per style clip; it would make the step API and the training
//! rollout differ). Per frame: `y = ELU(ATN(ELU(AdaIN(x; γ, β))))`.
//! Backward per frame accumulates `dγ, dβ` and the attention's `dG, dH` in the sequence cache; once the
//! whole rollout is done, [`StyleBlock::seq_backward`] sends them to the tokens: through the MLP to `ds̄`,
//! which reaches every token as `ds̄ / N`, plus the attention's token gradient.

use crate::kernels::vec as kv;
use crate::nn::activation::{Act, ActCache, Plu, PluCache};
use crate::nn::attention::{AttnFrameCache, AttnSeqCache, StyleAttention};
use crate::nn::linear::{Linear, LinearCache};
use crate::nn::norm::{adain_backward, adain_forward, AdaInCache};
use crate::nn::{reuse, Mode};
use crate::params::{Grads, Params};
use crate::rng::Rng;
use phasewise_kernels::Par;

/// Linear -> PLU -> Linear -> PLU.
#[derive(Clone, Debug)]
pub struct Encoder {
    pub l1: Linear,
    pub a1: Plu,
    pub l2: Linear,
    pub a2: Plu,
}

#[derive(Clone, Debug, Default)]
pub struct EncoderCache {
    c1: LinearCache,
    p1: PluCache,
    c2: LinearCache,
    p2: PluCache,
    u1: Vec<f32>,
    v1: Vec<f32>,
    u2: Vec<f32>,
    du: Vec<f32>,
    dv: Vec<f32>,
}

impl Encoder {
    pub fn new(p: &mut Params, name: &str, d_in: usize, hidden: usize, d_out: usize, rng: &mut Rng) -> Self {
        Encoder {
            l1: Linear::new(p, &format!("{name}.l1"), d_in, hidden, rng),
            a1: Plu::new(p, &format!("{name}.plu1"), rng),
            l2: Linear::new(p, &format!("{name}.l2"), hidden, d_out, rng),
            a2: Plu::new(p, &format!("{name}.plu2"), rng),
        }
    }

    pub fn set_par(&mut self, par: Par) {
        self.l1.par = par;
        self.l2.par = par;
    }

    /// Packs the weights for their products until they next change (`Params::prepack_matrix`).
    pub fn prepack(&self, p: &mut Params) {
        self.l1.prepack(p);
        self.l2.prepack(p);
    }

    pub fn out_dim(&self) -> usize {
        self.l2.out_dim
    }

    /// `x (B, in)` -> `y (B, out)`.
    pub fn forward(&self, p: &Params, x: &[f32], batch: usize, y: &mut [f32], c: &mut EncoderCache) {
        reuse(&mut c.u1, batch * self.l1.out_dim);
        reuse(&mut c.v1, batch * self.l1.out_dim);
        reuse(&mut c.u2, batch * self.l2.out_dim);
        self.l1.forward(p, x, batch, &mut c.u1, &mut c.c1, Mode::Train);
        self.a1.forward(p, &c.u1, &mut c.v1, &mut c.p1, Mode::Train);
        self.l2.forward(p, &c.v1, batch, &mut c.u2, &mut c.c2, Mode::Train);
        self.a2.forward(p, &c.u2, y, &mut c.p2, Mode::Train);
    }

    /// Accumulates; `dx (B, in)` may be empty.
    pub fn backward(&self, p: &Params, g: &mut Grads, c: &mut EncoderCache, dy: &[f32], dx: &mut [f32]) {
        reuse(&mut c.du, c.u2.len());
        c.du.fill(0.0);
        self.a2.backward(p, g, &c.p2, dy, &mut c.du);
        reuse(&mut c.dv, c.v1.len());
        c.dv.fill(0.0);
        self.l2.backward(p, g, &c.c2, &c.du, &mut c.dv);
        reuse(&mut c.du, c.u1.len());
        c.du.fill(0.0);
        self.a1.backward(p, g, &c.p1, &c.dv, &mut c.du);
        self.l1.backward(p, g, &c.c1, &c.du, dx);
    }
}

/// AdaIN (γ, β from the mean style token) -> ELU -> attention over the style tokens -> ELU, width D.
#[derive(Clone, Debug)]
pub struct StyleBlock {
    pub d: usize,
    pub mlp_a: Linear,
    pub mlp_b: Linear,
    pub atn: StyleAttention,
}

/// Once-per-sequence part and its gradient accumulators.
#[derive(Clone, Debug, Default)]
pub struct StyleSeqCache {
    batch: usize,
    tokens: usize,
    ca: LinearCache,
    act: ActCache,
    cb: LinearCache,
    hidden: Vec<f32>,
    hidden_act: Vec<f32>,
    /// `(B, 2D)` rows [γ | β] (the MLP's output, `nn::norm`'s FiLM layout) and their gradient over the frames.
    pub film: Vec<f32>,
    dfilm: Vec<f32>,
    pub atn: AttnSeqCache,
}

/// One frame's part.
#[derive(Clone, Debug, Default)]
pub struct StyleFrameCache {
    adain: AdaInCache,
    e1: ActCache,
    atn: AttnFrameCache,
    e2: ActCache,
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
    d1: Vec<f32>,
    d2: Vec<f32>,
}

impl StyleBlock {
    pub fn new(p: &mut Params, name: &str, d: usize, rng: &mut Rng) -> Self {
        StyleBlock {
            d,
            mlp_a: Linear::new(p, &format!("{name}.adain1"), d, d, rng),
            mlp_b: Linear::new(p, &format!("{name}.adain2"), d, 2 * d, rng),
            atn: StyleAttention::new(p, &format!("{name}.atn"), d, rng),
        }
    }

    pub fn set_par(&mut self, par: Par) {
        self.mlp_a.par = par;
        self.mlp_b.par = par;
        for l in [&mut self.atn.f, &mut self.atn.g, &mut self.atn.h, &mut self.atn.k] {
            l.par = par;
        }
    }

    /// Packs the weights for their products until they next change. g and h run once per sequence on
    /// B * N rows, where packing on the call costs little; f and k run every frame.
    pub fn prepack(&self, p: &mut Params) {
        for l in [&self.mlp_a, &self.mlp_b, &self.atn.f, &self.atn.k] {
            l.prepack(p);
        }
    }

    /// `tokens (B, N, D)`, `mean (B, D)` their average over N.
    pub fn prepare(&self, p: &Params, tokens: &[f32], mean: &[f32], batch: usize, n: usize, c: &mut StyleSeqCache) {
        let d = self.d;
        (c.batch, c.tokens) = (batch, n);
        for v in [&mut c.hidden, &mut c.hidden_act] {
            reuse(v, batch * d);
        }
        reuse(&mut c.film, batch * 2 * d);
        reuse(&mut c.dfilm, batch * 2 * d);
        self.mlp_a.forward(p, mean, batch, &mut c.hidden, &mut c.ca, Mode::Train);
        Act::Elu.forward_cached(&c.hidden, &mut c.hidden_act, &mut c.act);
        self.mlp_b.forward(p, &c.hidden_act, batch, &mut c.film, &mut c.cb, Mode::Train);
        c.dfilm.fill(0.0);
        self.atn.prepare(p, tokens, batch, n, &mut c.atn, Mode::Train);
    }

    /// `x (B, D)` -> `y (B, D)`.
    pub fn frame_forward(
        &self, p: &Params, s: &StyleSeqCache, x: &[f32], batch: usize, y: &mut [f32], c: &mut StyleFrameCache,
    ) {
        let n = batch * self.d;
        for v in [&mut c.a, &mut c.b, &mut c.c, &mut c.d1, &mut c.d2] {
            reuse(v, n);
        }
        adain_forward(x, &s.film, self.d, &mut c.a, &mut c.adain);
        Act::Elu.forward_cached(&c.a, &mut c.b, &mut c.e1);
        self.atn.frame_forward(p, &s.atn, &c.b, batch, &mut c.c, &mut c.atn, Mode::Train);
        Act::Elu.forward_cached(&c.c, y, &mut c.e2);
    }

    /// Accumulates `dx (B, D)` and the sequence's accumulators.
    pub fn frame_backward(
        &self, p: &Params, g: &mut Grads, s: &mut StyleSeqCache, c: &mut StyleFrameCache, dy: &[f32], dx: &mut [f32],
    ) {
        c.d1.fill(0.0);
        Act::Elu.backward_cached(&c.e2, dy, &mut c.d1);
        c.d2.fill(0.0);
        self.atn.frame_backward(p, g, &mut s.atn, &mut c.atn, &c.d1, &mut c.d2);
        c.d1.fill(0.0);
        Act::Elu.backward_cached(&c.e1, &c.d2, &mut c.d1);
        adain_backward(&mut c.adain, &s.film, &c.d1, dx, &mut s.dfilm);
    }

    /// After every frame: accumulates the MLP's and attention's parameter gradients and `d_tokens (B, N, D)`.
    pub fn seq_backward(&self, p: &Params, g: &mut Grads, s: &mut StyleSeqCache, d_tokens: &mut [f32]) {
        let (b, d, n) = (s.batch, self.d, s.tokens);
        self.atn.seq_backward(p, g, &mut s.atn, d_tokens);
        let mut dh = vec![0.0f32; b * d];
        self.mlp_b.backward(p, g, &s.cb, &s.dfilm, &mut dh);
        let mut dpre = vec![0.0f32; b * d];
        Act::Elu.backward_cached(&s.act, &dh, &mut dpre);
        let mut dmean = vec![0.0f32; b * d];
        self.mlp_a.backward(p, g, &s.ca, &dpre, &mut dmean);
        let inv_n = 1.0 / n as f32;
        for r in 0..b {
            for t in 0..n {
                kv::axpy(inv_n, &dmean[r * d..(r + 1) * d], &mut d_tokens[(r * n + t) * d..(r * n + t + 1) * d]);
            }
        }
    }
}
