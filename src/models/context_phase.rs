//! The context phase estimator: the body-part phases of the context frames, from the context frames alone.
//!
//! # Why
//! The sampler starts its rollout from the phase vectors of the context frames. The phase autoencoder labels a
//! frame from the 61-frame window centred on it, which reaches 30 frames past the last context frame: frames a
//! user in an engine does not have (in a benchmark window they are the ground truth of the transition). Run on
//! the context alone (its windows reflected at the last frame) the autoencoder's phase of the last context
//! frame is nearly unrelated to its label. This network is trained to give the labels from what a user has:
//! the `ctx` context poses, nothing before and nothing after. Training the sampler and running inference both
//! read its output, so the sampler never sees a phase that inference could not compute.
//!
//! # Input
//! [`context_input`]: the phase autoencoder's `PosVelRot` features (each frame in its own facing, hip XZ
//! removed: position, velocity and 6D rotation of every joint of the PAE's parts) of the `ctx` frames, computed
//! on the context as a clip of its own, so the first frame's velocity is the forward difference, as at a
//! clip's first frame. Channel-major `(12 J, ctx)`, flattened. It is z-scored with a mean and spread fitted on
//! the training frames (non-trainable buffers, saved with the weights).
//!
//! # Network (batch-first `(B, ·)`)
//! ```text
//! x̂  = (x - μ) / σ                              (constants)
//! h1 = ELU(W1 x̂ + b1)      h2 = ELU(W2 h1 + b2)      y = W3 h2 + b3      y: (B, ctx · 2P)
//! ```
//! `y` holds the phase vector (`data::phase_labels::phase_vector`: `10 A sin 2πS, 10 A cos 2πS` per part and
//! channel) of every context frame, frame-major. The loss is the mean squared error against the labels' phase
//! vectors. Backward is each layer's own (`nn::linear`, `nn::activation`), in reverse; the input is data, so
//! no input gradient is formed.
//!
//! Slots: `context_phase.{norm_mean, norm_std}` (buffers), `context_phase.{l1, l2, l3}.{w, b}`.

use crate::check::gradcheck::{gradcheck_fns, Report, Spec};
use crate::data::features::{self, PaeInput, Rig, SeqFrames};
use crate::nn::activation::{Act, ActCache};
use crate::nn::linear::{Linear, LinearCache};
use crate::nn::{reuse, Mode};
use crate::params::{Grads, Init, ParamId, Params};
use crate::rng::Rng;

/// The per-joint features the estimator reads (position, velocity, 6D rotation).
pub const INPUT: PaeInput = PaeInput::PosVelRot;

/// Everything that fixes the architecture (saved as the checkpoint config).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContextPhaseConfig {
    /// The profile the model was trained for (`bandai`, ...).
    pub profile: String,
    /// Body parts of the phase scheme (1, 2 or 5) and phase channels per part: the output is
    /// `context * 2 * parts * channels`.
    pub parts: usize,
    pub channels: usize,
    /// Feature joints read (the union of the PAE's part joints, ascending).
    pub joints: Vec<usize>,
    /// Context frames (10).
    pub context: usize,
    /// Width of both hidden layers.
    pub hidden: usize,
}

impl ContextPhaseConfig {
    pub fn input_dim(&self) -> usize {
        INPUT.per_joint() * self.joints.len() * self.context
    }

    /// Phase-vector entries per frame (2P).
    pub fn phase_dim(&self) -> usize {
        2 * self.parts * self.channels
    }

    pub fn output_dim(&self) -> usize {
        self.context * self.phase_dim()
    }
}

/// The union of a phase autoencoder's part joints, ascending: what the estimator reads.
pub fn joints_of(part_joints: &[Vec<usize>]) -> Vec<usize> {
    let mut j: Vec<usize> = part_joints.iter().flatten().copied().collect();
    j.sort_unstable();
    j.dedup();
    j
}

/// The estimator's raw input for the context frames `start .. start + context` of `seq` (module docs):
/// `out` has `config.input_dim()` entries. Reads no frame outside that range.
pub fn context_input(config: &ContextPhaseConfig, seq: &SeqFrames, rig: &Rig, start: usize, out: &mut [f32]) {
    let ctx = config.context;
    assert!(start + ctx <= seq.frames, "context_input: frames {start}+{ctx} outside {} frames", seq.frames);
    assert_eq!(out.len(), config.input_dim(), "context_input: out is not the input width");
    let j = seq.joints;
    // The context as a clip of its own: facings and velocities from its frames only.
    let sub = SeqFrames::new(
        ctx,
        j,
        &seq.pos[start * j * 3..(start + ctx) * j * 3],
        &seq.rot[start * j * 4..(start + ctx) * j * 4],
    );
    let facings = features::frame_facings(&sub, rig);
    features::part_inputs(&sub, rig, &facings, &config.joints, INPUT, 0, ctx, out);
}

/// The estimator (slot ids only; weights live in the `Params`).
#[derive(Clone, Debug)]
pub struct ContextPhase {
    pub config: ContextPhaseConfig,
    pub mean: ParamId,
    pub std: ParamId,
    pub l1: Linear,
    pub l2: Linear,
    pub l3: Linear,
}

/// What backward needs.
#[derive(Clone, Debug, Default)]
pub struct ContextPhaseCache {
    x: Vec<f32>,
    h1: Vec<f32>,
    a1: Vec<f32>,
    h2: Vec<f32>,
    a2: Vec<f32>,
    c1: LinearCache,
    c2: LinearCache,
    c3: LinearCache,
    e1: ActCache,
    e2: ActCache,
    d2: Vec<f32>,
    d1: Vec<f32>,
    dh: Vec<f32>,
}

impl ContextPhase {
    pub fn new(p: &mut Params, config: ContextPhaseConfig, rng: &mut Rng) -> Self {
        let (i, h, o) = (config.input_dim(), config.hidden, config.output_dim());
        let mean = p.add_buffer("context_phase.norm_mean", &[i], Init::Zeros, rng);
        let std = p.add_buffer("context_phase.norm_std", &[i], Init::Ones, rng);
        let l1 = Linear::new(p, "context_phase.l1", i, h, rng);
        let l2 = Linear::new(p, "context_phase.l2", h, h, rng);
        let l3 = Linear::new(p, "context_phase.l3", h, o, rng);
        ContextPhase { config, mean, std, l1, l2, l3 }
    }

    /// Sets the input normalisation from `samples` raw inputs `(N, input_dim)`: per entry mean and spread
    /// (a floor of 1e-3 of the largest spread keeps constant entries, such as the hip's own position, finite).
    pub fn fit_normalization(&self, p: &mut Params, samples: &[f32]) {
        let d = self.config.input_dim();
        let n = samples.len() / d;
        assert!(n > 0 && samples.len() == n * d, "fit_normalization: samples are not (N, {d})");
        let mut mean = vec![0.0f64; d];
        let mut sq = vec![0.0f64; d];
        for row in samples.chunks_exact(d) {
            for (k, &v) in row.iter().enumerate() {
                mean[k] += v as f64;
                sq[k] += (v as f64) * (v as f64);
            }
        }
        let std: Vec<f64> = (0..d)
            .map(|k| {
                let m = mean[k] / n as f64;
                (sq[k] / n as f64 - m * m).max(0.0).sqrt()
            })
            .collect();
        let floor = 1e-3 * std.iter().cloned().fold(0.0, f64::max).max(1e-6);
        for (k, v) in p.value_mut(self.mean).iter_mut().enumerate() {
            *v = (mean[k] / n as f64) as f32;
        }
        for (k, v) in p.value_mut(self.std).iter_mut().enumerate() {
            *v = std[k].max(floor) as f32;
        }
    }

    /// `x (B, input_dim)` raw -> `y (B, output_dim)`, keeping what backward needs.
    pub fn forward(&self, p: &Params, x: &[f32], batch: usize, cache: &mut ContextPhaseCache, y: &mut [f32]) {
        let (d, h) = (self.config.input_dim(), self.config.hidden);
        assert_eq!(x.len(), batch * d, "ContextPhase: x is not (B={batch}, {d})");
        reuse(&mut cache.x, x.len());
        let (mu, sd) = (p.value(self.mean), p.value(self.std));
        for (row_in, row) in x.chunks_exact(d).zip(cache.x.chunks_exact_mut(d)) {
            for k in 0..d {
                row[k] = (row_in[k] - mu[k]) / sd[k];
            }
        }
        reuse(&mut cache.h1, batch * h);
        reuse(&mut cache.a1, batch * h);
        reuse(&mut cache.h2, batch * h);
        reuse(&mut cache.a2, batch * h);
        self.l1.forward(p, &cache.x, batch, &mut cache.h1, &mut cache.c1, Mode::Train);
        Act::Elu.forward_cached(&cache.h1, &mut cache.a1, &mut cache.e1);
        self.l2.forward(p, &cache.a1, batch, &mut cache.h2, &mut cache.c2, Mode::Train);
        Act::Elu.forward_cached(&cache.h2, &mut cache.a2, &mut cache.e2);
        self.l3.forward(p, &cache.a2, batch, y, &mut cache.c3, Mode::Train);
    }

    /// Accumulates the weight gradients of `Σ y ⊙ dy` into `g` (the input is data: no input gradient).
    pub fn backward(&self, p: &Params, g: &mut Grads, cache: &mut ContextPhaseCache, dy: &[f32]) {
        let n = cache.h1.len();
        reuse(&mut cache.d2, n);
        cache.d2.fill(0.0);
        self.l3.backward(p, g, &cache.c3, dy, &mut cache.d2);
        reuse(&mut cache.dh, n);
        cache.dh.fill(0.0);
        Act::Elu.backward_cached(&cache.e2, &cache.d2, &mut cache.dh);
        reuse(&mut cache.d1, n);
        cache.d1.fill(0.0);
        self.l2.backward(p, g, &cache.c2, &cache.dh, &mut cache.d1);
        cache.dh.fill(0.0);
        Act::Elu.backward_cached(&cache.e1, &cache.d1, &mut cache.dh);
        self.l1.backward(p, g, &cache.c1, &cache.dh, &mut []);
    }

    /// Inference: the phase vectors `(context, 2P)` of the context frames `start .. start + context` of `seq`.
    pub fn estimate(&self, p: &Params, seq: &SeqFrames, rig: &Rig, start: usize) -> Vec<f32> {
        let mut x = vec![0.0; self.config.input_dim()];
        context_input(&self.config, seq, rig, start, &mut x);
        let mut y = vec![0.0; self.config.output_dim()];
        self.forward(p, &x, 1, &mut ContextPhaseCache::default(), &mut y);
        y
    }
}

/// Loads an estimator written by `phasewise train context-phase` (its directory's `model.safetensors`, or
/// the file itself).
pub fn load(path: &std::path::Path) -> Result<(ContextPhase, Params), String> {
    let file = if path.is_dir() { path.join("model.safetensors") } else { path.to_path_buf() };
    let ck = crate::io::checkpoint::Checkpoint::open(&file).map_err(|e| e.to_string())?;
    let v: serde_json::Value = serde_json::from_str(ck.config())
        .map_err(|e| format!("{}: the config is not JSON ({e}); pass a context-phase model", file.display()))?;
    // A training run's config is `{"model": {"kind", "model": <config>, ...}, "train": ...}`.
    let run = v.get("model").cloned().unwrap_or(v.clone());
    let config: ContextPhaseConfig = serde_json::from_value(run.get("model").cloned().unwrap_or(run)).map_err(|e| {
        format!(
            "{} is not a context-phase model ({e}); pass a model written by `phasewise train context-phase`",
            file.display()
        )
    })?;
    let mut p = Params::new();
    let est = ContextPhase::new(&mut p, config, &mut Rng::new(0));
    ck.load_into(&mut p, |_| Ok(())).map_err(|e| e.to_string())?;
    Ok((est, p))
}

// ---------------------------------------------------------------- gradient check

struct CheckState {
    est: ContextPhase,
    cache: ContextPhaseCache,
    batch: usize,
    /// The input: data, so it is held here and not differentiated.
    x: Vec<f32>,
}

fn check_fwd(s: &mut CheckState, p: &Params, _inputs: &[Vec<f32>]) -> Vec<f32> {
    let mut y = vec![0.0; s.batch * s.est.config.output_dim()];
    s.est.forward(p, &s.x, s.batch, &mut s.cache, &mut y);
    y
}

fn check_bwd(s: &mut CheckState, p: &Params, g: &mut Grads, _x: &[Vec<f32>], dy: &[f32], _dx: &mut [Vec<f32>]) {
    s.est.backward(p, g, &mut s.cache, dy);
}

fn case_context_phase() -> Report {
    let mut rng = Rng::new(53);
    let mut p = Params::new();
    let config =
        ContextPhaseConfig { profile: "test".into(), parts: 2, channels: 1, joints: vec![0, 2], context: 2, hidden: 5 };
    let est = ContextPhase::new(&mut p, config, &mut rng);
    let batch = 3;
    let d = est.config.input_dim();
    // A non-trivial normalisation, so the check covers the z-score in front of the first layer.
    let samples: Vec<f32> = (0..8 * d).map(|i| 2.0 * rng.normal() + (i % d) as f32 * 0.1).collect();
    est.fit_normalization(&mut p, &samples);
    let x: Vec<f32> = (0..batch * d).map(|_| 2.0 * rng.normal()).collect();
    let state = CheckState { est, cache: ContextPhaseCache::default(), batch, x };
    // The input is data (the estimator forms no input gradient), so the problem has no input buffers and
    // every weight slot is checked; the normalisation buffers are not trainable and are skipped.
    gradcheck_fns("context_phase", &[], state, &mut p, Vec::new(), &Spec::default(), check_fwd, check_bwd)
}

/// Gradient-check cases of this model, included in `models::gradcheck::all_cases()` (and so in `phasewise gradcheck`).
pub fn gradcheck_cases() -> Vec<crate::check::Case> {
    vec![crate::check::Case {
        name: "context_phase",
        what: "context phase estimator: z-score, Linear-ELU-Linear-ELU-Linear, 2 frames x 2 joints, B = 3",
        run: case_context_phase,
    }]
}
