//! Style encoder (paper §3.5, METHOD §4.4): a 1-D CNN over a 120-frame style clip giving the style tokens X_K.
//!
//! Input `x (B, C_in, T)` with T = 119 (the clip's frames 1..119; RSMT drops the first frame). Two inputs behind
//! [`StyleInput`]:
//! * `Phase` (the ICCV paper): the body-part phase vectors, C_in = 2Σm channels;
//! * `Motion` (RSMT, the paper's Table 3 ablation, METHOD §3.7): motion features, C_in = 12 (J - 1), 264 for
//!   RSMT's skeleton (22 joints x (3 + 3 + 6)); [`motion_features`] computes them and [`MotionStyleNorm`]
//!   z-scores them.
//!
//! # The motion input (RSMT's `BatchProcessDatav2` + `transform_batch_to_filmEncoder`)
//! For each frame f = 1..T-1 of the clip (frame 0 only feeds the first velocity) and each feature joint but
//! the root, in frame f's OWN facing R_f (the data module's per-frame facing, `data::features::frame_facings`):
//!   pos  (3)  R_f (p_j(f) - (h_x(f), 0, h_z(f)))   (hip XZ removed, heights kept)
//!   vel  (3)  R_{f-1} (p_j(f) - p_j(f-1))          (the world displacement in the previous frame's facing)
//!   rot  (6)  6D of R_f q_j(f)                       (global rotation, faced)
//! laid out channel-major `(C, T-1)`, channel `c (J-1) + k` for component c of the 12 (pos xyz, vel xyz, 6D) and
//! the k-th non-root joint, as RSMT flattens `(N, 12, J-1, T-1)`. RSMT's facing is `(p_R - p_L) x up`, ours
//! `up x (p_R - p_L)` (docs/DATA.md): a constant 180 degree yaw the first (k1) convolution absorbs.
//! Normalisation as RSMT's: a mean per channel and ONE standard deviation per group (pos, vel, rot), fitted on
//! the training style clips; the fitted values travel in the checkpoint's config JSON (`style_norm`).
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

use crate::data::features::{frame_facings, rot6d, Rig, SeqFrames};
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

/// Values per non-root joint and frame of the motion input: pos (3), vel (3), 6D rotation (6).
pub const MOTION_PER_JOINT: usize = 12;

/// Channels of the motion input for a skeleton of `joints` feature joints (the root is left out).
pub fn motion_channels(joints: usize) -> usize {
    MOTION_PER_JOINT * joints.saturating_sub(1)
}

/// The raw (unnormalised) motion input of frames `start+1 .. start+len` of `seq`: `(C, len-1)` channel-major
/// with C = [`motion_channels`] (layout in the module docs). `facings`: [`frame_facings`] of `seq`.
pub fn motion_features_with(
    seq: &SeqFrames, rig: &Rig, facings: &[nalgebra::UnitQuaternion<f64>], start: usize, len: usize,
) -> Vec<f32> {
    assert!(len >= 2 && start + len <= seq.frames, "motion_features: clip {start}+{len} outside {} frames", seq.frames);
    assert_eq!(facings.len(), seq.frames, "motion_features: one facing per frame");
    let joints: Vec<usize> = (0..seq.joints).filter(|&j| j != rig.root).collect();
    let (k_n, t_n) = (joints.len(), len - 1);
    let mut out = vec![0.0f32; MOTION_PER_JOINT * k_n * t_n];
    for i in 0..t_n {
        let f = start + 1 + i;
        let (r, r_prev) = (facings[f], facings[f - 1]);
        let h = seq.pos(f, rig.root);
        let hip_xz = nalgebra::Vector3::new(h.x, 0.0, h.z);
        for (k, &j) in joints.iter().enumerate() {
            let p = r * (seq.pos(f, j) - hip_xz);
            let v = r_prev * (seq.pos(f, j) - seq.pos(f - 1, j));
            let q = rot6d(&(r * seq.rot(f, j)));
            let vals = [p.x, p.y, p.z, v.x, v.y, v.z, q[0], q[1], q[2], q[3], q[4], q[5]];
            for (c, x) in vals.iter().enumerate() {
                out[(c * k_n + k) * t_n + i] = *x as f32;
            }
        }
    }
    out
}

/// [`motion_features_with`] of a whole clip: frames 1..T of `seq` (T - 1 output frames). This is what the
/// evaluation feeds for a 120-frame style clip (`eval::pose::Body::to_frames` of its poses).
pub fn motion_features(seq: &SeqFrames, rig: &Rig) -> Vec<f32> {
    motion_features_with(seq, rig, &frame_facings(seq, rig), 0, seq.frames)
}

/// RSMT's style-input z-score: `(x - mean[c]) / std[group of c]`, groups pos / vel / rot.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MotionStyleNorm {
    /// Per channel (C).
    pub mean: Vec<f32>,
    /// Per group: positions, velocities, rotations.
    pub std: [f32; 3],
}

impl MotionStyleNorm {
    /// The group (0 pos, 1 vel, 2 rot) of channel `c` of a C-channel input.
    fn group(c: usize, channels: usize) -> usize {
        let per = channels / MOTION_PER_JOINT;
        match c / per {
            0..=2 => 0,
            3..=5 => 1,
            _ => 2,
        }
    }

    /// Fitted on clips of `(C, T_i)` inputs. A group with no spread gets std 1 (nothing to divide by).
    pub fn fit(clips: &[Vec<f32>], channels: usize) -> MotionStyleNorm {
        assert!(channels > 0 && channels % MOTION_PER_JOINT == 0, "MotionStyleNorm: {channels} channels");
        let (mut sum, mut n) = (vec![0.0f64; channels], vec![0usize; channels]);
        for x in clips {
            assert_eq!(x.len() % channels, 0, "MotionStyleNorm: a clip is not (C={channels}, T)");
            let t = x.len() / channels;
            for c in 0..channels {
                sum[c] += x[c * t..(c + 1) * t].iter().map(|&v| f64::from(v)).sum::<f64>();
                n[c] += t;
            }
        }
        let mean: Vec<f64> = sum.iter().zip(&n).map(|(s, &k)| if k > 0 { s / k as f64 } else { 0.0 }).collect();
        let (mut sq, mut m) = ([0.0f64; 3], [0usize; 3]);
        for x in clips {
            let t = x.len() / channels;
            for c in 0..channels {
                let g = Self::group(c, channels);
                sq[g] += x[c * t..(c + 1) * t].iter().map(|&v| (f64::from(v) - mean[c]).powi(2)).sum::<f64>();
                m[g] += t;
            }
        }
        let std = std::array::from_fn(|g| {
            let s = if m[g] > 0 { (sq[g] / m[g] as f64).sqrt() } else { 0.0 };
            if s > 1e-12 {
                s as f32
            } else {
                1.0
            }
        });
        MotionStyleNorm { mean: mean.iter().map(|&v| v as f32).collect(), std }
    }

    /// Whether every mean is finite and every std finite and positive (what a loaded norm must be).
    pub fn is_finite_and_positive(&self) -> bool {
        self.mean.iter().all(|m| m.is_finite()) && self.std.iter().all(|s| s.is_finite() && *s > 0.0)
    }

    /// Normalises a `(C, T)` input in place.
    pub fn apply(&self, x: &mut [f32]) {
        let channels = self.mean.len();
        assert!(channels > 0 && x.len() % channels == 0, "MotionStyleNorm: input is not (C={channels}, T)");
        let t = x.len() / channels;
        for c in 0..channels {
            let (m, s) = (self.mean[c], self.std[Self::group(c, channels)]);
            x[c * t..(c + 1) * t].iter_mut().for_each(|v| *v = (*v - m) / s);
        }
    }
}
