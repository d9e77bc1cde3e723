//! The test protocol: which windows are scored, with which style clip, on which test set (METHOD §5.4-5.6).
//!
//! * **Windows**: 10 context frames, L transition frames, the target (frame 10 + L), cut from ORIGINAL
//!   (not mirrored or time-scaled) sequences with the data module's eval windows (10 + L + 10 frames,
//!   step 40; the 10 future frames are not read beyond the target). The scored frames are the L frames
//!   strictly between the last context frame and the target (Harvey et al.); RSMT instead puts its target
//!   at frame 10 + L - 1 and scores it among its L frames.
//! * **Data**: a dataset cache (its `test` split = seen styles, its `unseen` split when built with
//!   `--holdout-style`) or a folder of BVH files of a profile, built on the fly without augmentation and
//!   used entirely as test data ([`load_data`]).
//! * **Style clips**: each window gets a 120-frame clip (cut at step 120 from original sequences) of the
//!   same style name, from `--style-data` or else from the same split of the same data, from a different
//!   source clip when one exists (RSMT: the first 120 frames of a test clip). The choice is seeded by
//!   (seed, sequence, start, L). A window whose style has no clip is dropped from every method (counted).
//! * **Part-modified sets** (the paper's Table 2): the seen windows, their style clip with the local
//!   rotations of some parts (both arms; the left arm; the right leg) replaced frame by frame by those of a
//!   120-frame clip of another style (seeded); positions follow through FK with the style clip's own bones.
//! * **Context phases** ([`ContextPhases`]): the phase vectors a model is given for its 10 context frames. The
//!   reference protocol (RSMT's `benchmarkStyle100_withStyle.py`) passes the dataset's phases, computed by the
//!   phase model over whole sequences, so each context frame's phase reads the 61-frame window centred on it,
//!   including up to 30 frames after the context: [`ContextPhases::Centered`] gives exactly the labels.
//!   [`ContextPhases::Online`], the default, reads nothing after the last context frame: the phases a user's
//!   inference computes (the bundle's context phase estimator over the 10 context frames). Each sample keeps the sequence's frames around its context for this ([`Sample::lead`]); they
//!   feed the phases only, never the poses a method is given.
//! * **L2P normalisation**: sigma per faced global position coordinate (J x 3) over every frame of every
//!   train manifold window (61 frames, step 40, augmentations included, as `norm.frame`), each window faced
//!   at its frame 9 as the features are ([`L2pNorm::fit`]).

use super::method::{Modification, StyleClip};
use super::pose::{Body, Pose};
use crate::data::build::{self, BuildError, BuildOptions};
use crate::data::features::{self, FacingFrame};
use crate::data::norm::NormAccumulator;
use crate::data::window::{self, WindowKind, EVAL_CONTEXT, STYLE_LEN, STYLE_STEP};
use crate::data::{CacheError, Dataset, PartInfo, Settings, Split};
use crate::motion::profile::{self, ProfileError};
use crate::rng::Rng;
use nalgebra::Vector3;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Cache(#[from] CacheError),
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error(transparent)]
    Profile(#[from] ProfileError),
    #[error("{path} does not exist; pass a dataset cache (phasewise data build) or a folder of BVH files")]
    Missing { path: String },
    #[error("{what}")]
    Mismatch { what: String },
}

/// A dataset cache, or a BVH folder built on the fly (no mirror, no time-scale crops) with every clip in
/// the test split. Returns the dataset and whether it came from a folder.
pub fn load_data(
    path: &Path, profile_name: &str, progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Dataset, bool), EvalError> {
    if path.is_dir() {
        let profile = profile::resolve(profile_name)?;
        let settings = Settings { mirror: false, time_scale: 0, ..Settings::default() };
        let opts = BuildOptions { folders: vec![path.to_path_buf()], profile, settings };
        let mut ds = build::build(&opts, &|p| progress(p.done, p.total))?;
        ds.assign_all(Split::Test);
        Ok((ds, true))
    } else if path.exists() {
        Ok((Dataset::load(path)?, false))
    } else {
        Err(EvalError::Missing { path: path.display().to_string() })
    }
}

/// The body of a dataset sequence: its clip's bone offsets and the floors of its GT foot joints.
pub fn sequence_body(ds: &Dataset, seq: usize) -> Body {
    let clip = &ds.clips[ds.sequences[seq].clip];
    let floors = features::foot_floors(&ds.frames(seq), &ds.rig.feet, &ds.settings.contacts);
    Body::new(
        ds.skeleton.parents.clone(),
        clip.offsets_cm.iter().map(|o| Vector3::new(o[0] as f64, o[1] as f64, o[2] as f64)).collect(),
        ds.rig.clone(),
        floors,
    )
}

/// 1 / sigma of the faced global positions (J x 3), and where sigma came from.
#[derive(Clone, Debug, PartialEq)]
pub struct L2pNorm {
    pub inv_std: Vec<f64>,
    pub source: String,
}

impl L2pNorm {
    /// Fitted on the windows of `kind` in `split` of `ds`; None when there is no such window.
    pub fn fit(ds: &Dataset, kind: WindowKind, split: Split, source: &str) -> Option<L2pNorm> {
        let j_n = ds.joints();
        let mut acc = NormAccumulator::new(j_n * 3);
        let mut row = vec![0.0f32; j_n * 3];
        for w in ds.windows_in(kind, split) {
            let facing = ds.window_facing(w);
            let frames = ds.frames(w.seq as usize);
            for t in w.start as usize..(w.start + w.len) as usize {
                for j in 0..j_n {
                    let p = facing.pos(&frames.pos(t, j));
                    row[3 * j..3 * j + 3].copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
                }
                acc.add_row(&row);
            }
        }
        (acc.count() > 0).then(|| L2pNorm {
            inv_std: acc.finish().std.iter().map(|&s| 1.0 / f64::from(s)).collect(),
            source: format!("{source}: {} frames of {} {} windows", acc.count(), split.label(), kind.label()),
        })
    }
}

/// Which frames the phases of a sample's context frames are computed from (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ContextPhases {
    /// The reference protocol's: the sequence's labels, each context frame's phase from the window centred
    /// on it (up to 30 frames after the context are read, for the phases only).
    Centered,
    /// The default, a user's: only the 10 context frames (nothing after the last context frame is read).
    #[default]
    Online,
}

impl ContextPhases {
    pub fn label(self) -> &'static str {
        match self {
            ContextPhases::Centered => "centered",
            ContextPhases::Online => "online",
        }
    }
}

/// Frames of the sequence the centred context phases may read on each side of the context: half the phase
/// autoencoder's 61-frame window.
pub const LEAD_FRAMES: usize = 30;

/// One scored window.
#[derive(Clone, Debug)]
pub struct Sample {
    pub seq: usize,
    pub start: usize,
    pub length: usize,
    pub clip: String,
    pub style: String,
    pub body: Arc<Body>,
    /// 10 + L + 1 poses: context (0..=9), transition (10..10+L), target (10 + L).
    pub poses: Arc<[Pose]>,
    /// The GT window's facing (frame 9), applied to prediction and GT alike before scoring.
    pub facing: FacingFrame,
    pub style_clip: Arc<StyleClip>,
    /// The sequence's frames from up to [`LEAD_FRAMES`] before the first context frame to up to
    /// [`LEAD_FRAMES`] after the last (clipped to the sequence), for [`ContextPhases::Centered`]; and the index
    /// of the last context frame (window frame 9) in them.
    pub lead: Arc<[Pose]>,
    pub lead_last: usize,
}

impl Sample {
    pub fn context(&self) -> &[Pose] {
        &self.poses[..EVAL_CONTEXT]
    }
    pub fn truth(&self) -> &[Pose] {
        &self.poses[EVAL_CONTEXT..EVAL_CONTEXT + self.length]
    }
    pub fn target(&self) -> &Pose {
        &self.poses[EVAL_CONTEXT + self.length]
    }
    /// What a method's query gets to label its context phases from under `mode` (None: only the context).
    pub fn lead_for(&self, mode: ContextPhases) -> Option<(&[Pose], usize)> {
        (mode == ContextPhases::Centered).then(|| (&self.lead[..], self.lead_last))
    }
}

/// One test set: its samples per transition length.
#[derive(Clone, Debug)]
pub struct TestSet {
    pub name: String,
    pub description: String,
    pub samples: BTreeMap<usize, Vec<Sample>>,
    /// Windows per length left out because no style clip of their style exists.
    pub dropped: BTreeMap<usize, usize>,
    /// The context phases the methods are given on this set.
    pub context_phases: ContextPhases,
}

/// The part-modified sets: (set name, parts of the 5-part scheme replaced, description).
pub const MODIFIED_SETS: [(&str, &[&str], &str); 3] = [
    ("mod_arms", &["left_arm", "right_arm"], "style clip's both arms from another style"),
    ("mod_left_arm", &["left_arm"], "style clip's left arm from another style"),
    ("mod_right_leg", &["right_leg"], "style clip's right leg from another style"),
];

/// A 120-frame style window of some sequence.
#[derive(Clone, Debug)]
struct StyleWindow {
    seq: usize,
    start: usize,
    style: String,
    clip: usize,
}

/// The style clips one test set draws from.
pub struct StylePool<'a> {
    ds: &'a Dataset,
    windows: Vec<StyleWindow>,
    made: HashMap<usize, Arc<StyleClip>>,
}

impl<'a> StylePool<'a> {
    /// 120-frame windows at step 120 of the original sequences of `ds` in `split` (every split when None).
    pub fn new(ds: &'a Dataset, split: Option<Split>) -> StylePool<'a> {
        let frames: Vec<usize> = ds.sequences.iter().map(|s| s.frames).collect();
        let keep = |i: usize| !ds.sequences[i].augmented() && split.is_none_or(|s| ds.split_of(i) == s);
        let windows = window::cut_windows(&frames, STYLE_LEN, STYLE_STEP, keep)
            .into_iter()
            .map(|w| StyleWindow {
                seq: w.seq as usize,
                start: w.start as usize,
                style: ds.styles[ds.style_of(w.seq as usize)].clone(),
                clip: ds.sequences[w.seq as usize].clip,
            })
            .collect();
        StylePool { ds, windows, made: HashMap::new() }
    }

    pub fn len(&self) -> usize {
        self.windows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.windows.is_empty()
    }

    fn clip(&mut self, i: usize) -> Arc<StyleClip> {
        let ds = self.ds;
        let w = &self.windows[i];
        self.made
            .entry(i)
            .or_insert_with(|| {
                let body = sequence_body(ds, w.seq);
                let frames = ds.frames(w.seq);
                let poses = (w.start..w.start + STYLE_LEN).map(|t| body.pose_at(&frames, t)).collect();
                Arc::new(StyleClip {
                    style: w.style.clone(),
                    clip: ds.clips[w.clip].name.clone(),
                    start: w.start,
                    body,
                    poses,
                    modified: None,
                })
            })
            .clone()
    }

    /// A clip of `style`, from another source clip than `avoid_clip` (a clip path) when possible.
    pub fn pick(&mut self, style: &str, avoid_clip: &str, rng: &mut Rng) -> Option<Arc<StyleClip>> {
        let same: Vec<usize> = (0..self.windows.len()).filter(|&i| self.windows[i].style == style).collect();
        let other: Vec<usize> =
            same.iter().copied().filter(|&i| self.ds.clips[self.windows[i].clip].path != avoid_clip).collect();
        let from = if other.is_empty() { same } else { other };
        (!from.is_empty()).then(|| self.clip(from[rng.below(from.len())]))
    }

    /// `base` with the local rotations of `parts` (5-part scheme names) replaced by those of a clip of
    /// another style. None when the pool has no other style or a part name is unknown.
    pub fn modified(
        &mut self, base: &StyleClip, parts: &[&str], scheme: &[PartInfo], rng: &mut Rng,
    ) -> Option<Arc<StyleClip>> {
        let mut joints = Vec::new();
        for name in parts {
            joints.extend(&scheme.iter().find(|p| p.name == *name)?.joints);
        }
        let donors: Vec<usize> = (0..self.windows.len()).filter(|&i| self.windows[i].style != base.style).collect();
        if donors.is_empty() {
            return None;
        }
        let donor = self.clip(donors[rng.below(donors.len())]);
        let mut out = base.clone();
        for (p, d) in out.poses.iter_mut().zip(&donor.poses) {
            for &j in &joints {
                p.local[j] = d.local[j];
            }
        }
        out.modified = Some(Modification {
            parts: parts.iter().map(|s| s.to_string()).collect(),
            joints,
            donor_style: donor.style.clone(),
            donor_clip: donor.clip.clone(),
        });
        Some(Arc::new(out))
    }
}

/// The seed of one window's draws.
fn window_seed(seed: u64, salt: u64, seq: usize, start: usize, length: usize) -> u64 {
    let mut h = crate::data::hash::Fnv64::new();
    h.write_u64(seed).write_u64(salt).write_u64(seq as u64).write_u64(start as u64).write_u64(length as u64);
    h.finish()
}

/// The samples of `ds` in `split` for each length, each with a style clip from `styles`. `max_windows`
/// keeps every k-th window so at most that many remain per length (None: all).
pub fn build_set(
    name: &str, description: &str, ds: &Dataset, split: Split, lengths: &[usize], styles: &mut StylePool, seed: u64,
    max_windows: Option<usize>,
) -> TestSet {
    let frames: Vec<usize> = ds.sequences.iter().map(|s| s.frames).collect();
    let mut bodies: HashMap<usize, Arc<Body>> = HashMap::new();
    let mut set = TestSet {
        name: name.into(),
        description: description.into(),
        samples: BTreeMap::new(),
        dropped: BTreeMap::new(),
        context_phases: ContextPhases::default(),
    };
    for &l in lengths {
        let kind = WindowKind::Eval(l as u32);
        let keep = |i: usize| !ds.sequences[i].augmented() && ds.split_of(i) == split;
        let mut ws = window::cut_windows(&frames, kind.length(), kind.step(ds.settings.pae_step), keep);
        if let Some(m) = max_windows.filter(|&m| m > 0 && ws.len() > m) {
            let n = ws.len();
            ws = (0..m).map(|i| ws[i * n / m]).collect();
        }
        let mut samples = Vec::new();
        let mut dropped = 0;
        for w in ws {
            let seq = w.seq as usize;
            let start = w.start as usize;
            let clip = &ds.clips[ds.sequences[seq].clip];
            let style = ds.styles[clip.style].clone();
            let mut rng = Rng::new(window_seed(seed, 1, seq, start, l));
            let Some(style_clip) = styles.pick(&style, &clip.path, &mut rng) else {
                dropped += 1;
                continue;
            };
            let body = bodies.entry(seq).or_insert_with(|| Arc::new(sequence_body(ds, seq))).clone();
            let seq_frames = ds.frames(seq);
            let poses: Arc<[Pose]> =
                (start..start + EVAL_CONTEXT + l + 1).map(|t| body.pose_at(&seq_frames, t)).collect();
            let facing = ds.window_facing(&w);
            let last = start + EVAL_CONTEXT - 1;
            let lead_lo = start.saturating_sub(LEAD_FRAMES);
            let lead_hi = (last + 1 + LEAD_FRAMES).min(ds.sequences[seq].frames);
            let lead: Arc<[Pose]> = (lead_lo..lead_hi).map(|t| body.pose_at(&seq_frames, t)).collect();
            samples.push(Sample {
                seq,
                start,
                length: l,
                clip: clip.name.clone(),
                style,
                body,
                poses,
                facing,
                style_clip,
                lead,
                lead_last: last - lead_lo,
            });
        }
        set.samples.insert(l, samples);
        set.dropped.insert(l, dropped);
    }
    set
}

/// The part-modified variants of `seen`: the same windows, their style clips modified (seeded per window).
pub fn modified_sets(seen: &TestSet, styles: &mut StylePool, parts5: &[PartInfo], seed: u64) -> Vec<TestSet> {
    let mut out = Vec::new();
    for (k, (name, parts, what)) in MODIFIED_SETS.iter().enumerate() {
        let mut set = TestSet {
            name: (*name).into(),
            description: format!("seen windows, {what}"),
            samples: BTreeMap::new(),
            dropped: seen.dropped.clone(),
            context_phases: seen.context_phases,
        };
        for (&l, samples) in &seen.samples {
            let mut v = Vec::with_capacity(samples.len());
            for s in samples {
                let mut rng = Rng::new(window_seed(seed, 2 + k as u64, s.seq, s.start, l));
                match styles.modified(&s.style_clip, parts, parts5, &mut rng) {
                    Some(c) => v.push(Sample { style_clip: c, ..s.clone() }),
                    None => *set.dropped.entry(l).or_default() += 1,
                }
            }
            set.samples.insert(l, v);
        }
        out.push(set);
    }
    out
}
