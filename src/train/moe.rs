//! Stage 1: training the BPMoE on dataset windows with the shared loop ([`super::common`]).
//!
//! * **Items and batches.** Items are the train split's manifold windows (61 frames, METHOD §3.4). Every batch
//!   holds windows of ONE style (METHOD §4.2): the shared loop hands each worker a chunk of a random
//!   permutation; this model draws the step's style from the step number and the run seed (identical on all
//!   workers, with probability proportional to the style's window count) and maps each item index `i` to
//!   window `i mod n_style` of that style, so the loop's permutation serves as the random draw (with
//!   replacement) and an epoch is still `train windows / batch` steps.
//! * **Rollout.** A random 25-frame sub-window (start drawn from the worker's RNG) in its own facing frame
//!   (`data::features`, facing at frame 9), GT hip and phases, the model's own poses (see
//!   [`crate::models::moe::rollout`]); the contact term is on from the second epoch (weight 0.1); "regularise
//!   pose" on 10% of steps (drawn from the step number) and always in validation.
//! * **Validation.** The test split's manifold windows, sub-window at a fixed offset, fixed noise per item.
//! * **Phases.** The gate's phase vectors come from the phase autoencoder's labels in the cache
//!   ([`PhaseSource::from_dataset`], [`phase_vector`]); a cache without labels for the scheme gets a
//!   stand-in of zeros (the gate then sees only z) and the run says so.
//! * **Normalisation.** State mean/std and the output scale are measured on up to 512 train windows before
//!   training (stored in the model's buffer slots, so they are saved with the weights).

use std::sync::Arc;

use crate::data::features::FrameLayout;
use crate::data::{Dataset, Split, Window, WindowKind};
use crate::models::moe::rollout::{contact_count, LossSettings, Rollout, RolloutData};
use crate::models::moe::{Moe, MoeCheckpointConfig, MoeConfig, PoseLayout, CHECKPOINT_KIND, HIP_NEXT_DIM};
use crate::params::{Grads, Params};
use crate::rng::Rng;

use super::common::{Loss, Model, StepInfo};

/// Frames of one training rollout (METHOD §4.2).
pub const ROLLOUT_FRAMES: usize = 25;
/// Fraction of training steps with "regularise pose".
pub const REGULARIZE_FRACTION: f32 = 0.1;

pub use crate::data::phase_labels::{phase_vector, AMPLITUDE_SCALE};

/// Where the per-frame phases come from.
#[derive(Clone, Debug)]
pub enum PhaseSource {
    /// The stand-in when the cache has no labels for the scheme: all zeros (the gate then sees only z).
    Zeros { dim: usize },
    /// The phase autoencoder's labels (`data::phase_labels`): phase vectors `(N, 2 P m)` for every frame of
    /// the frame arrays.
    Labels { dim: usize, vectors: Vec<f32> },
}

impl PhaseSource {
    /// Labels of the `parts` scheme from the cache, else the zero stand-in of `2 * parts * channels` dims.
    pub fn from_dataset(ds: &Dataset, parts: usize, standin_channels: usize) -> Result<Self, String> {
        match crate::data::phase_labels::PhaseLabels::load(ds, parts)? {
            None => Ok(PhaseSource::Zeros { dim: 2 * parts * standin_channels }),
            Some(l) => {
                let w = l.width();
                let mut vectors = vec![0.0; l.meta.frames * 2 * w];
                for n in 0..l.meta.frames {
                    phase_vector(
                        &l.amp[n * w..(n + 1) * w],
                        &l.shift[n * w..(n + 1) * w],
                        &mut vectors[n * 2 * w..(n + 1) * 2 * w],
                    );
                }
                Ok(PhaseSource::Labels { dim: 2 * w, vectors })
            }
        }
    }

    pub fn dim(&self) -> usize {
        match self {
            PhaseSource::Zeros { dim } | PhaseSource::Labels { dim, .. } => *dim,
        }
    }

    pub fn is_standin(&self) -> bool {
        matches!(self, PhaseSource::Zeros { .. })
    }

    /// Phases of frames `[start, start+len)` of sequence `seq` into `out (len, P)`.
    pub fn fill(&self, ds: &Dataset, seq: usize, start: usize, len: usize, out: &mut [f32]) {
        match self {
            PhaseSource::Zeros { .. } => out.fill(0.0),
            PhaseSource::Labels { dim, vectors } => {
                let o = ds.sequences[seq].offset + start;
                out.copy_from_slice(&vectors[o * dim..(o + len) * dim]);
            }
        }
    }
}

/// Everything the workers share (read-only).
pub struct MoeData {
    pub ds: Dataset,
    pub layout: PoseLayout,
    pub phases: PhaseSource,
    pub train: Vec<Window>,
    pub val: Vec<Window>,
    /// Train window indices grouped by style, and each group's style id.
    pub by_style: Vec<(usize, Vec<usize>)>,
}

impl MoeData {
    pub fn new(ds: Dataset, layout: PoseLayout, phases: PhaseSource) -> Self {
        let train: Vec<Window> = ds.windows_in(WindowKind::Manifold, Split::Train).copied().collect();
        let val: Vec<Window> = ds.windows_in(WindowKind::Manifold, Split::Test).copied().collect();
        let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for (i, w) in train.iter().enumerate() {
            groups.entry(ds.style_of(w.seq as usize)).or_default().push(i);
        }
        MoeData { ds, layout, phases, train, val, by_style: groups.into_iter().collect() }
    }

    fn frame_layout(&self) -> FrameLayout {
        self.ds.layout()
    }

    /// The style group of a step: drawn ∝ group size from `(seed, step)`.
    pub fn style_group(&self, seed: u64, step: u64) -> usize {
        let total: usize = self.by_style.iter().map(|g| g.1.len()).sum();
        let mut r = Rng::new(seed ^ 0xB1E5_u64.wrapping_mul(step + 1)).below(total.max(1));
        for (k, g) in self.by_style.iter().enumerate() {
            if r < g.1.len() {
                return k;
            }
            r -= g.1.len();
        }
        0
    }

    /// Append sample `bi` of a rollout batch from window `w` at sub-window offset `off`.
    fn fill_sample(
        &self, w: &Window, off: usize, frames: usize, bi: usize, batch: usize, eps_rng: &mut Rng, cfg: &MoeConfig,
        d: &mut RolloutData,
    ) {
        let sub = Window { seq: w.seq, start: w.start + off as u32, len: frames as u32 };
        let feats = self.ds.window_features(&sub);
        let fl = self.frame_layout();
        let (l, s, jn, f_n, pd) =
            (&self.layout, self.layout.state_dim(), self.layout.joints, self.layout.feet.len(), cfg.phase_dim);
        let mut ph = vec![0.0; frames * pd];
        self.phases.fill(&self.ds, w.seq as usize, sub.start as usize, frames, &mut ph);
        for t in 0..frames {
            let row = &feats[t * fl.width()..(t + 1) * fl.width()];
            let st = &mut d.gt_states[(t * batch + bi) * s..(t * batch + bi + 1) * s];
            l.state_from_frame(row, &fl, st);
            let mut h = [0.0; HIP_NEXT_DIM];
            l.hip_of_state(st, &mut h);
            d.hip[(t * batch + bi) * HIP_NEXT_DIM..(t * batch + bi + 1) * HIP_NEXT_DIM].copy_from_slice(&h);
            d.gt_pos[(t * batch + bi) * jn * 3..(t * batch + bi + 1) * jn * 3]
                .copy_from_slice(l.positions_from_frame(row, &fl));
            // Contacts of the layout's feet: the rig's feet are the same joints in the same order.
            let c = &row[fl.contacts()];
            d.contacts[(t * batch + bi) * f_n..(t * batch + bi + 1) * f_n].copy_from_slice(&c[..f_n]);
            d.phases[(t * batch + bi) * pd..(t * batch + bi + 1) * pd].copy_from_slice(&ph[t * pd..(t + 1) * pd]);
        }
        let clip = self.ds.sequences[w.seq as usize].clip;
        let off_cm: Vec<f32> = self.ds.clips[clip].offsets_cm.iter().flatten().copied().collect();
        d.offsets[bi * jn * 3..(bi + 1) * jn * 3].copy_from_slice(&off_cm);
        for t in 0..frames - 1 {
            for k in 0..cfg.z_dim {
                d.eps[(t * batch + bi) * cfg.z_dim + k] = eps_rng.normal();
            }
        }
    }

    /// A rollout batch from `(window, sub-window offset)` pairs; noise from `rng`.
    pub fn batch(&self, items: &[(Window, usize)], frames: usize, cfg: &MoeConfig, rng: &mut Rng) -> RolloutData {
        let (b, s, jn, f_n) = (items.len(), self.layout.state_dim(), self.layout.joints, self.layout.feet.len());
        let mut d = RolloutData {
            frames,
            batch: b,
            gt_states: vec![0.0; frames * b * s],
            gt_pos: vec![0.0; frames * b * jn * 3],
            phases: vec![0.0; frames * b * cfg.phase_dim],
            contacts: vec![0.0; frames * b * f_n],
            offsets: vec![0.0; b * jn * 3],
            eps: vec![0.0; (frames - 1) * b * cfg.z_dim],
            hip: vec![0.0; frames * b * HIP_NEXT_DIM],
            state0: Vec::new(),
            targets: Vec::new(),
        };
        for (bi, (w, off)) in items.iter().enumerate() {
            self.fill_sample(w, *off, frames, bi, b, rng, cfg, &mut d);
        }
        d
    }

    /// Fill the model's normalisation buffers from up to `max_windows` train windows (every 4th frame).
    pub fn fit_norm(&self, moe: &Moe, p: &mut Params, max_windows: usize) {
        let l = &self.layout;
        let (s, o, jp) = (l.state_dim(), l.out_dim(), l.jp());
        let fl = self.frame_layout();
        let (mut sum, mut sq, mut n) = (vec![0.0f64; s], vec![0.0f64; s], 0usize);
        let (mut osq, mut on) = (vec![0.0f64; o], 0usize);
        let step = (self.train.len() / max_windows.max(1)).max(1);
        let mut st = vec![0.0; s];
        let mut prev = vec![0.0; s];
        for w in self.train.iter().step_by(step).take(max_windows) {
            let feats = self.ds.window_features(w);
            for t in 0..w.len as usize {
                l.state_from_frame(&feats[t * fl.width()..(t + 1) * fl.width()], &fl, &mut st);
                for i in 0..s {
                    sum[i] += st[i] as f64;
                    sq[i] += (st[i] as f64).powi(2);
                }
                n += 1;
                if t > 0 {
                    for i in 0..3 * jp {
                        osq[i] += (st[l.vel().start + i] as f64).powi(2);
                    }
                    for i in 0..6 * l.joints {
                        osq[3 * jp + i] += ((st[l.rot().start + i] - prev[l.rot().start + i]) as f64).powi(2);
                    }
                    on += 1;
                }
                std::mem::swap(&mut st, &mut prev);
            }
        }
        let norm = moe.decoder.norm;
        if n > 0 {
            let mean: Vec<f32> = sum.iter().map(|v| (v / n as f64) as f32).collect();
            let std: Vec<f32> = (0..s)
                .map(|i| ((sq[i] / n as f64 - (sum[i] / n as f64).powi(2)).max(0.0).sqrt() as f32).max(1e-2))
                .collect();
            p.value_mut(norm.mean).copy_from_slice(&mean);
            p.value_mut(norm.std).copy_from_slice(&std);
        }
        if on > 0 {
            // RMS (not std): the outputs are increments, whose mean is part of what is predicted.
            let os: Vec<f32> = osq.iter().map(|v| ((v / on as f64).sqrt() as f32).max(1e-3)).collect();
            p.value_mut(norm.out_std).copy_from_slice(&os);
        }
    }
}

/// The worker the shared loop clones per thread.
#[derive(Clone)]
pub struct MoeTrainer {
    pub data: Arc<MoeData>,
    pub moe: Moe,
    pub cfg: MoeConfig,
    pub seed: u64,
    /// Rollout frames (25; tests use fewer).
    pub frames: usize,
    /// Validation windows used (the first ones of the test split).
    pub val_windows: usize,
    roll: Rollout,
}

impl MoeTrainer {
    pub fn new(data: Arc<MoeData>, moe: Moe, cfg: MoeConfig, seed: u64, frames: usize) -> Self {
        let val_windows = data.val.len();
        MoeTrainer { data, moe, cfg, seed, frames, val_windows, roll: Rollout::default() }
    }

    /// The JSON config stored in checkpoints (also read back by `load_moe`).
    pub fn checkpoint_config(&self, parts: usize) -> MoeCheckpointConfig {
        MoeCheckpointConfig {
            kind: CHECKPOINT_KIND.into(),
            config: self.cfg.clone(),
            layout: self.data.layout.clone(),
            parts,
        }
    }

    fn settings(&self, d: &RolloutData, contact: f32, regularize: bool) -> LossSettings {
        let f = self.data.layout.feet.len();
        LossSettings {
            total_batch: d.batch,
            contact_weight: contact,
            contact_count: contact_count(&d.contacts, d.frames, d.batch, f),
            regularize,
        }
    }

    fn terms(l: &crate::models::moe::rollout::RolloutLoss) -> Loss {
        Loss {
            total: l.total as f64,
            terms: vec![
                ("pos", l.pos as f64),
                ("rot", l.rot as f64),
                ("kl", l.kl as f64),
                ("contact", l.contact as f64),
            ],
        }
    }
}

impl Model for MoeTrainer {
    fn train_len(&self) -> usize {
        self.data.train.len()
    }

    fn val_len(&self) -> usize {
        self.val_windows.min(self.data.val.len())
    }

    fn prepare_params(&self, p: &mut Params) {
        for l in &self.moe.encoder.mlp.layers {
            l.prepack(p);
        }
        self.moe.decoder.prepack(p);
    }

    fn batch_loss_and_grads(
        &mut self, p: &Params, g: &mut Grads, batch: &[usize], rng: &mut Rng, info: StepInfo,
    ) -> Loss {
        let data = Arc::clone(&self.data);
        let group = &data.by_style[data.style_group(self.seed, info.step)].1;
        let span = crate::data::window::MANIFOLD_LEN.saturating_sub(self.frames) + 1;
        let items: Vec<(Window, usize)> = batch
            .iter()
            .map(|&i| {
                let w = data.train[group[i % group.len()]];
                (w, rng.below(span.min(w.len as usize - self.frames + 1)))
            })
            .collect();
        let d = data.batch(&items, self.frames, &self.cfg, rng);
        let contact = if info.epoch >= 1 { self.cfg.contact_weight } else { 0.0 };
        let regularize = Rng::new(self.seed ^ 0x4E6_u64.wrapping_mul(info.step + 7)).uniform() < REGULARIZE_FRACTION;
        let ls = self.settings(&d, contact, regularize);
        let l = self.roll.forward_backward(&self.moe, p, g, &data.layout, &self.cfg, &d, &ls, None);
        Self::terms(&l)
    }

    fn val_loss(&mut self, p: &Params, items: &[usize]) -> Loss {
        let data = Arc::clone(&self.data);
        let mut total = crate::models::moe::rollout::RolloutLoss::default();
        // Fixed sub-window (the middle) and noise per item, so the curve compares like with like.
        let chunk: Vec<(Window, usize)> = items
            .iter()
            .map(|&i| {
                let w = data.val[i];
                (w, (w.len as usize - self.frames) / 2)
            })
            .collect();
        let mut rng = Rng::new(0x5A1 ^ items.first().copied().unwrap_or(0) as u64);
        let d = data.batch(&chunk, self.frames, &self.cfg, &mut rng);
        let ls = self.settings(&d, self.cfg.contact_weight, true);
        total.add(&self.roll.forward(&self.moe, p, &data.layout, &self.cfg, &d, &ls));
        Self::terms(&total)
    }
}
