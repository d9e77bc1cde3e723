//! The body-part periodic autoencoder (paper §3.1; METHOD §4.1 and §8): one DeepPhase/RSMT autoencoder per
//! body part of the profile's 1-, 2- or 5-part scheme.
//!
//! Per part, with input `x (B, C, T)` (C = d · joints, d = 3 for velocities or 12 for positions, velocities
//! and 6D rotations; T = 61 frames = 2 s at 30 fps) and intermediate width `I = C/3` (RSMT):
//!
//! ```text
//! encoder:  h1 = Conv1d(C -> I, K = T, 'same')(x);  a1 = tanh(BN(h1))
//!           h2 = Conv1d(I -> m, K = T, 'same')(a1); L  = tanh(BN(h2))          latent (B, m, T)
//! heads:    per channel F, A, B from the DFT of L; S = atan2(BN(Linear_i(L_i))) / 2π   (nn::phase::PaeHeads)
//!           L̂ = A sin(2π(F τ + S)) + B,  τ = linspace(-W/2, W/2, T)
//! decoder:  h3 = Conv1d(m -> I, K = T)(L̂); a3 = tanh(BN(h3));  y = Conv1d(I -> C, K = T)(a3)
//! loss:     MSE(y, x) per part, averaged over parts (each part weighs the same, whatever its width)
//! ```
//!
//! Backward is the chain rule through those layers in reverse: every layer's own backward (each derived in its
//! file in `nn/`) accumulates into the arena; the first convolution skips its input gradient (its input is
//! data). The input is the window with each channel's window mean subtracted (RSMT's `DeepPhaseProcessor`),
//! which [`Pae::prepare_input`] does.
//!
//! Slots are `pae.<part>.{enc1, enc1_bn, enc2, enc2_bn, heads.shift, dec1, dec1_bn, dec2}.*`.
//!
//! **Channels per part (`m`).** The paper does not give m. The default is `max(2, 10 / parts)`: 10 for the
//! whole body (RSMT's 10), 5 per part for 2 parts, 2 per part for 5 parts, i.e. about 10 phase channels in
//! total in every scheme (METHOD §2.6), so the MoE gate's input (2 Σ m) stays near RSMT's 20 and the schemes
//! differ in how the phase is partitioned, not in how much of it there is.

use crate::check::gradcheck::{gradcheck, Problem, Report, Spec};
use crate::data::features::PaeInput;
use crate::nn::activation::Act;
use crate::nn::batchnorm::{BatchNorm1d, BatchNormCache};
use crate::nn::conv1d::{Conv1d, Conv1dCache, Padding};
use crate::nn::phase::{PaeHeads, PaeHeadsCache};
use crate::nn::{reuse, Mode};
use crate::params::{Grads, Params};
use crate::rng::Rng;

/// The default phase channels per part for a scheme of `parts` parts (see the module docs for why).
pub fn default_channels(parts: usize) -> usize {
    (10 / parts.max(1)).max(2)
}

/// Everything that fixes the architecture (saved as the checkpoint config).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PaeConfig {
    /// The profile the model was trained for (`bandai`, ...).
    pub profile: String,
    /// 1, 2 or 5.
    pub parts: usize,
    /// One per part: its name and its feature-joint indices (into the dataset's joints).
    pub part_names: Vec<String>,
    pub part_joints: Vec<Vec<usize>>,
    /// Phase channels per part (m).
    pub channels: usize,
    /// Window frames T (odd; the kernel length).
    pub window: usize,
    pub fps: f32,
    pub input: PaeInput,
}

impl PaeConfig {
    /// Input channels C of part `k`.
    pub fn part_c(&self, k: usize) -> usize {
        self.input.per_joint() * self.part_joints[k].len()
    }

    pub fn window_seconds(&self) -> f32 {
        (self.window - 1) as f32 / self.fps
    }
}

/// One part's autoencoder (ids only).
#[derive(Clone, Debug)]
pub struct PartAe {
    pub name: String,
    /// Input channels C, intermediate I, phase channels m, window T.
    pub c: usize,
    pub i: usize,
    pub m: usize,
    pub t: usize,
    pub enc1: Conv1d,
    pub bn1: BatchNorm1d,
    pub enc2: Conv1d,
    pub bn2: BatchNorm1d,
    pub heads: PaeHeads,
    pub dec1: Conv1d,
    pub bn3: BatchNorm1d,
    pub dec2: Conv1d,
}

/// Forward values and backward scratch of one part. Starts empty, grows on the first forward.
#[derive(Clone, Debug, Default)]
pub struct PartCache {
    pub batch: usize,
    c1: Conv1dCache,
    h1: Vec<f32>,
    b1: BatchNormCache,
    n1: Vec<f32>,
    a1: Vec<f32>,
    c2: Conv1dCache,
    h2: Vec<f32>,
    b2: BatchNormCache,
    n2: Vec<f32>,
    /// `(B, m, T)` the latent.
    pub latent: Vec<f32>,
    /// The heads: `freq, amp, offset, shift (B, m)` and the parametric latent `recon (B, m, T)`.
    pub heads: PaeHeadsCache,
    c3: Conv1dCache,
    h3: Vec<f32>,
    b3: BatchNormCache,
    n3: Vec<f32>,
    a3: Vec<f32>,
    c4: Conv1dCache,
    /// `(B, C, T)` the reconstructed input.
    pub output: Vec<f32>,
    // backward scratch
    d_a3: Vec<f32>,
    d_n3: Vec<f32>,
    d_h3: Vec<f32>,
    d_lhat: Vec<f32>,
    d_latent: Vec<f32>,
    d_n2: Vec<f32>,
    d_h2: Vec<f32>,
    d_a1: Vec<f32>,
    d_n1: Vec<f32>,
    d_h1: Vec<f32>,
    zeros: Vec<f32>,
}

impl PartAe {
    pub fn new(p: &mut Params, name: &str, c: usize, m: usize, t: usize, window_seconds: f32, rng: &mut Rng) -> Self {
        let i = (c / 3).max(1);
        let pre = format!("pae.{name}");
        let conv = |p: &mut Params, n: &str, a, b, rng: &mut Rng| {
            Conv1d::new(p, &format!("{pre}.{n}"), a, b, t, Padding::Same, rng)
        };
        let enc1 = conv(p, "enc1", c, i, rng);
        let bn1 = BatchNorm1d::new(p, &format!("{pre}.enc1_bn"), i, rng);
        let enc2 = conv(p, "enc2", i, m, rng);
        let bn2 = BatchNorm1d::new(p, &format!("{pre}.enc2_bn"), m, rng);
        let heads = PaeHeads::new(p, &format!("{pre}.heads"), m, t, window_seconds, rng);
        let dec1 = conv(p, "dec1", m, i, rng);
        let bn3 = BatchNorm1d::new(p, &format!("{pre}.dec1_bn"), i, rng);
        let dec2 = conv(p, "dec2", i, c, rng);
        PartAe { name: name.to_string(), c, i, m, t, enc1, bn1, enc2, bn2, heads, dec1, bn3, dec2 }
    }

    /// `x (B, C, T)` -> latent, heads and (if `decode`) `cache.output (B, C, T)`.
    pub fn forward(&self, p: &Params, x: &[f32], batch: usize, cache: &mut PartCache, mode: Mode, decode: bool) {
        let (b, t) = (batch, self.t);
        assert_eq!(x.len(), b * self.c * t, "pae {}: x is not (B={b}, C={}, T={t})", self.name, self.c);
        cache.batch = b;
        let (ni, nm) = (b * self.i * t, b * self.m * t);
        for v in [&mut cache.h1, &mut cache.n1, &mut cache.a1] {
            reuse(v, ni);
        }
        for v in [&mut cache.h2, &mut cache.n2, &mut cache.latent] {
            reuse(v, nm);
        }
        self.enc1.forward(p, x, b, t, &mut cache.h1, &mut cache.c1, mode);
        self.bn1.forward(p, &cache.h1, b, t, &mut cache.n1, &mut cache.b1, mode);
        Act::Tanh.forward(&cache.n1, &mut cache.a1);
        self.enc2.forward(p, &cache.a1, b, t, &mut cache.h2, &mut cache.c2, mode);
        self.bn2.forward(p, &cache.h2, b, t, &mut cache.n2, &mut cache.b2, mode);
        Act::Tanh.forward(&cache.n2, &mut cache.latent);
        self.heads.forward(p, &cache.latent, b, &mut cache.heads, mode);
        if !decode {
            return;
        }
        for v in [&mut cache.h3, &mut cache.n3, &mut cache.a3] {
            reuse(v, ni);
        }
        reuse(&mut cache.output, b * self.c * t);
        self.dec1.forward(p, &cache.heads.recon, b, t, &mut cache.h3, &mut cache.c3, mode);
        self.bn3.forward(p, &cache.h3, b, t, &mut cache.n3, &mut cache.b3, mode);
        Act::Tanh.forward(&cache.n3, &mut cache.a3);
        self.dec2.forward(p, &cache.a3, b, t, &mut cache.output, &mut cache.c4, mode);
    }

    /// Accumulates every parameter gradient from `doutput (B, C, T)` (after a decoding forward).
    pub fn backward(&self, p: &Params, g: &mut Grads, cache: &mut PartCache, doutput: &[f32]) {
        let (b, t) = (cache.batch, self.t);
        let (ni, nm) = (b * self.i * t, b * self.m * t);
        for v in [&mut cache.d_a3, &mut cache.d_n3, &mut cache.d_h3, &mut cache.d_a1, &mut cache.d_n1, &mut cache.d_h1]
        {
            reuse(v, ni);
            v.fill(0.0);
        }
        for v in [&mut cache.d_lhat, &mut cache.d_latent, &mut cache.d_n2, &mut cache.d_h2] {
            reuse(v, nm);
            v.fill(0.0);
        }
        reuse(&mut cache.zeros, b * self.m);
        cache.zeros.fill(0.0);
        self.dec2.backward(p, g, &mut cache.c4, doutput, &mut cache.d_a3);
        Act::Tanh.backward(&cache.n3, &cache.a3, &cache.d_a3, &mut cache.d_n3);
        self.bn3.backward(p, g, &cache.b3, &cache.d_n3, &mut cache.d_h3);
        self.dec1.backward(p, g, &mut cache.c3, &cache.d_h3, &mut cache.d_lhat);
        let z = &cache.zeros;
        self.heads.backward(p, g, &mut cache.heads, &cache.d_lhat, z, z, z, z, &mut cache.d_latent);
        Act::Tanh.backward(&cache.n2, &cache.latent, &cache.d_latent, &mut cache.d_n2);
        self.bn2.backward(p, g, &cache.b2, &cache.d_n2, &mut cache.d_h2);
        self.enc2.backward(p, g, &mut cache.c2, &cache.d_h2, &mut cache.d_a1);
        Act::Tanh.backward(&cache.n1, &cache.a1, &cache.d_a1, &mut cache.d_n1);
        self.bn1.backward(p, g, &cache.b1, &cache.d_n1, &mut cache.d_h1);
        self.enc1.backward(p, g, &mut cache.c1, &cache.d_h1, &mut []);
    }

    /// Folds a Train forward's batch statistics into every batch norm's running statistics.
    pub fn update_running_stats(&self, p: &mut Params, cache: &PartCache) {
        self.bn1.update_running_stats(p, &cache.b1);
        self.bn2.update_running_stats(p, &cache.b2);
        self.heads.shift.bn.update_running_stats(p, &cache.heads.shift_cache.bn);
        self.bn3.update_running_stats(p, &cache.b3);
    }

    /// What [`PartAe::update_running_stats`] reads of `cache`, appended to `out` (the batch norms' batch
    /// statistics, `nn::batchnorm`), for a rank that folds another rank's forward.
    pub fn running_stats_input(&self, cache: &PartCache, out: &mut Vec<f32>) {
        for bn in [&cache.b1, &cache.b2, &cache.heads.shift_cache.bn, &cache.b3] {
            bn.running_stats_input(out);
        }
    }

    /// The inverse of [`PartAe::running_stats_input`] into `cache`; returns the rest of `input`.
    pub fn load_running_stats_input<'a>(&self, cache: &mut PartCache, mut input: &'a [f32]) -> &'a [f32] {
        let channels = [self.bn1.channels(), self.bn2.channels(), self.heads.shift.bn.channels(), self.bn3.channels()];
        let caches = [&mut cache.b1, &mut cache.b2, &mut cache.heads.shift_cache.bn, &mut cache.b3];
        for (bn, c) in caches.into_iter().zip(channels) {
            input = bn.load_running_stats_input(c, input);
        }
        input
    }
}

/// The whole body-part PAE: one [`PartAe`] per part.
#[derive(Clone, Debug)]
pub struct Pae {
    pub config: PaeConfig,
    pub parts: Vec<PartAe>,
}

impl Pae {
    pub fn new(p: &mut Params, config: PaeConfig, rng: &mut Rng) -> Self {
        assert_eq!(config.part_names.len(), config.part_joints.len(), "pae config: one name per part");
        let ws = config.window_seconds();
        let parts = (0..config.part_names.len())
            .map(|k| PartAe::new(p, &config.part_names[k], config.part_c(k), config.channels, config.window, ws, rng))
            .collect();
        Pae { config, parts }
    }

    /// Subtract each channel's mean over the window, in place (`x (B, C, T)`): the model's input convention.
    pub fn prepare_input(x: &mut [f32], t: usize) {
        for row in x.chunks_exact_mut(t) {
            let mean = row.iter().map(|&v| v as f64).sum::<f64>() / t as f64;
            row.iter_mut().for_each(|v| *v -= mean as f32);
        }
    }
}

/// A trained model read from a checkpoint (`model.safetensors` or a training `checkpoint.safetensors`):
/// its config (the `"model"` field of the checkpoint config) builds the architecture, then the weights load.
pub fn load(path: &std::path::Path) -> Result<(Pae, Params), String> {
    let ck = crate::io::checkpoint::Checkpoint::open(path).map_err(|e| e.to_string())?;
    let v: serde_json::Value = serde_json::from_str(ck.config())
        .map_err(|e| format!("{}: the config is not JSON ({e}); pass a phase-autoencoder model", path.display()))?;
    let config: PaeConfig = serde_json::from_value(v.get("model").cloned().unwrap_or(v.clone())).map_err(|e| {
        format!(
            "{} is not a phase-autoencoder model ({e}); pass a model written by `phasewise train phase`",
            path.display()
        )
    })?;
    let mut p = Params::new();
    let pae = Pae::new(&mut p, config, &mut Rng::new(0));
    ck.load_into(&mut p, |_| Ok(())).map_err(|e| e.to_string())?;
    Ok((pae, p))
}

// ---------------------------------------------------------------- per-frame labels

/// Frames labelled per forward batch in [`Pae::label_sequence`].
const LABEL_BATCH: usize = 64;

/// Reflect a frame index into `0..n` (`-1 -> 1`, `n -> n - 2`), repeatedly for windows longer than the clip.
pub fn reflect_index(i: isize, n: usize) -> usize {
    if n == 1 {
        return 0;
    }
    let period = 2 * (n as isize - 1);
    let r = i.rem_euclid(period);
    (if r < n as isize { r } else { period - r }) as usize
}

/// Per-frame (A, F, S, B) of one sequence for every part: `out[k]` is `(frames, m)` per head of part `k`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SequenceLabels {
    /// Per part: `(frames, m)` amplitude, frequency (Hz), phase shift (cycles, (-1/2, 1/2]), offset.
    pub amp: Vec<Vec<f32>>,
    pub freq: Vec<Vec<f32>>,
    pub shift: Vec<Vec<f32>>,
    pub offset: Vec<Vec<f32>>,
}

impl Pae {
    /// Label every frame t of a sequence from the window centred on it (frames t - T/2 ..= t + T/2).
    /// `inputs[k]` is part k's input over the whole sequence, `(C_k, frames)` as `features::part_inputs`
    /// gives it. **Edge policy:** frames of the window outside the sequence are reflected about the first or
    /// last frame (`reflect_index`; -1 reads frame 1), so every frame gets a label, and the edge labels come
    /// from motion that continues the clip's own rhythm rather than from a frozen pose (zero velocity) that
    /// would pull A and F down at both ends. Eval mode (running batch-norm statistics), so a frame's label does
    /// not depend on which other frames share its batch.
    pub fn label_sequence(
        &self, p: &Params, inputs: &[Vec<f32>], frames: usize, caches: &mut Vec<PartCache>,
    ) -> SequenceLabels {
        self.label_frames(p, inputs, frames, 0..frames, caches)
    }

    /// [`label_sequence`](Self::label_sequence) of the frames `centres` only (the same windows, so the same
    /// labels): `out[k]` is `(centres.len(), m)`.
    pub fn label_frames(
        &self, p: &Params, inputs: &[Vec<f32>], frames: usize, centres: std::ops::Range<usize>,
        caches: &mut Vec<PartCache>,
    ) -> SequenceLabels {
        let (t, m, half) = (self.config.window, self.config.channels, self.config.window / 2);
        assert!(centres.end <= frames, "label_frames: centres {centres:?} outside {frames} frames");
        let count = centres.len();
        caches.resize_with(self.parts.len(), PartCache::default);
        let mut out = SequenceLabels::default();
        for (k, pt) in self.parts.iter().enumerate() {
            let x = &inputs[k];
            assert_eq!(x.len(), pt.c * frames, "label_sequence: part {} input is not (C={}, {frames})", pt.name, pt.c);
            let (mut a, mut f, mut s, mut b) =
                (vec![0.0; count * m], vec![0.0; count * m], vec![0.0; count * m], vec![0.0; count * m]);
            let mut batch_x = Vec::new();
            for start in (0..count).step_by(LABEL_BATCH) {
                let n = LABEL_BATCH.min(count - start);
                batch_x.clear();
                batch_x.resize(n * pt.c * t, 0.0);
                for bi in 0..n {
                    let centre = (centres.start + start + bi) as isize;
                    for ch in 0..pt.c {
                        let row = &mut batch_x[(bi * pt.c + ch) * t..(bi * pt.c + ch + 1) * t];
                        for (w, v) in row.iter_mut().enumerate() {
                            *v = x[ch * frames + reflect_index(centre + w as isize - half as isize, frames)];
                        }
                    }
                }
                Pae::prepare_input(&mut batch_x, t);
                let c = &mut caches[k];
                pt.forward(p, &batch_x, n, c, Mode::Eval, false);
                let r = start * m..(start + n) * m;
                a[r.clone()].copy_from_slice(&c.heads.amp);
                f[r.clone()].copy_from_slice(&c.heads.freq);
                s[r.clone()].copy_from_slice(&c.heads.shift);
                b[r].copy_from_slice(&c.heads.offset);
            }
            out.amp.push(a);
            out.freq.push(f);
            out.shift.push(s);
            out.offset.push(b);
        }
        out
    }
}

// ---------------------------------------------------------------- gradient check

/// The whole two-part model at a tiny size (parts of C = 3 and 6 channels, m = 2, T = 9, B = 4, Train mode):
/// output = both parts' reconstructions concatenated. The inputs are fixed data, not harness inputs: the model
/// never computes an input gradient (its first convolution skips it), so only parameters are checked.
struct PaeProblem {
    pae: Pae,
    caches: Vec<PartCache>,
    batch: usize,
    x: Vec<Vec<f32>>,
}

impl Problem for PaeProblem {
    fn input_names(&self) -> Vec<String> {
        Vec::new()
    }
    fn forward(&mut self, p: &Params, _inputs: &[Vec<f32>]) -> Vec<f32> {
        let mut out = Vec::new();
        for ((pt, c), x) in self.pae.parts.iter().zip(&mut self.caches).zip(&self.x) {
            pt.forward(p, x, self.batch, c, Mode::Train, true);
            out.extend_from_slice(&c.output);
        }
        out
    }
    fn backward(&mut self, p: &Params, g: &mut Grads, _inputs: &[Vec<f32>], dy: &[f32], _dinputs: &mut [Vec<f32>]) {
        let mut off = 0;
        for (pt, c) in self.pae.parts.iter().zip(&mut self.caches) {
            let n = c.output.len();
            pt.backward(p, g, c, &dy[off..off + n]);
            off += n;
        }
    }
}

fn tiny_pae(p: &mut Params, rng: &mut Rng) -> Pae {
    let config = PaeConfig {
        profile: "test".into(),
        parts: 2,
        part_names: vec!["a".into(), "b".into()],
        part_joints: vec![vec![0], vec![1, 2]],
        channels: 2,
        window: 9,
        fps: 4.0,
        input: PaeInput::Velocities,
    };
    let pae = Pae::new(p, config, rng);
    // Keep the phase-shift pairs away from atan2's singular origin (as `cases_layers::keep_pairs_off_origin`):
    // BN(γ = 0.5, β = (1.5, 0)) puts s_x in [0.5, 2.5] for standardised inputs within ±2.
    for pt in &pae.parts {
        p.value_mut(pt.heads.shift.bn.gamma).fill(0.5);
        for (j, v) in p.value_mut(pt.heads.shift.bn.beta).iter_mut().enumerate() {
            *v = if j % 2 == 0 { 1.5 } else { 0.0 };
        }
    }
    pae
}

fn case_pae_model() -> Report {
    let mut rng = Rng::new(41);
    let mut p = Params::new();
    let pae = tiny_pae(&mut p, &mut rng);
    let batch = 4;
    let x: Vec<Vec<f32>> = pae
        .parts
        .iter()
        .map(|pt| {
            let mut v: Vec<f32> = (0..batch * pt.c * pt.t).map(|_| rng.normal()).collect();
            Pae::prepare_input(&mut v, pt.t);
            v
        })
        .collect();
    let caches = vec![PartCache::default(); pae.parts.len()];
    let mut prob = PaeProblem { pae, caches, batch, x };
    // eps 2e-3 as `pae_chain` (same reason: several batch norms and spectrum ratios in f32 put ~1e-6 of
    // rounding noise into the projected loss, too much for the default step on slots whose exact gradient
    // is ~0, the conv biases in front of batch norms). Tolerances stay at the defaults.
    let spec = Spec { eps: 2e-3, ..Spec::default() };
    gradcheck("pae_model", &mut prob, &mut p, &mut [], &spec)
}

/// Gradient-check cases of this model, included in `models::gradcheck::all_cases()` (and so in `phasewise gradcheck`).
pub fn gradcheck_cases() -> Vec<crate::check::Case> {
    vec![crate::check::Case {
        name: "pae_model",
        what: "whole body-part PAE, 2 parts (C = 3, 6), m = 2, T = 9, B = 4: encoder, heads, decoder",
        run: case_pae_model,
    }]
}
