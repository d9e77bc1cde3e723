//! Train the context phase estimator (`models::context_phase`) on a labelled dataset cache.
//!
//! Items are context stretches of `ctx` frames: every [`TRAIN_STRIDE`]-th start of every train-split sequence
//! (originals, mirrors and time-scaled crops), every [`VAL_STRIDE`]-th of the test split for the validation
//! loss. An item's input is [`context_input`] of its frames, its target the labels' phase vectors of the same
//! frames (the phase autoencoder's, from windows centred on each frame). Inputs are built per batch, so the
//! run needs no memory beyond the cache.
//!
//! Loss: mean squared error over every context frame's phase vector. Optimiser: AdamW (decay 1e-4), lr 1e-3
//! decayed by a cosine to 1e-5 over the run, batch 256, gradient norm clipped at 10.
//!
//! [`phase_error`] is the figure the issue of online phases is judged by: per context frame, the mean norm of
//! the phase-vector error over the mean norm of the label's phase vector.

use std::sync::Arc;

use crate::data::features::{self, SeqFrames};
use crate::data::phase_labels::{phase_vector, PhaseLabels};
use crate::data::{Dataset, Split};
use crate::models::context_phase::{context_input, ContextPhase, ContextPhaseCache, ContextPhaseConfig};
use crate::models::pae::Pae;
use crate::nn::loss::mse;
use crate::optim::{AdamConfig, Schedule};
use crate::params::{Grads, Params};
use crate::rng::Rng;
use crate::train::common::{Loss, Model, StepInfo, TrainConfig};

/// Start stride of the training stretches (neighbouring starts overlap in 9 of 10 frames).
pub const TRAIN_STRIDE: usize = 2;
/// Start stride of the validation stretches.
pub const VAL_STRIDE: usize = 15;
/// Stretches whose inputs the normalisation is fitted on.
const NORM_SAMPLES: usize = 20_000;

/// A context stretch: sequence and first frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stretch {
    pub seq: usize,
    pub start: usize,
}

/// Every `stride`-th stretch of `ctx` frames of the sequences in `split`.
pub fn stretches(ds: &Dataset, split: Split, ctx: usize, stride: usize) -> Vec<Stretch> {
    let mut out = Vec::new();
    for (seq, s) in ds.sequences.iter().enumerate() {
        if ds.split_of(seq) != split || s.frames < ctx {
            continue;
        }
        out.extend((0..=s.frames - ctx).step_by(stride).map(|start| Stretch { seq, start }));
    }
    out
}

/// The labels' phase vectors `(ctx, 2P)` of a stretch, frame-major: the estimator's target.
pub fn target(ds: &Dataset, labels: &PhaseLabels, ctx: usize, st: Stretch, out: &mut [f32]) {
    let width = labels.width();
    let base = ds.sequences[st.seq].offset + st.start;
    let r = base * width..(base + ctx) * width;
    phase_vector(&labels.amp[r.clone()], &labels.shift[r], out);
}

/// The per-thread worker of the shared loop.
#[derive(Clone)]
pub struct ContextPhaseWorker {
    pub est: Arc<ContextPhase>,
    pub ds: Arc<Dataset>,
    pub labels: Arc<PhaseLabels>,
    pub train: Arc<Vec<Stretch>>,
    pub val: Arc<Vec<Stretch>>,
    cache: ContextPhaseCache,
    x: Vec<f32>,
    y: Vec<f32>,
    t: Vec<f32>,
    dy: Vec<f32>,
}

impl ContextPhaseWorker {
    pub fn new(est: ContextPhase, ds: Arc<Dataset>, labels: Arc<PhaseLabels>) -> Self {
        let ctx = est.config.context;
        let train = Arc::new(stretches(&ds, Split::Train, ctx, TRAIN_STRIDE));
        let val = Arc::new(stretches(&ds, Split::Test, ctx, VAL_STRIDE));
        ContextPhaseWorker {
            est: Arc::new(est),
            ds,
            labels,
            train,
            val,
            cache: ContextPhaseCache::default(),
            x: Vec::new(),
            y: Vec::new(),
            t: Vec::new(),
            dy: Vec::new(),
        }
    }

    /// Inputs and targets of `items` into the worker's buffers.
    fn fill(&mut self, items: &[Stretch]) {
        let cfg = &self.est.config;
        let (d, o, ctx) = (cfg.input_dim(), cfg.output_dim(), cfg.context);
        self.x.resize(items.len() * d, 0.0);
        self.t.resize(items.len() * o, 0.0);
        for (i, st) in items.iter().enumerate() {
            let seq = self.ds.frames(st.seq);
            context_input(cfg, &seq, &self.ds.rig, st.start, &mut self.x[i * d..(i + 1) * d]);
            target(&self.ds, &self.labels, ctx, *st, &mut self.t[i * o..(i + 1) * o]);
        }
    }

    fn loss(&mut self, p: &Params, g: Option<&mut Grads>, items: &[Stretch]) -> Loss {
        self.fill(items);
        let o = self.est.config.output_dim();
        self.y.resize(items.len() * o, 0.0);
        self.est.forward(p, &self.x, items.len(), &mut self.cache, &mut self.y);
        self.dy.clear();
        self.dy.resize(self.y.len(), 0.0);
        let l = mse(&self.y, &self.t, 1.0, if g.is_some() { &mut self.dy } else { &mut [] });
        if let Some(g) = g {
            self.est.backward(p, g, &mut self.cache, &self.dy);
        }
        Loss::from(l as f64)
    }
}

impl Model for ContextPhaseWorker {
    fn train_len(&self) -> usize {
        self.train.len()
    }
    fn val_len(&self) -> usize {
        self.val.len()
    }
    fn batch_loss_and_grads(
        &mut self, p: &Params, g: &mut Grads, batch: &[usize], _rng: &mut Rng, _info: StepInfo,
    ) -> Loss {
        let items: Vec<Stretch> = batch.iter().map(|&i| self.train[i]).collect();
        self.loss(p, Some(g), &items)
    }
    fn val_loss(&mut self, p: &Params, items: &[usize]) -> Loss {
        // Spread over the whole test split (the first items would all be one sequence's).
        let n = self.val.len();
        let picked: Vec<Stretch> = items.iter().map(|&i| self.val[(i * 7919) % n]).collect();
        self.loss(p, None, &picked)
    }
}

/// The training config of the module docs.
pub fn default_train_config(steps: u64, seed: u64) -> TrainConfig {
    let mut cfg = TrainConfig::new(steps, 256, seed);
    cfg.optim = AdamConfig::adamw(1e-4);
    cfg.schedule = Schedule::CosineRestarts { max: 1e-3, min: 1e-5, t0: steps.max(1), t_mult: 1 };
    cfg.clip_norm = Some(10.0);
    cfg.checkpoint_every = 500;
    cfg.val_every = 250;
    cfg.val_items = 2048;
    cfg
}

/// A fresh estimator for a phase scheme (parts, channels, part joints), its normalisation fitted on the
/// train split of `ds`.
pub fn build_model(
    ds: &Dataset, profile: &str, parts: usize, channels: usize, part_joints: &[Vec<usize>], context: usize,
    hidden: usize, seed: u64,
) -> (ContextPhase, Params) {
    let config = ContextPhaseConfig {
        profile: profile.to_string(),
        parts,
        channels,
        joints: crate::models::context_phase::joints_of(part_joints),
        context,
        hidden,
    };
    let mut p = Params::new();
    let est = ContextPhase::new(&mut p, config, &mut Rng::new(seed));
    p.set_weight_decay_prefix("context_phase.l", true);
    let all = stretches(ds, Split::Train, context, TRAIN_STRIDE);
    let step = (all.len() / NORM_SAMPLES).max(1);
    let d = est.config.input_dim();
    let picked: Vec<Stretch> = all.iter().step_by(step).copied().collect();
    let mut x = vec![0.0; picked.len() * d];
    for (i, st) in picked.iter().enumerate() {
        context_input(&est.config, &ds.frames(st.seq), &ds.rig, st.start, &mut x[i * d..(i + 1) * d]);
    }
    est.fit_normalization(&mut p, &x);
    (est, p)
}

/// Per context frame `k` (0 = first), `Σ |y_k - t_k| / Σ |t_k|` over `items`, where `estimate(stretch)` gives
/// the `(ctx, 2P)` phase vectors to judge and `t` the labels'.
pub fn phase_error(
    ds: &Dataset, labels: &PhaseLabels, ctx: usize, items: &[Stretch], mut estimate: impl FnMut(Stretch) -> Vec<f32>,
) -> Vec<f64> {
    let w = 2 * labels.width();
    let (mut err, mut norm) = (vec![0.0f64; ctx], vec![0.0f64; ctx]);
    let mut t = vec![0.0; ctx * w];
    for &st in items {
        target(ds, labels, ctx, st, &mut t);
        let y = estimate(st);
        for k in 0..ctx {
            let (yk, tk) = (&y[k * w..(k + 1) * w], &t[k * w..(k + 1) * w]);
            err[k] += yk.iter().zip(tk).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>().sqrt();
            norm[k] += tk.iter().map(|b| (*b as f64).powi(2)).sum::<f64>().sqrt();
        }
    }
    err.iter().zip(&norm).map(|(e, n)| if *n > 0.0 { e / n } else { 0.0 }).collect()
}

/// The phase autoencoder's own phase vectors `(ctx, 2P)` of a stretch from the frames up to its last one
/// (each window reflected at the last context frame; up to half a window of frames before the stretch are
/// read when the sequence has them): what a user could get from the autoencoder alone, for comparison.
pub fn pae_online_estimate(pae: &Pae, p: &Params, ds: &Dataset, ctx: usize, st: Stretch) -> Vec<f32> {
    let cfg = &pae.config;
    let half = cfg.window / 2;
    let full = ds.frames(st.seq);
    let lo = st.start.saturating_sub(half);
    let end = st.start + ctx;
    let j = full.joints;
    let seq = SeqFrames::new(end, j, &full.pos[..end * j * 3], &full.rot[..end * j * 4]);
    let facings = features::frame_facings(&seq, &ds.rig);
    let n = end - lo;
    let inputs: Vec<Vec<f32>> = cfg
        .part_joints
        .iter()
        .map(|jt| {
            let mut out = vec![0.0; jt.len() * cfg.input.per_joint() * n];
            features::part_inputs(&seq, &ds.rig, &facings, jt, cfg.input, lo, n, &mut out);
            out
        })
        .collect();
    let labels = pae.label_frames(p, &inputs, n, st.start - lo..end - lo, &mut Vec::new());
    let (parts, m) = (labels.amp.len(), cfg.channels);
    let w = parts * m;
    let (mut a, mut s) = (vec![0.0f32; w], vec![0.0f32; w]);
    let mut out = vec![0.0f32; ctx * 2 * w];
    for t in 0..ctx {
        for k in 0..parts {
            a[k * m..(k + 1) * m].copy_from_slice(&labels.amp[k][t * m..(t + 1) * m]);
            s[k * m..(k + 1) * m].copy_from_slice(&labels.shift[k][t * m..(t + 1) * m]);
        }
        phase_vector(&a, &s, &mut out[t * 2 * w..(t + 1) * 2 * w]);
    }
    out
}
