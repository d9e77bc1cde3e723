//! Stage 2: train the motion sampler through the frozen BPMoE decoder (METHOD §4.3 "Training setup").
//!
//! * **Items** are style-homogeneous chunks: the train split's manifold windows (61 frames) grouped by style,
//!   shuffled with the run seed and cut into chunks of `chunk` windows (the remainder of a style is dropped).
//!   A step of `batch_size` items runs them on the loop's threads, so a step of 2 chunks of 16 = 32 windows.
//!   Within a chunk every window is one style, and each window takes the phase sequence of a *different*
//!   120-frame style clip of the same style (RSMT's shuffle within a style batch).
//! * **Transition length** per chunk: uniform integer in `[20, U]`, U going linearly from 20 to 40 over the
//!   first `curriculum_steps` steps (RSMT: 3 epochs), then `[20, 40]`. The 10 + L frames start at a random
//!   offset of the window.
//! * **Noise** ε ~ N(0, 0.5²) per window, drawn once per sequence from the worker's stream.
//! * **Phases** from the dataset's labels of the BPMoE's part scheme: Θ = (10A sin 2πS, 10A cos 2πS) per
//!   channel ([`phase_vector`], the same vectors the BPMoE's gate was trained on), targets Â = 10A (the
//!   length of each pair), F̂ = dS (Hz).
//! * **Style input** (`--style-input`): the phase sequence above (the ICCV method), or, for the paper's
//!   Table 3 ablation, RSMT's motion features of the same 120-frame clips (`models::style::motion_features`:
//!   per-frame-faced positions, velocities and 6D rotations of every non-root joint, z-scored with a mean per
//!   channel and one std per group fitted on the train split's style clips, [`SamplerData::style_norm`]).
//! * Optimiser: AMSGrad (0.5, 0.9), constant lr 1e-3, coupled weight decay 1e-4 on the style encoder's ≥2-D
//!   weights (the slots flagged by `Sampler::new`), gradient clip 1.0 ([`default_train_config`]).
//! * Validation: the test split's chunks at L = 30, no noise, fixed style clips.
//! * **Long transitions** (`--max-len` above 51, [`SamplerData::build_long`]; a departure from RSMT's
//!   20-40, for the ICCV tables' 120-160 frames): the 61-frame windows cannot hold them, so the train split
//!   is cut into *sources* of 10 + max_len frames (step 40, every sequence long enough), and each chunk's
//!   10 + L frames are a random crop of a source whose features are computed for the crop itself, faced at
//!   its last context frame as the evaluation windows are ([`crate::data::Dataset::window_features`]). A
//!   crop of a long source faced at the source's frame 9 would put a 160-frame transition's start metres
//!   from the facing origin, a state the evaluation never shows. The tta cap follows the length as RSMT
//!   derives it (context + max_len - 5, [`tta_cap_for`]), so the embedding still counts down the whole
//!   transition. Validation stays on the 61-frame windows at L = 30, comparable with the default runs.

use std::sync::Arc;

use crate::data::phase_labels::PhaseLabels;
use crate::data::window::{cut_windows, Window, WindowKind, MANIFOLD_LEN, MANIFOLD_STEP};
use crate::data::{Dataset, Split};
use crate::models::context_phase::ContextPhase;
use crate::models::moe::{Moe, MoeStepCache, PoseLayout};
use crate::models::sampler::moe_step::MoeStep;
use crate::models::sampler::{
    rollout_loss, LossWeights, PhaseTargets, Sampler, SamplerConfig, SeqCache, StepGrads, Transition,
};
use crate::models::style::{motion_channels, motion_features_with, MotionStyleNorm, StyleInput};
use crate::optim::{AdamConfig, Schedule};
use crate::params::{Grads, Params};
use crate::rng::Rng;
use crate::train::common::{Loss, Model, StepInfo, TrainConfig};

/// Minimum and maximum transition length of the curriculum.
pub const MIN_LEN: usize = 20;
pub const MAX_LEN: usize = 40;
/// Validation transition length.
pub const VAL_LEN: usize = 30;
/// The longest curriculum bound `--max-len` accepts (12 s at 30 fps; a step's cost grows with it).
pub const MAX_MAX_LEN: usize = 400;

/// RSMT's tta cap for a curriculum reaching `max_len` frames after `context` context frames:
/// `context + max_len - 5` (45 for 10 + 40), so the embedding distinguishes every frame of the longest
/// transition but its first five.
pub fn tta_cap_for(context: usize, max_len: usize) -> f32 {
    (context + max_len).saturating_sub(5) as f32
}

pub use crate::data::phase_labels::{phase_vector, AMPLITUDE_SCALE};

/// One window's per-frame data: states `(T, S)`, phases `(T, 2P)`, amplitudes and frequencies `(T, P)`.
#[derive(Clone, Debug)]
pub struct WindowData {
    pub states: Vec<f32>,
    pub phases: Vec<f32>,
    pub amps: Vec<f32>,
    pub freqs: Vec<f32>,
    pub frames: usize,
    /// Where the window's first frame is in the dataset (sequence and frame), for [`ContextPhases`].
    pub seq: u32,
    pub start: u32,
}

/// The context frames' phases as inference computes them: the context phase estimator
/// (`models::context_phase`) run on each chunk's own context frames, in place of the labels' phases of those
/// frames (which the autoencoder took from windows reaching 30 frames past the context). The transition's
/// phase targets stay the labels.
pub struct ContextPhases {
    pub ds: Arc<Dataset>,
    pub estimator: ContextPhase,
    pub params: Params,
}

impl std::fmt::Debug for ContextPhases {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ContextPhases").field("config", &self.estimator.config).finish_non_exhaustive()
    }
}

impl ContextPhases {
    /// Overwrites frames `0..ctx` of the `(T, B, 2P)` phases of batch row `bi` with the estimate from the
    /// context frames `start .. start + ctx` of sequence `seq`.
    fn fill(&self, seq: usize, start: usize, bi: usize, b: usize, phases: &mut [f32]) {
        let est = self.estimator.estimate(&self.params, &self.ds.frames(seq), &self.ds.rig, start);
        let w = self.estimator.config.phase_dim();
        for f in 0..self.estimator.config.context {
            phases[(f * b + bi) * w..(f * b + bi + 1) * w].copy_from_slice(&est[f * w..(f + 1) * w]);
        }
    }
}

/// Everything the workers share.
#[derive(Debug)]
pub struct SamplerData {
    pub train_chunks: Vec<Vec<usize>>,
    pub val_chunks: Vec<Vec<usize>>,
    pub windows: Vec<WindowData>,
    /// Per window, the style (index into `style_clips`).
    pub window_style: Vec<usize>,
    /// Per style, its clips' style-encoder inputs `(C, T_style - 1)` (frames 1..T of a 120-frame style
    /// window): phases (C = 2P) or normalised motion features (C = 12 (J - 1)).
    pub style_clips: Vec<Vec<Vec<f32>>>,
    pub style_frames: usize,
    /// What the style clips hold.
    pub style_input: StyleInput,
    /// The motion input's normalisation (fitted on these train clips); None for phases.
    pub style_norm: Option<MotionStyleNorm>,
    /// The curriculum's upper transition length ([`MAX_LEN`] unless built by [`SamplerData::build_long`]).
    pub max_len: usize,
    /// Long-transition training: `train_chunks` index these sources, not `windows`.
    pub long: Option<LongCrops>,
    /// The context frames' phases from the estimator (inference's), or `None`: the labels' (the reference
    /// protocol's, reading 30 frames past the context).
    pub context_phases: Option<ContextPhases>,
}

/// The train split as sources of `10 + max_len` frames, cropped per chunk at gather time (module docs).
pub struct LongCrops {
    ds: Arc<Dataset>,
    labels: Arc<PhaseLabels>,
    pose: PoseLayout,
    pub sources: Vec<Window>,
    /// Per source, its style.
    pub source_style: Vec<usize>,
}

impl std::fmt::Debug for LongCrops {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The dataset is hundreds of MiB of frames; its sources are what identifies the crops.
        f.debug_struct("LongCrops").field("sources", &self.sources.len()).finish_non_exhaustive()
    }
}

fn window_data(ds: &Dataset, pose: &PoseLayout, labels: &PhaseLabels, w: &Window) -> WindowData {
    let fl = ds.layout();
    let feats = ds.window_features(w);
    let (t, s, width) = (w.len as usize, pose.state_dim(), labels.width());
    let mut states = vec![0.0; t * s];
    for f in 0..t {
        pose.state_from_frame(&feats[f * fl.width()..(f + 1) * fl.width()], &fl, &mut states[f * s..(f + 1) * s]);
    }
    let base = ds.sequences[w.seq as usize].offset + w.start as usize;
    let r = base * width..(base + t) * width;
    let mut phases = vec![0.0; t * 2 * width];
    phase_vector(&labels.amp[r.clone()], &labels.shift[r.clone()], &mut phases);
    let amps = labels.amp[r.clone()].iter().map(|a| AMPLITUDE_SCALE * a).collect();
    WindowData { states, phases, amps, freqs: labels.dshift[r].to_vec(), frames: t, seq: w.seq, start: w.start }
}

/// Style clip phases as `(2P, T-1)` channel-major, frames 1..T (RSMT drops the first frame).
fn style_clip(ds: &Dataset, labels: &PhaseLabels, w: &Window) -> Vec<f32> {
    let width = labels.width();
    let t = w.len as usize;
    let base = ds.sequences[w.seq as usize].offset + w.start as usize;
    let mut th = vec![0.0; 2 * width];
    let mut out = vec![0.0; 2 * width * (t - 1)];
    for f in 1..t {
        let r = (base + f) * width..(base + f + 1) * width;
        phase_vector(&labels.amp[r.clone()], &labels.shift[r], &mut th);
        for (c, v) in th.iter().enumerate() {
            out[c * (t - 1) + f - 1] = *v;
        }
    }
    out
}

/// Raw motion features of a style window (`models::style::motion_features_with`), `(12 (J-1), T-1)`.
fn style_motion_clip(ds: &Dataset, w: &Window) -> Vec<f32> {
    let seq = ds.frames(w.seq as usize);
    let facings = crate::data::features::frame_facings(&seq, &ds.rig);
    motion_features_with(&seq, &ds.rig, &facings, w.start as usize, w.len as usize)
}

impl SamplerData {
    /// Windows, chunks and style clips (phase inputs) of a dataset with labels of the BPMoE's part scheme.
    pub fn build(
        ds: &Dataset, pose: &PoseLayout, labels: &PhaseLabels, chunk: usize, seed: u64,
    ) -> Result<Self, String> {
        Self::build_with_style(ds, pose, labels, chunk, seed, StyleInput::Phase)
    }

    /// [`SamplerData::build`] with the style encoder reading `style_input`.
    pub fn build_with_style(
        ds: &Dataset, pose: &PoseLayout, labels: &PhaseLabels, chunk: usize, seed: u64, style_input: StyleInput,
    ) -> Result<Self, String> {
        let n_styles = ds.clips.iter().map(|c| c.style + 1).max().unwrap_or(0);
        let mut style_clips = vec![Vec::new(); n_styles];
        let mut style_frames = 0;
        for w in ds.windows(WindowKind::Style) {
            if ds.split_of(w.seq as usize) == Split::Train {
                let clip = match style_input {
                    StyleInput::Phase => style_clip(ds, labels, w),
                    StyleInput::Motion => style_motion_clip(ds, w),
                };
                style_clips[ds.style_of(w.seq as usize)].push(clip);
                style_frames = w.len as usize - 1;
            }
        }
        let style_norm = match style_input {
            StyleInput::Phase => None,
            StyleInput::Motion => {
                let all: Vec<Vec<f32>> = style_clips.iter().flatten().cloned().collect();
                let norm = MotionStyleNorm::fit(&all, motion_channels(ds.joints()));
                style_clips.iter_mut().flatten().for_each(|c| norm.apply(c));
                Some(norm)
            }
        };
        if style_frames == 0 {
            return Err(
                "the dataset has no training style clips (120-frame windows); rebuild it with longer clips".into()
            );
        }
        let mut windows = Vec::new();
        let mut window_style = Vec::new();
        let chunks_of = |split: Split, windows: &mut Vec<WindowData>, window_style: &mut Vec<usize>| {
            let mut by_style: Vec<Vec<usize>> = vec![Vec::new(); n_styles];
            for w in ds.windows_in(WindowKind::Manifold, split) {
                let st = ds.style_of(w.seq as usize);
                if style_clips[st].is_empty() || (w.len as usize) < 10 + MAX_LEN {
                    continue;
                }
                by_style[st].push(windows.len());
                windows.push(window_data(ds, pose, labels, w));
                window_style.push(st);
            }
            let mut rng = Rng::new(seed ^ split as u64);
            let mut chunks = Vec::new();
            for mut v in by_style {
                rng.shuffle(&mut v);
                chunks.extend(v.chunks_exact(chunk).map(|c| c.to_vec()));
            }
            chunks
        };
        let train_chunks = chunks_of(Split::Train, &mut windows, &mut window_style);
        let val_chunks = chunks_of(Split::Test, &mut windows, &mut window_style);
        Ok(SamplerData {
            train_chunks,
            val_chunks,
            windows,
            window_style,
            style_clips,
            style_frames,
            style_input,
            style_norm,
            max_len: MAX_LEN,
            long: None,
            context_phases: None,
        })
    }

    /// [`SamplerData::build_with_style`] for a curriculum up to `max_len` frames. Up to 51 frames the
    /// 61-frame windows hold every transition, so this is the default data with another bound. Above that the train split becomes sources of 10 + max_len
    /// frames cropped per chunk (module docs); validation is unchanged.
    pub fn build_long(
        ds: Arc<Dataset>, pose: &PoseLayout, labels: Arc<PhaseLabels>, chunk: usize, seed: u64,
        style_input: StyleInput, max_len: usize,
    ) -> Result<Self, String> {
        if !(MIN_LEN..=MAX_MAX_LEN).contains(&max_len) {
            return Err(format!(
                "the curriculum's longest transition must be {MIN_LEN} to {MAX_MAX_LEN} frames; got {max_len}"
            ));
        }
        let mut data = Self::build_with_style(&ds, pose, &labels, chunk, seed, style_input)?;
        data.max_len = max_len;
        if 10 + max_len <= MANIFOLD_LEN {
            // Every 61-frame window holds the crop.
            return Ok(data);
        }
        let seq_frames: Vec<usize> = ds.sequences.iter().map(|s| s.frames).collect();
        let keep = |i: usize| ds.split_of(i) == Split::Train && !data.style_clips[ds.style_of(i)].is_empty();
        let sources = cut_windows(&seq_frames, 10 + max_len, MANIFOLD_STEP, keep);
        let source_style: Vec<usize> = sources.iter().map(|w| ds.style_of(w.seq as usize)).collect();
        let mut by_style: Vec<Vec<usize>> = vec![Vec::new(); data.style_clips.len()];
        for (i, &st) in source_style.iter().enumerate() {
            by_style[st].push(i);
        }
        // The same shuffle-and-chunk as the default train split, with its seed.
        let mut rng = Rng::new(seed ^ Split::Train as u64);
        data.train_chunks.clear();
        for mut v in by_style {
            rng.shuffle(&mut v);
            data.train_chunks.extend(v.chunks_exact(chunk).map(|c| c.to_vec()));
        }
        if data.train_chunks.is_empty() {
            return Err(format!(
                "no style has {chunk} stretches of {} frames in the train split; lower --max-len or --chunk",
                10 + max_len
            ));
        }
        // Drop the train windows no chunk reads any more (the validation ones stay, renumbered).
        let mut windows = Vec::new();
        let mut window_style = Vec::new();
        for c in data.val_chunks.iter_mut() {
            for i in c.iter_mut() {
                windows.push(data.windows[*i].clone());
                window_style.push(data.window_style[*i]);
                *i = windows.len() - 1;
            }
        }
        (data.windows, data.window_style) = (windows, window_style);
        data.long = Some(LongCrops { ds, labels, pose: pose.clone(), sources, source_style });
        Ok(data)
    }
}

/// The per-thread worker of the shared loop.
#[derive(Clone)]
pub struct SamplerWorker {
    pub sampler: Arc<Sampler>,
    pub moe: Arc<Moe>,
    pub moe_params: Arc<Params>,
    pub pose: Arc<PoseLayout>,
    pub data: Arc<SamplerData>,
    pub weights: LossWeights,
    pub curriculum_steps: u64,
    /// With a curriculum past [`MAX_LEN`]: the share of chunks whose length is drawn from above `MAX_LEN`
    /// (uniform in `(MAX_LEN, U]`), the others from RSMT's `[MIN_LEN, MAX_LEN]`, so a long curriculum still
    /// trains the short transitions as often as asked. `None`: uniform over `[MIN_LEN, U]`.
    pub long_share: Option<f32>,
    /// Draw one length per step, for every chunk of it, from a stream seeded by this seed and the step
    /// ([`SamplerWorker::step_len`]) instead of one per chunk from the worker's stream. Each worker runs one
    /// chunk and the step waits for the slowest, so with lengths of 20-160 frames per-chunk draws leave a
    /// core idle much of the time (measured: the first long fine-tune ran at 1.2 cores of 2). `None`: per chunk (RSMT's 20-40, every earlier run).
    pub length_per_step: Option<u64>,
    /// Train through the frozen decoder with its hip-rotation conditions detached
    /// (`models::sampler::moe_step`, "A detached hip rotation"): the hip rotation learns from its own targets.
    pub hip_rotation_detached: bool,
    seq: SeqCache<MoeStepCache>,
    dout: Vec<StepGrads>,
    moe_grads: Option<Grads>,
}

/// Buffers of one chunk's transition (time-major, T = context + L frames, B windows): what one sampler step
/// reads. The training loop gathers them from windows; `bench` draws them at random.
pub(crate) struct SamplerBatch {
    /// `(T, B, S)` GT states.
    pub states: Vec<f32>,
    /// `(T, B, 2P)` GT phases.
    pub phases: Vec<f32>,
    /// `(T, B, P)` phase targets: amplitudes and frequencies.
    pub amps: Vec<f32>,
    pub freqs: Vec<f32>,
    /// `(B, C_style * T_style)` style clips.
    pub style: Vec<f32>,
    /// `(B, 2E)` the noise.
    pub noise: Vec<f32>,
}

impl SamplerBatch {
    /// The transition of these `batch` windows at length `len` (style clips of `style_frames` frames).
    pub fn transition(&self, batch: usize, len: usize, style_frames: usize) -> Transition<'_> {
        Transition {
            batch,
            len,
            states: &self.states,
            phases: &self.phases,
            style: &self.style,
            style_frames,
            noise: &self.noise,
        }
    }

    pub fn targets(&self) -> PhaseTargets<'_> {
        PhaseTargets { amps: &self.amps, freqs: &self.freqs }
    }
}

/// Weights a chunk's rollout output gradients by its share `scale` of the batch, before its backward.
pub(crate) fn scale_output_grads(dout: &mut [StepGrads], scale: f32) {
    for d in dout.iter_mut() {
        for v in [&mut d.state_next, &mut d.phase_next, &mut d.head] {
            v.iter_mut().for_each(|x| *x *= scale);
        }
    }
}

impl SamplerWorker {
    pub fn new(
        sampler: Arc<Sampler>, moe: Arc<Moe>, mut moe_params: Arc<Params>, pose: Arc<PoseLayout>,
        data: Arc<SamplerData>, curriculum_steps: u64,
    ) -> Self {
        // The decoder is frozen: its weights are packed once, here (a copy if `moe_params` is shared).
        moe.decoder.prepack(Arc::make_mut(&mut moe_params));
        SamplerWorker {
            sampler,
            moe,
            moe_params,
            pose,
            data,
            weights: LossWeights::default(),
            curriculum_steps,
            long_share: None,
            length_per_step: None,
            hip_rotation_detached: false,
            seq: SeqCache::default(),
            dout: Vec::new(),
            moe_grads: None,
        }
    }

    /// The curriculum's upper bound at `step`.
    pub fn max_len_at(&self, step: u64) -> usize {
        let frac = if self.curriculum_steps == 0 { 1.0 } else { (step as f64 / self.curriculum_steps as f64).min(1.0) };
        MIN_LEN + ((self.data.max_len - MIN_LEN) as f64 * frac).round() as usize
    }

    /// A chunk's transition length under the curriculum bound `upper` (see [`SamplerWorker::long_share`]).
    pub fn draw_len(&self, upper: usize, rng: &mut Rng) -> usize {
        match self.long_share {
            Some(share) if upper > MAX_LEN => {
                if rng.uniform() < share {
                    MAX_LEN + 1 + rng.below(upper - MAX_LEN)
                } else {
                    MIN_LEN + rng.below(MAX_LEN - MIN_LEN + 1)
                }
            }
            _ => MIN_LEN + rng.below(upper - MIN_LEN + 1),
        }
    }

    /// With [`SamplerWorker::length_per_step`], the length every chunk of step `step` trains at: the same
    /// in every worker, and again on a resume. `None` without it.
    pub fn step_len(&self, upper: usize, step: u64) -> Option<usize> {
        let seed = self.length_per_step?;
        Some(self.draw_len(upper, &mut Rng::new(seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15))))
    }

    /// Time-major buffers of a chunk for length `len`; random offsets, style clips and noise from `rng`
    /// (`train`), or offset 0, the first other clip and zero noise (validation).
    fn gather(&self, chunk: &[usize], len: usize, rng: &mut Rng, train: bool) -> SamplerBatch {
        let cfg = &self.sampler.config;
        let (b, s, p, t) = (chunk.len(), cfg.state_dim, cfg.phase_channels(), cfg.context + len);
        let mut bt = SamplerBatch {
            states: vec![0.0; t * b * s],
            phases: vec![0.0; t * b * 2 * p],
            amps: vec![0.0; t * b * p],
            freqs: vec![0.0; t * b * p],
            style: Vec::with_capacity(b * cfg.style_channels * self.data.style_frames),
            noise: vec![0.0; b * self.sampler.noise_dim()],
        };
        for (bi, &wi) in chunk.iter().enumerate() {
            let crop;
            let (w, start, style) = match (&self.data.long, train) {
                (Some(long), true) => {
                    // A crop of a long source, its features computed for the crop itself (module docs).
                    let src = &long.sources[wi];
                    let off = rng.below(src.len as usize - t + 1) as u32;
                    let cw = Window { seq: src.seq, start: src.start + off, len: t as u32 };
                    crop = window_data(&long.ds, &long.pose, &long.labels, &cw);
                    (&crop, 0, long.source_style[wi])
                }
                _ => {
                    let w = &self.data.windows[wi];
                    (w, if train { rng.below(w.frames - t + 1) } else { 0 }, self.data.window_style[wi])
                }
            };
            for f in 0..t {
                let src = start + f;
                bt.states[(f * b + bi) * s..(f * b + bi + 1) * s].copy_from_slice(&w.states[src * s..(src + 1) * s]);
                bt.phases[(f * b + bi) * 2 * p..(f * b + bi + 1) * 2 * p]
                    .copy_from_slice(&w.phases[src * 2 * p..(src + 1) * 2 * p]);
                bt.amps[(f * b + bi) * p..(f * b + bi + 1) * p].copy_from_slice(&w.amps[src * p..(src + 1) * p]);
                bt.freqs[(f * b + bi) * p..(f * b + bi + 1) * p].copy_from_slice(&w.freqs[src * p..(src + 1) * p]);
            }
            if let Some(cp) = &self.data.context_phases {
                assert_eq!(cp.estimator.config.context, cfg.context, "the estimator's context is the sampler's");
                cp.fill(w.seq as usize, w.start as usize + start, bi, b, &mut bt.phases);
            }
            // Another clip of the same style (the shuffle within a style batch).
            let clips = &self.data.style_clips[style];
            let k = if train { rng.below(clips.len()) } else { (bi + 1) % clips.len() };
            bt.style.extend_from_slice(&clips[k]);
        }
        if train {
            bt.noise = self.sampler.draw_noise(b, rng);
        }
        bt
    }

    /// The `(T, B, S)` GT states a training step reads for train item `item` at transition length `len`
    /// (T = context + len), with the crop offsets drawn from `rng`: to inspect what the model is fed.
    pub fn train_states(&self, item: usize, len: usize, rng: &mut Rng) -> Vec<f32> {
        self.gather(&self.data.train_chunks[item], len, rng, true).states
    }

    /// Loss of one chunk, and (if `g`) its gradient accumulated with weight `scale`.
    fn chunk_loss(
        &mut self, p: &Params, g: Option<(&mut Grads, f32)>, chunk: &[usize], len: usize, rng: &mut Rng, train: bool,
    ) -> crate::models::sampler::LossParts {
        let bt = self.gather(chunk, len, rng, train);
        let tr = bt.transition(chunk.len(), len, self.data.style_frames);
        let mut dec = MoeStep::new(&self.moe.decoder, &self.pose);
        dec.hip_rotation_detached = self.hip_rotation_detached;
        self.sampler.rollout_forward(p, &dec, &self.moe_params, &tr, &mut self.seq);
        let gt = bt.targets();
        let lp = rollout_loss(&self.sampler.config, &dec.layout, &self.weights, &tr, &gt, &self.seq, &mut self.dout);
        if let Some((g, scale)) = g {
            scale_output_grads(&mut self.dout, scale);
            let mut gd = self.moe_grads.take().unwrap_or_else(|| self.moe_params.new_grads());
            self.sampler.rollout_backward(p, g, &dec, &self.moe_params, &mut gd, &mut self.seq, &self.dout);
            self.moe_grads = Some(gd);
        }
        lp
    }
}

fn to_loss(parts: &[(f64, crate::models::sampler::LossParts)]) -> Loss {
    let mut acc = [0.0f64; 9];
    for (w, lp) in parts {
        let v = [lp.pos, lp.rot, lp.last_pos, lp.last_rot, lp.phase, lp.amp, lp.freq, lp.phase_blend, lp.foot];
        for (a, x) in acc.iter_mut().zip(v) {
            *a += w * x;
        }
    }
    let names = ["pos", "rot", "last_pos", "last_rot", "phase", "amp", "freq", "phase_blend", "foot"];
    Loss { total: acc.iter().sum(), terms: names.iter().copied().zip(acc).collect() }
}

impl Model for SamplerWorker {
    fn train_len(&self) -> usize {
        self.data.train_chunks.len()
    }
    fn val_len(&self) -> usize {
        self.data.val_chunks.len()
    }
    fn batch_loss_and_grads(
        &mut self, p: &Params, g: &mut Grads, batch: &[usize], rng: &mut Rng, info: StepInfo,
    ) -> Loss {
        let upper = self.max_len_at(info.step);
        let scale = 1.0 / batch.len() as f32;
        let mut parts = Vec::new();
        let step_len = self.step_len(upper, info.step);
        for &item in batch {
            let len = step_len.unwrap_or_else(|| self.draw_len(upper, rng));
            let chunk = self.data.train_chunks[item].clone();
            parts.push((scale as f64, self.chunk_loss(p, Some((&mut *g, scale)), &chunk, len, rng, true)));
        }
        to_loss(&parts)
    }
    fn prepare_params(&self, p: &mut Params) {
        self.sampler.prepack(p);
    }
    fn val_loss(&mut self, p: &Params, items: &[usize]) -> Loss {
        let mut rng = Rng::new(0);
        let w = 1.0 / items.len().max(1) as f64;
        let parts: Vec<_> = items
            .iter()
            .map(|&i| {
                let chunk = self.data.val_chunks[i].clone();
                (w, self.chunk_loss(p, None, &chunk, VAL_LEN, &mut rng, false))
            })
            .collect();
        to_loss(&parts)
    }
}

/// The paper's optimiser and clip: AMSGrad (0.5, 0.9), lr 1e-3 constant, decay 1e-4 on flagged slots, clip 1.0.
pub fn default_train_config(steps: u64, seed: u64) -> TrainConfig {
    let mut cfg = TrainConfig::new(steps, 2, seed);
    cfg.optim = AdamConfig::paper();
    cfg.schedule = Schedule::Constant { lr: 1e-3 };
    cfg.clip_norm = Some(1.0);
    cfg.checkpoint_every = 100;
    cfg.val_every = 100;
    cfg.val_items = 16;
    cfg
}

/// The sampler config for a BPMoE (its state width, z and phase layout) by size name (`small`, `paper`).
pub fn config_for(
    size: &str, pose: &PoseLayout, part_channels: &[usize], z_dim: usize, fps: f32,
) -> Option<SamplerConfig> {
    match size {
        "small" => Some(SamplerConfig::small(pose.state_dim(), part_channels, z_dim, 1.0 / fps)),
        "paper" => Some(SamplerConfig::paper(pose.state_dim(), part_channels, z_dim, 1.0 / fps)),
        _ => None,
    }
}

/// `config` with its style encoder reading `input`: phases (2P channels, as built) or the motion features of
/// a skeleton of `joints` feature joints (12 (J - 1) channels).
pub fn with_style_input(mut config: SamplerConfig, input: StyleInput, joints: usize) -> SamplerConfig {
    config.style_input = input;
    config.style_channels = match input {
        StyleInput::Phase => 2 * config.phase_channels(),
        StyleInput::Motion => motion_channels(joints),
    };
    config
}

/// Build the sampler and its weights.
pub fn build_model(config: SamplerConfig, seed: u64) -> (Sampler, Params) {
    let mut p = Params::new();
    let s = Sampler::new(&mut p, config, &mut Rng::new(seed));
    (s, p)
}

/// A fine-tune's start: load the weights of an earlier sampler run (`path`: its output directory, whose
/// `model.safetensors`, else `checkpoint.safetensors`, is read, or one of those files) into `params`, built
/// for `config`. The earlier run's sampler config must equal `config` but for `tta_cap` (it follows the
/// curriculum's length, [`tta_cap_for`]) and `noise_std`, which have no weights; a `config` with the pace
/// input may start from a run without it, whose offset encoder then gets zero weights on the pace columns.
/// Only the weights carry over: the optimizer starts afresh, as does the step count. Returns the file read
/// and the step its weights were saved at. On any error `params` is unchanged.
pub fn warm_start(
    params: &mut Params, config: &SamplerConfig, path: &std::path::Path,
) -> Result<(std::path::PathBuf, Option<u64>), String> {
    let file = crate::models::moe::checkpoint_file(path)
        .map_err(|_| format!("{}: no model.safetensors or checkpoint.safetensors there; pass the output directory of an earlier `phasewise train sampler`", path.display()))?;
    let ck = crate::io::checkpoint::Checkpoint::open(&file).map_err(|e| format!("{}: {e}", file.display()))?;
    let saved_pace = serde_json::from_str::<serde_json::Value>(ck.config()).ok().is_some_and(|v| {
        let model = v.get("model").unwrap_or(&v);
        model.get("config").and_then(|c| c.get("pace_from")).and_then(|p| p.as_array()).is_some_and(|a| !a.is_empty())
    });
    if config.pace_from.is_empty() || saved_pace {
        load_sampler_weights(&ck, params, config).map_err(|e| format!("{}: {e}", file.display()))?;
        return Ok((file, ck.step()));
    }
    // A sampler without the pace input: load it as it was, then widen the offset encoder's first layer with
    // zero columns, so the fine-tune starts from exactly the earlier network's output.
    let plain = SamplerConfig { pace_from: Vec::new(), ..config.clone() };
    let (_, mut old) = build_model(plain.clone(), 0);
    load_sampler_weights(&ck, &mut old, &plain).map_err(|e| format!("{}: {e}", file.display()))?;
    let wide = "sampler.offset_enc.l1.w";
    let (od, sd) = (config.offset_dim(), config.state_dim);
    for (id, slot) in params.iter().map(|(i, sl)| (i, sl.clone())).collect::<Vec<_>>() {
        let from = old.id(&slot.name).ok_or_else(|| format!("{}: no slot {}", file.display(), slot.name))?;
        if slot.name == wide {
            let dst = params.value_mut(id);
            dst.fill(0.0);
            for (d, s) in dst.chunks_exact_mut(od).zip(old.value(from).chunks_exact(sd)) {
                d[..sd].copy_from_slice(s);
            }
        } else {
            params.value_mut(id).copy_from_slice(old.value(from));
        }
    }
    Ok((file, ck.step()))
}

/// [`warm_start`]'s check of the saved config against `config`, then the weights into `params`.
fn load_sampler_weights(
    ck: &crate::io::checkpoint::Checkpoint, params: &mut Params, config: &SamplerConfig,
) -> Result<(), String> {
    let ours = serde_json::to_value(config).map_err(|e| e.to_string())?;
    let check = |saved: &str| -> Result<(), String> {
        let v: serde_json::Value = serde_json::from_str(saved).map_err(|e| format!("its config is not JSON ({e})"))?;
        let model = v.get("model").unwrap_or(&v);
        if model.get("kind").and_then(|k| k.as_str()) != Some("sampler") {
            return Err("it is not a sampler checkpoint; pass the output of `phasewise train sampler`".into());
        }
        let strip = |c: &serde_json::Value| {
            let mut c = c.clone();
            // Neither shapes a weight: the tta cap follows --max-len, and the noise's scale is a training
            // setting (and a seeded inference's), which a fine-tune may change.
            if let Some(o) = c.as_object_mut() {
                o.remove("tta_cap");
                o.remove("noise_std");
            }
            c
        };
        let theirs = model.get("config").ok_or("its config has no sampler config")?;
        if strip(theirs) != strip(&ours) {
            let mut diffs = Vec::new();
            for (k, a) in ours.as_object().into_iter().flatten() {
                if k != "tta_cap" && k != "noise_std" && theirs.get(k) != Some(a) {
                    diffs.push(k.clone());
                }
            }
            // Keys only the earlier run has (an option this run leaves off, such as the pace input).
            for k in theirs.as_object().into_iter().flatten().map(|(k, _)| k) {
                if ours.get(k).is_none() {
                    diffs.push(k.clone());
                }
            }
            return Err(format!(
                "its sampler differs from this run's in {}; fine-tune with the same --config, --style-input and \
                 BPMoE part scheme as the earlier run",
                if diffs.is_empty() { "its settings".to_string() } else { diffs.join(", ") }
            ));
        }
        Ok(())
    };
    ck.load_into(params, check).map(|_| ()).map_err(|e| e.to_string())
}
