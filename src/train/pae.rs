//! Stage 0: train the body-part phase autoencoder on a dataset cache, and label every frame with it.
//!
//! Data: the cache's `pae` windows (61 frames, step `--pae-step`), train split for training, test split for
//! the validation loss; each part's input is `features::part_inputs` (velocities or pos/vel/rot, per the
//! cache's `Settings::pae_input`) with each channel's window mean subtracted. Inputs are computed once up
//! front (one facing pass per sequence).
//!
//! Optimiser (METHOD §4.1): AdamW, lr 1e-3, decoupled weight decay 1e-4 on every trainable slot, batch 32,
//! cosine warm restarts with t_mult 2. RSMT's period is 10 epochs over up to 500 epochs; our budget is
//! ~10 minutes per model, so the first period is `steps / 3` and the run ends exactly where the second cycle
//! ends (lr at its minimum), instead of stopping mid-cycle at a high learning rate. RSMT's scaling of the decay by
//! sqrt(batch / (epoch_size * period)) is not reproduced (a constant 1e-4; the decay matters little at this
//! length).
//!
//! Batch norm with 2 threads: each worker normalises its half-batch; after each update the running
//! statistics absorb each worker's batch statistics in turn (two momentum-0.1 updates per step). Over MPI the
//! shards are the threads of every process, and each rank folds every shard's statistics in shard order
//! (`update_state`), so the running statistics too are those of one process with as many threads.

use std::sync::Arc;

use rayon::prelude::*;

use crate::data::features::{self, PaeInput};
use crate::data::phase_labels::{wrapped_frequency, PhaseLabels, PhaseLabelsMeta};
use crate::data::{Dataset, Split, Window, WindowKind};
use crate::models::pae::{Pae, PaeConfig, PartCache};
use crate::nn::loss::mse;
use crate::nn::Mode;
use crate::optim::{AdamConfig, Schedule};
use crate::params::{Grads, Params};
use crate::rng::Rng;
use crate::train::common::{Loss, Model, StepInfo, TrainConfig};

/// The phase-autoencoder inputs of a set of windows, per part `(W, C_k, T)`, window means subtracted.
#[derive(Clone, Debug)]
pub struct PaeInputs {
    pub t: usize,
    pub c: Vec<usize>,
    pub windows: usize,
    pub parts: Vec<Vec<f32>>,
}

impl PaeInputs {
    /// Part k of window w: `(C_k, T)`.
    pub fn window(&self, k: usize, w: usize) -> &[f32] {
        let n = self.c[k] * self.t;
        &self.parts[k][w * n..(w + 1) * n]
    }
}

/// Every window's per-part inputs (rayon over sequences; the result does not depend on the thread count).
pub fn window_inputs(ds: &Dataset, windows: &[Window], joints: &[Vec<usize>], mode: PaeInput) -> PaeInputs {
    let t = windows.first().map_or(crate::data::window::PAE_LEN, |w| w.len as usize);
    let c: Vec<usize> = joints.iter().map(|j| j.len() * mode.per_joint()).collect();
    // Windows grouped by sequence, keeping their order.
    let mut by_seq: std::collections::BTreeMap<u32, Vec<usize>> = Default::default();
    for (i, w) in windows.iter().enumerate() {
        by_seq.entry(w.seq).or_default().push(i);
    }
    let groups: Vec<(u32, Vec<usize>)> = by_seq.into_iter().collect();
    let per_group: Vec<Vec<(usize, Vec<Vec<f32>>)>> = groups
        .par_iter()
        .map(|(seq, idx)| {
            let frames = ds.frames(*seq as usize);
            let facings = features::frame_facings(&frames, &ds.rig);
            idx.iter()
                .map(|&i| {
                    let w = &windows[i];
                    let xs = joints
                        .iter()
                        .zip(&c)
                        .map(|(j, &ck)| {
                            let mut out = vec![0.0; ck * t];
                            features::part_inputs(&frames, &ds.rig, &facings, j, mode, w.start as usize, t, &mut out);
                            Pae::prepare_input(&mut out, t);
                            out
                        })
                        .collect();
                    (i, xs)
                })
                .collect()
        })
        .collect();
    let mut slots: Vec<Option<Vec<Vec<f32>>>> = vec![None; windows.len()];
    for (i, xs) in per_group.into_iter().flatten() {
        slots[i] = Some(xs);
    }
    let mut parts: Vec<Vec<f32>> = c.iter().map(|&ck| Vec::with_capacity(ck * t * windows.len())).collect();
    for xs in slots.into_iter().flatten() {
        for (k, x) in xs.into_iter().enumerate() {
            parts[k].extend_from_slice(&x);
        }
    }
    PaeInputs { t, c, windows: windows.len(), parts }
}

/// The model config for `parts` parts of a dataset.
pub fn config_for(ds: &Dataset, parts: usize, channels: usize) -> Result<PaeConfig, String> {
    let scheme = ds.parts.get(&parts.to_string()).ok_or_else(|| {
        format!(
            "the dataset has no {parts}-part scheme (it has {:?}); use --parts 1, 2 or 5",
            ds.parts.keys().collect::<Vec<_>>()
        )
    })?;
    Ok(PaeConfig {
        profile: ds.profile.clone(),
        parts,
        part_names: scheme.iter().map(|p| p.name.clone()).collect(),
        part_joints: scheme.iter().map(|p| p.joints.clone()).collect(),
        channels,
        window: crate::data::window::PAE_LEN,
        fps: ds.settings.fps as f32,
        input: ds.settings.pae_input,
    })
}

/// The training worker (one per thread).
#[derive(Clone)]
pub struct PaeWorker {
    pub pae: Arc<Pae>,
    pub train: Arc<PaeInputs>,
    pub val: Arc<PaeInputs>,
    caches: Vec<PartCache>,
    x: Vec<f32>,
    dout: Vec<f32>,
    /// `"mse_<part>"`, one per part (leaked once per run: a handful of short strings).
    term_names: Vec<&'static str>,
}

impl PaeWorker {
    pub fn new(pae: Arc<Pae>, train: Arc<PaeInputs>, val: Arc<PaeInputs>) -> Self {
        let term_names = pae.parts.iter().map(|p| &*Box::leak(format!("mse_{}", p.name).into_boxed_str())).collect();
        let caches = vec![PartCache::default(); pae.parts.len()];
        PaeWorker { pae, train, val, caches, x: Vec::new(), dout: Vec::new(), term_names }
    }

    /// Mean over parts of each part's MSE; gradients into `g` when given (Train mode), else Eval.
    fn loss(&mut self, p: &Params, mut g: Option<&mut Grads>, data_val: bool, items: &[usize]) -> Loss {
        let data = if data_val { Arc::clone(&self.val) } else { Arc::clone(&self.train) };
        let np = self.pae.parts.len() as f32;
        let mode = if g.is_some() { Mode::Train } else { Mode::Eval };
        let mut out = Loss::default();
        for (k, pt) in self.pae.parts.iter().enumerate() {
            self.x.clear();
            for &i in items {
                self.x.extend_from_slice(data.window(k, i));
            }
            let c = &mut self.caches[k];
            pt.forward(p, &self.x, items.len(), c, mode, true);
            self.dout.clear();
            let l = if let Some(g) = g.as_deref_mut() {
                self.dout.resize(self.x.len(), 0.0);
                let l = mse(&c.output, &self.x, 1.0 / np, &mut self.dout);
                pt.backward(p, g, c, &self.dout);
                l
            } else {
                mse(&c.output, &self.x, 1.0 / np, &mut [])
            };
            out.total += l as f64;
            out.terms.push((self.term_names[k], l as f64 * np as f64));
        }
        out
    }
}

impl Model for PaeWorker {
    fn train_len(&self) -> usize {
        self.train.windows
    }
    fn val_len(&self) -> usize {
        self.val.windows
    }
    fn batch_loss_and_grads(
        &mut self, p: &Params, g: &mut Grads, batch: &[usize], _rng: &mut Rng, _info: StepInfo,
    ) -> Loss {
        self.loss(p, Some(g), false, batch)
    }
    fn val_loss(&mut self, p: &Params, items: &[usize]) -> Loss {
        self.loss(p, None, true, items)
    }
    fn after_update(workers: &[Self], p: &mut Params) {
        for w in workers {
            for (pt, c) in w.pae.parts.iter().zip(&w.caches) {
                pt.update_running_stats(p, c);
            }
        }
    }
    fn update_state(&self) -> Vec<f32> {
        let mut out = Vec::new();
        for (pt, c) in self.pae.parts.iter().zip(&self.caches) {
            pt.running_stats_input(c, &mut out);
        }
        out
    }
    fn load_update_state(&mut self, state: &[f32]) {
        let mut rest = state;
        for (pt, c) in self.pae.parts.iter().zip(self.caches.iter_mut()) {
            rest = pt.load_running_stats_input(c, rest);
        }
    }
}

/// The training config of METHOD §4.1 scaled to `steps` (see the module docs).
pub fn default_train_config(steps: u64, seed: u64) -> TrainConfig {
    let mut cfg = TrainConfig::new(steps, 32, seed);
    cfg.optim = AdamConfig::adamw(1e-4);
    cfg.schedule = Schedule::CosineRestarts { max: 1e-3, min: 1e-5, t0: (steps / 3).max(1), t_mult: 2 };
    cfg.clip_norm = Some(10.0);
    cfg.checkpoint_every = 200;
    cfg.val_every = 100;
    cfg.val_items = 512;
    cfg
}

/// Build the model, weights decayed as AdamW does (every trainable slot).
pub fn build_model(config: PaeConfig, seed: u64) -> (Pae, Params) {
    let mut p = Params::new();
    let mut rng = Rng::new(seed);
    let pae = Pae::new(&mut p, config, &mut rng);
    p.set_weight_decay_prefix("pae.", true);
    (pae, p)
}

/// Train and validation inputs of a dataset for a model config.
pub fn dataset_inputs(ds: &Dataset, config: &PaeConfig) -> (PaeInputs, PaeInputs) {
    let train: Vec<Window> = ds.windows_in(WindowKind::Pae, Split::Train).copied().collect();
    let val: Vec<Window> = ds.windows_in(WindowKind::Pae, Split::Test).copied().collect();
    (
        window_inputs(ds, &train, &config.part_joints, config.input),
        window_inputs(ds, &val, &config.part_joints, config.input),
    )
}

/// Label every frame of every sequence of `ds` (rayon over sequences, Eval mode: the result does not depend on
/// the thread count). Sequences shorter than a window are labelled too (reflected windows) and returned in
/// the second value (sequence indices) so the caller can report them.
pub fn label_dataset(pae: &Pae, p: &Params, ds: &Dataset, model_desc: &str) -> (PhaseLabels, Vec<usize>) {
    let cfg = &pae.config;
    let (np, m) = (pae.parts.len(), cfg.channels);
    let per_seq: Vec<crate::models::pae::SequenceLabels> = (0..ds.sequences.len())
        .into_par_iter()
        .map_init(Vec::new, |caches, s| {
            let frames = ds.frames(s);
            let facings = features::frame_facings(&frames, &ds.rig);
            let inputs: Vec<Vec<f32>> = cfg
                .part_joints
                .iter()
                .map(|j| {
                    let mut out = vec![0.0; j.len() * cfg.input.per_joint() * frames.frames];
                    features::part_inputs(&frames, &ds.rig, &facings, j, cfg.input, 0, frames.frames, &mut out);
                    out
                })
                .collect();
            pae.label_sequence(p, &inputs, frames.frames, caches)
        })
        .collect();
    let total: usize = ds.sequences.iter().map(|s| s.frames).sum();
    let width = np * m;
    let mut labels = PhaseLabels {
        meta: PhaseLabelsMeta {
            parts: cfg.parts,
            part_names: cfg.part_names.clone(),
            channels: m,
            fps: cfg.fps,
            frames: total,
            model: model_desc.to_string(),
        },
        amp: vec![0.0; total * width],
        freq: vec![0.0; total * width],
        shift: vec![0.0; total * width],
        offset: vec![0.0; total * width],
        dshift: vec![0.0; total * width],
    };
    let mut short = Vec::new();
    for (s, sl) in per_seq.iter().enumerate() {
        let seq = &ds.sequences[s];
        if seq.frames < cfg.window {
            short.push(s);
        }
        for t in 0..seq.frames {
            for k in 0..np {
                for c in 0..m {
                    let dst = (seq.offset + t) * width + k * m + c;
                    labels.amp[dst] = sl.amp[k][t * m + c];
                    labels.freq[dst] = sl.freq[k][t * m + c];
                    labels.shift[dst] = sl.shift[k][t * m + c];
                    labels.offset[dst] = sl.offset[k][t * m + c];
                }
            }
        }
        let r = seq.offset * width..(seq.offset + seq.frames) * width;
        let ds_seq = wrapped_frequency(&labels.shift[r.clone()], seq.frames, width, cfg.fps);
        labels.dshift[r].copy_from_slice(&ds_seq);
    }
    (labels, short)
}

// ---------------------------------------------------------------- one BVH file, and the figures of PAE.md

/// The per-frame phases of one BVH file (any file of the model's profile), featurised exactly as the dataset
/// featurises its clips (`data::build::clip_frames`).
#[derive(Clone, Debug)]
pub struct ClipPhases {
    pub frames: usize,
    pub fps: f32,
    pub part_names: Vec<String>,
    pub channels: usize,
    pub labels: crate::models::pae::SequenceLabels,
    /// `(frames, feet)` contact weights and the foot joint names (profile order).
    pub contacts: Vec<f32>,
    pub feet: Vec<String>,
    /// Per part `(C_k, frames)`: the model input over the whole clip (not window-centred).
    pub inputs: Vec<Vec<f32>>,
}

/// Label a BVH file with a model. Errors (unreadable file, other skeleton) are one-line messages.
pub fn clip_phases(pae: &Pae, p: &Params, path: &std::path::Path) -> Result<ClipPhases, String> {
    let cfg = &pae.config;
    let profile = crate::motion::profile::builtin(&cfg.profile)
        .ok_or_else(|| format!("the model is for profile {:?}, which this build does not know", cfg.profile))?;
    let clip = crate::motion::bvh::load(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let settings = crate::data::Settings { pae_input: cfg.input, fps: cfg.fps as f64, ..Default::default() };
    let cf =
        crate::data::build::clip_frames(&clip, &profile, &settings).map_err(|e| format!("{}: {e}", path.display()))?;
    let scheme = cf
        .parts
        .get(&cfg.parts.to_string())
        .ok_or_else(|| format!("profile {} has no {}-part scheme", cfg.profile, cfg.parts))?;
    if scheme.iter().map(|pi| &pi.joints).ne(cfg.part_joints.iter()) {
        return Err(format!("{}: its body parts do not match the model's (the profile changed since training); retrain or use a matching model", path.display()));
    }
    if cf.frames < 2 {
        return Err(format!("{} has {} frame(s); phases need at least 2", path.display(), cf.frames));
    }
    let joints = cf.skeleton.joints.len();
    let seq = features::SeqFrames::new(cf.frames, joints, &cf.pos, &cf.rot);
    let facings = features::frame_facings(&seq, &cf.rig);
    let inputs: Vec<Vec<f32>> = cfg
        .part_joints
        .iter()
        .map(|j| {
            let mut out = vec![0.0; j.len() * cfg.input.per_joint() * seq.frames];
            features::part_inputs(&seq, &cf.rig, &facings, j, cfg.input, 0, seq.frames, &mut out);
            out
        })
        .collect();
    let labels = pae.label_sequence(p, &inputs, seq.frames, &mut Vec::new());
    let feet = cf.rig.feet.iter().map(|&j| cf.skeleton.joints[j].clone()).collect();
    let frames = seq.frames;
    Ok(ClipPhases {
        frames,
        fps: cfg.fps,
        part_names: cfg.part_names.clone(),
        channels: cfg.channels,
        labels,
        contacts: cf.contacts,
        feet,
        inputs,
    })
}

/// Contact onsets per second of one foot joint: frames where its contact weight rises through 0.5, counted
/// between the first and last onset (so a clip's start and end do not bias it). `None` with fewer than two
/// onsets. Each foot touches down once per gait cycle, so this is the stride frequency.
pub fn contact_cadence(contacts: &[f32], feet: usize, foot: usize, fps: f32) -> Option<f32> {
    let frames = contacts.len() / feet;
    let on: Vec<usize> =
        (1..frames).filter(|&t| contacts[(t - 1) * feet + foot] < 0.5 && contacts[t * feet + foot] >= 0.5).collect();
    if on.len() < 2 {
        return None;
    }
    Some((on.len() - 1) as f32 * fps / (on[on.len() - 1] - on[0]) as f32)
}

/// A part's dominant channel (largest mean amplitude over the frames) and its median frequency (Hz).
pub fn dominant_frequency(ph: &ClipPhases, part: usize) -> (usize, f32) {
    let m = ph.channels;
    let a = &ph.labels.amp[part];
    let best = (0..m)
        .max_by(|&x, &y| {
            let mx: f32 = (0..ph.frames).map(|t| a[t * m + x]).sum();
            let my: f32 = (0..ph.frames).map(|t| a[t * m + y]).sum();
            mx.total_cmp(&my)
        })
        .unwrap_or(0);
    let mut f: Vec<f32> = (0..ph.frames).map(|t| ph.labels.freq[part][t * m + best]).collect();
    f.sort_by(f32::total_cmp);
    (best, f[f.len() / 2])
}

/// The fraction of frames (excluding the first and last half-window, where the windows are reflected) on
/// which the wrapped phase difference of `channel` has the sign of the majority: 1.0 means the phase only
/// advances (or only recedes), 0.5 means it oscillates.
pub fn advance_fraction(ph: &ClipPhases, part: usize, channel: usize, half_window: usize) -> f32 {
    let m = ph.channels;
    let s = &ph.labels.shift[part];
    let (lo, hi) = (half_window.max(1), ph.frames.saturating_sub(half_window));
    if hi <= lo {
        return f32::NAN;
    }
    let d: Vec<f32> =
        (lo..hi).map(|t| crate::data::phase_labels::wrap_half(s[t * m + channel] - s[(t - 1) * m + channel])).collect();
    let pos = d.iter().filter(|&&v| v > 0.0).count();
    pos.max(d.len() - pos) as f32 / d.len() as f32
}

/// Mean over frames of the summed channel amplitudes of a part.
pub fn mean_amplitude(ph: &ClipPhases, part: usize) -> f32 {
    ph.labels.amp[part].iter().sum::<f32>() / ph.frames as f32
}

/// Reconstruction MSE of the model on `inputs` (Eval mode) and of the trivial predictor (the window mean,
/// which after mean subtraction is 0, so its MSE is the mean square of the input), averaged over parts.
pub fn reconstruction_vs_mean(pae: &Pae, p: &Params, inputs: &PaeInputs) -> (f64, f64) {
    let mut caches = vec![PartCache::default(); pae.parts.len()];
    let (mut model, mut trivial) = (0.0f64, 0.0f64);
    const CHUNK: usize = 64;
    for (k, pt) in pae.parts.iter().enumerate() {
        let (mut sm, mut st) = (0.0f64, 0.0f64);
        let n = inputs.c[k] * inputs.t;
        for start in (0..inputs.windows).step_by(CHUNK) {
            let b = CHUNK.min(inputs.windows - start);
            let x = &inputs.parts[k][start * n..(start + b) * n];
            pt.forward(p, x, b, &mut caches[k], Mode::Eval, true);
            sm += caches[k].output.iter().zip(x).map(|(&y, &v)| ((y - v) as f64).powi(2)).sum::<f64>();
            st += x.iter().map(|&v| (v as f64).powi(2)).sum::<f64>();
        }
        let count = (inputs.windows * n).max(1) as f64;
        model += sm / count / pae.parts.len() as f64;
        trivial += st / count / pae.parts.len() as f64;
    }
    (model, trivial)
}
