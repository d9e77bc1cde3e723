//! Style encoder (paper §3.5, METHOD §4.4): a 1-D CNN over a 120-frame style clip giving the style tokens X_K.
//!
//! Input `x (B, C_in, T)` with T = 119 (the clip's frames 1..119; RSMT drops the first frame). Two inputs behind
//! [`StyleInput`]:
//! * `Phase` (the ICCV paper): the body-part phase vectors, C_in = 2Σm channels;
//! * `Motion` (RSMT, the paper's Table 3 ablation, METHOD §3.7): motion features, C_in = 264 for RSMT's skeleton
//!   (22 joints x (3 + 3 + 6)); the caller normalises them.
//!
//! Layers (all 'valid', stride 1): conv k1 C_in -> W, ReLU; conv k3 W -> W, ReLU; conv k3 W -> W, ReLU;
//! conv k5 W -> W, ReLU. T shrinks by 0 + 2 + 2 + 4 = 8, so 119 frames give N = 111 tokens.
//!
//! The conv stack produces `(B, W, N)` (channels first, as conv1d works); attention wants tokens as rows,
//! `(B, N, W)`, so the output is transposed. Backward transposes the token gradient back and runs the convs'
//! backward in reverse; each ReLU's backward is `dx += dy [x > 0]` (see `nn::activation`).
//!
//! Slots are named `"{name}.conv{1..4}.{w,b}"`; the sampler names the encoder `"style_encoder"`, which is the
//! prefix flagged for weight decay (the paper: 1e-4 on the style encoder only).

use crate::nn::activation::{Act, ActCache};
use crate::nn::conv1d::{Conv1d, Conv1dCache, Padding};
use crate::nn::{reuse, Mode};
use crate::params::{Grads, Params};
use crate::rng::Rng;
use phasewise_kernels::Par;

/// What the style CNN reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum StyleInput {
    /// Body-part phase vectors (2Σm channels), the ICCV method.
    Phase,
    /// Normalised motion features (RSMT's 264 channels), the ablation.
    Motion,
}

/// Kernel lengths of the four convolutions.
pub const STYLE_KERNELS: [usize; 4] = [1, 3, 3, 5];

/// Frames lost by the valid convolutions: `Σ (k - 1)`.
pub const STYLE_FRAMES_LOST: usize = 8;

#[derive(Clone, Debug)]
pub struct StyleEncoder {
    pub input: StyleInput,
    pub c_in: usize,
    pub width: usize,
    pub convs: [Conv1d; 4],
}

/// Caches of one forward. Starts empty, grows on first use.
#[derive(Clone, Debug, Default)]
pub struct StyleCache {
    pub batch: usize,
    pub t_in: usize,
    conv: [Conv1dCache; 4],
    act: [ActCache; 4],
    /// `(B, W, T_k)` conv outputs after ReLU (layer inputs of the next conv).
    outs: [Vec<f32>; 4],
    /// Backward scratch: `(B, W, T_k)` gradients.
    d_act: Vec<f32>,
    d_pre: Vec<f32>,
    /// Forward scratch: `(B, W, T_k)` a conv's output before the ReLU (reused across calls).
    pre: Vec<f32>,
}

impl StyleEncoder {
    pub fn new(p: &mut Params, name: &str, input: StyleInput, c_in: usize, width: usize, rng: &mut Rng) -> Self {
        let mk = |p: &mut Params, i: usize, ci: usize, rng: &mut Rng| {
            Conv1d::new(p, &format!("{name}.conv{}", i + 1), ci, width, STYLE_KERNELS[i], Padding::Valid, rng)
        };
        let convs = [mk(p, 0, c_in, rng), mk(p, 1, width, rng), mk(p, 2, width, rng), mk(p, 3, width, rng)];
        StyleEncoder { input, c_in, width, convs }
    }

    pub fn with_par(mut self, par: Par) -> Self {
        for c in self.convs.iter_mut() {
            c.par = par;
        }
        self
    }

    /// Tokens from `t_in` input frames.
    pub fn tokens(&self, t_in: usize) -> usize {
        assert!(t_in > STYLE_FRAMES_LOST, "style encoder: needs more than {STYLE_FRAMES_LOST} frames, got {t_in}");
        t_in - STYLE_FRAMES_LOST
    }

    /// `x (B, C_in, T)` -> `tokens (B, N, W)`, N = T - 8.
    pub fn forward(
        &self, p: &Params, x: &[f32], batch: usize, t_in: usize, tokens: &mut [f32], cache: &mut StyleCache, mode: Mode,
    ) {
        let (w, n) = (self.width, self.tokens(t_in));
        assert_eq!(x.len(), batch * self.c_in * t_in, "style encoder: x is not (B={batch}, C={}, T={t_in})", self.c_in);
        assert_eq!(tokens.len(), batch * n * w, "style encoder: tokens is not (B={batch}, N={n}, W={w})");
        (cache.batch, cache.t_in) = (batch, t_in);
        let mut t = t_in;
        let mut pre = std::mem::take(&mut cache.pre);
        for i in 0..4 {
            let t_out = self.convs[i].t_out(t);
            reuse(&mut pre, batch * w * t_out);
            let mut out = std::mem::take(&mut cache.outs[i]);
            reuse(&mut out, batch * w * t_out);
            {
                let input: &[f32] = if i == 0 { x } else { &cache.outs[i - 1] };
                self.convs[i].forward(p, input, batch, t, &mut pre, &mut cache.conv[i], mode);
            }
            Act::Relu.forward_cached(&pre, &mut out, &mut cache.act[i]);
            cache.outs[i] = out;
            t = t_out;
        }
        transpose_bct_btc(&cache.outs[3], batch, w, n, tokens);
        cache.pre = pre;
    }

    /// Accumulates the conv gradients from `d_tokens (B, N, W)`; `dx (B, C_in, T)` may be empty (data input).
    pub fn backward(&self, p: &Params, g: &mut Grads, cache: &mut StyleCache, d_tokens: &[f32], dx: &mut [f32]) {
        let (b, w) = (cache.batch, self.width);
        let n = self.tokens(cache.t_in);
        assert_eq!(d_tokens.len(), b * n * w, "style encoder backward: d_tokens is not (B={b}, N={n}, W={w})");
        reuse(&mut cache.d_act, b * w * n);
        transpose_bct_btc(d_tokens, b, n, w, &mut cache.d_act);
        for i in (0..4).rev() {
            let len = cache.outs[i].len();
            reuse(&mut cache.d_pre, len);
            cache.d_pre.fill(0.0);
            Act::Relu.backward_cached(&cache.act[i], &cache.d_act, &mut cache.d_pre);
            let d_pre = std::mem::take(&mut cache.d_pre);
            if i == 0 {
                self.convs[0].backward(p, g, &mut cache.conv[0], &d_pre, dx);
            } else {
                let mut d_in = std::mem::take(&mut cache.d_act);
                reuse(&mut d_in, cache.outs[i - 1].len());
                d_in.fill(0.0);
                self.convs[i].backward(p, g, &mut cache.conv[i], &d_pre, &mut d_in);
                cache.d_act = d_in;
            }
            cache.d_pre = d_pre;
        }
    }
}

/// `x (B, R, C)` -> `y (B, C, R)` per sample.
fn transpose_bct_btc(x: &[f32], batch: usize, r: usize, c: usize, y: &mut [f32]) {
    for s in 0..batch {
        let (xs, ys) = (&x[s * r * c..(s + 1) * r * c], &mut y[s * r * c..(s + 1) * r * c]);
        for i in 0..r {
            for j in 0..c {
                ys[j * r + i] = xs[i * c + j];
            }
        }
    }
}
