//! In-betweeners as the evaluation sees them, the two classical baselines (Harvey et al. 2020), and how a
//! method is named: a [`MethodSpec`], a kind (`zero_velocity`, `interpolation`, `phasewise`,
//! `motion_style`), a phasewise bundle's parts, and the corrections on a model's frames (`api::Corrections`,
//! the library API's own value and list form).
//!
//! A method gets the 10 context frames, the target frame, the transition length L, a style clip and a seed,
//! and returns exactly L poses: the frames strictly between the last context frame and the target
//! (window frames 10 .. 10 + L - 1; the target is frame 10 + L). Poses are in world space and FK'd with
//! [`Query::body`] for scoring.
//!
//! The model methods ([`Phasewise`]) run a bundle (`api::Model`) through the same state-space batch the
//! library API uses, with the same corrections. `phasewise` with N parts reads the bundle
//! `<model>/phasewise-Npart/` under `--model`, `motion_style` reads `<model>/phasewise-motion-style/`, or
//! `--model` itself when it is that directory; without `--model`, the shipped bundles under
//! `assets/models/` ([`bundle_dir`]). A method is available when its bundle exists. On the command line:
//! `--methods interpolation,phasewise --parts 1,2,5 --corrections none,land,track+land` ([`specs`]).

use super::pose::{slerp, Body, Pose};
use crate::api::bridge::{self, Motion, PhaseWindow};
use crate::api::footlock::FootLock;
use crate::api::transition::{limb_ik, noise_of, Prepared, WorldBatch, WorldPose};
use crate::api::{Corrections, Model};
use crate::data::PartInfo;
use nalgebra::Vector3;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A 120-frame clip of the requested style (possibly with some parts' motion taken from another style).
#[derive(Clone, Debug)]
pub struct StyleClip {
    /// Style name (dataset labels), of the clip the unmodified joints come from.
    pub style: String,
    /// Source clip name, and the first frame of the 120 in its sequence.
    pub clip: String,
    pub start: usize,
    pub body: Body,
    pub poses: Vec<Pose>,
    /// For the part-modified sets: the parts whose local rotations were replaced, and the donor's style.
    pub modified: Option<Modification>,
}

#[derive(Clone, Debug)]
pub struct Modification {
    pub parts: Vec<String>,
    pub joints: Vec<usize>,
    pub donor_style: String,
    pub donor_clip: String,
}

/// Everything a method may read for one sample.
pub struct Query<'a> {
    /// The sample's skeleton (the context, target and output poses are of this body).
    pub body: &'a Body,
    /// Part schemes keyed "1", "2", "5" (as `Dataset::parts`).
    pub parts: &'a BTreeMap<String, Vec<PartInfo>>,
    /// The 10 context frames (window frames 0..=9).
    pub context: &'a [Pose],
    /// The target pose (window frame 10 + L).
    pub target: &'a Pose,
    /// L: how many poses to return.
    pub length: usize,
    pub style: &'a StyleClip,
    pub seed: u64,
    /// Frames of the clip around the context for labelling the context frames' phases, and the index of the
    /// last context frame in them (`protocol::ContextPhases::Centered`; the reference protocol's phases).
    /// None: the phases read only the context frames. Only the phases may read these frames.
    pub lead: Option<(&'a [Pose], usize)>,
}

pub trait Inbetweener {
    /// What the method is: its rows' `method`, `parts` and `corrections`.
    fn spec(&self) -> MethodSpec;
    /// The method's name in reports and messages ([`MethodSpec::label`]: `interpolation`,
    /// `phasewise 2-part + track+land`, ...).
    fn name(&self) -> String {
        self.spec().label()
    }
    /// Whether the method can run on samples of this skeleton (call once before scoring): a trained model
    /// refuses another rig with a message saying what differs.
    fn check(&self, body: &Body, parts: &BTreeMap<String, Vec<PartInfo>>) -> Result<(), String> {
        let _ = (body, parts);
        Ok(())
    }
    /// Exactly `q.length` poses of `q.body`.
    fn infill(&mut self, q: &Query) -> Vec<Pose>;
    /// [`infill`](Self::infill) of many queries of one length at once (a model advances them as one batch).
    fn infill_batch(&mut self, qs: &[Query]) -> Vec<Vec<Pose>> {
        qs.iter().map(|q| self.infill(q)).collect()
    }
    /// After [`infill`](Self::infill), the pose the method generated onto the target keyframe itself, for a
    /// method that generates one (a learned model runs L + 1 frames); None for the rest (the default).
    fn landing(&self) -> Option<Pose> {
        None
    }
}

/// Holds the last context frame (Harvey et al.'s zero-velocity baseline).
pub struct ZeroVelocity;

impl Inbetweener for ZeroVelocity {
    fn spec(&self) -> MethodSpec {
        MethodSpec::baseline(Kind::ZeroVelocity)
    }

    fn infill(&mut self, q: &Query) -> Vec<Pose> {
        let last = q.context.last().expect("zero_velocity: no context frame");
        vec![last.clone(); q.length]
    }
}

/// Lerps the root position and slerps every local rotation from the last context frame (a = 0) to the
/// target (a = 1): frame i of L gets a = (i + 1) / (L + 1), so neither end is repeated.
pub struct Interpolation;

impl Inbetweener for Interpolation {
    fn spec(&self) -> MethodSpec {
        MethodSpec::baseline(Kind::Interpolation)
    }

    fn infill(&mut self, q: &Query) -> Vec<Pose> {
        let last = q.context.last().expect("interpolation: no context frame");
        (0..q.length)
            .map(|i| {
                let a = (i + 1) as f64 / (q.length + 1) as f64;
                Pose {
                    root: last.root.lerp(&q.target.root, a),
                    local: last.local.iter().zip(&q.target.local).map(|(x, y)| slerp(x, y, a)).collect(),
                }
            })
            .collect()
    }
}

/// What a method is, before its parts and corrections: a baseline or a model bundle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kind {
    /// Holds the last context frame ([`ZeroVelocity`]).
    ZeroVelocity,
    /// Interpolates from the last context frame to the target ([`Interpolation`]).
    Interpolation,
    /// A phasewise bundle with phase-based style input, `phasewise-<parts>part` ([`Phasewise`]).
    Phasewise,
    /// The paper's ablation: the bundle `phasewise-motion-style`, whose style encoder reads the style clip's
    /// motion instead of its phases (its parts are the bundle's).
    MotionStyle,
}

/// The method names `--methods` accepts, in [`Kind`] order.
pub const KINDS: [&str; 4] = ["zero_velocity", "interpolation", "phasewise", "motion_style"];

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::ZeroVelocity => KINDS[0],
            Kind::Interpolation => KINDS[1],
            Kind::Phasewise => KINDS[2],
            Kind::MotionStyle => KINDS[3],
        }
    }

    /// The kind called `name` (one of [`KINDS`]).
    pub fn parse(name: &str) -> Option<Kind> {
        [Kind::ZeroVelocity, Kind::Interpolation, Kind::Phasewise, Kind::MotionStyle]
            .into_iter()
            .find(|k| k.name() == name)
    }

    /// Whether it runs a model bundle (and so takes corrections).
    pub fn is_model(self) -> bool {
        matches!(self, Kind::Phasewise | Kind::MotionStyle)
    }
}

/// One method: its kind, its parts (a phasewise bundle's; None for the others) and the corrections on its
/// frames ([`Corrections`]; the network alone, [`Corrections::none`], for the baselines, which take none).
#[derive(Clone, Debug, PartialEq)]
pub struct MethodSpec {
    pub kind: Kind,
    pub parts: Option<usize>,
    pub corrections: Corrections,
}

/// How a report names a row: `interpolation`, `phasewise 2-part`, `phasewise 2-part + track+land`,
/// `motion_style + land`.
pub fn label(method: &str, parts: Option<usize>, corrections: &[&str]) -> String {
    let mut s = method.to_string();
    if let Some(p) = parts {
        s += &format!(" {p}-part");
    }
    if !corrections.is_empty() {
        s += " + ";
        s += &corrections.join("+");
    }
    s
}

impl MethodSpec {
    /// A baseline (or any kind without parts or corrections).
    pub fn baseline(kind: Kind) -> Self {
        MethodSpec { kind, parts: None, corrections: Corrections::none() }
    }

    /// The bundle `phasewise-<parts>part` with `corrections`.
    pub fn phasewise(parts: usize, corrections: Corrections) -> Self {
        MethodSpec { kind: Kind::Phasewise, parts: Some(parts), corrections }
    }

    /// The corrections' names for a row (empty: the network alone, and every baseline).
    pub fn correction_names(&self) -> Vec<&'static str> {
        if self.kind.is_model() {
            self.corrections.names()
        } else {
            Vec::new()
        }
    }

    /// The row's name in reports ([`label`]).
    pub fn label(&self) -> String {
        label(self.kind.name(), self.parts, &self.correction_names())
    }

    /// The bundle directory's name (`phasewise-2part`, `phasewise-motion-style`); None for the baselines.
    pub fn bundle_name(&self) -> Option<String> {
        match self.kind {
            Kind::Phasewise => Some(format!("phasewise-{}part", self.parts.unwrap_or(DEFAULT_PARTS))),
            Kind::MotionStyle => Some("phasewise-motion-style".into()),
            _ => None,
        }
    }
}

/// `--parts` when not given: the shipped bundle's.
pub const DEFAULT_PARTS: usize = 2;
/// `--corrections` when not given: the network alone, the paper's method.
pub const DEFAULT_CORRECTIONS: &str = "none";

/// The methods of a command line, in report order: each name of `methods` ([`KINDS`]); each `phasewise`
/// crossed with every `parts` and then every `corrections` list (`none`, `land`, `track+land`, ...), each
/// `motion_style` with every `corrections`. `parts` and `corrections` default to [`DEFAULT_PARTS`] and
/// [`DEFAULT_CORRECTIONS`]; given (Some) with no method that takes them, they are refused rather than
/// ignored. A method twice (two lists of the same corrections in another order too) is refused.
pub fn specs(
    methods: &[String], parts: Option<&[usize]>, corrections: Option<&[String]>,
) -> Result<Vec<MethodSpec>, MethodError> {
    let kinds: Vec<Kind> = methods
        .iter()
        .map(|m| {
            Kind::parse(m.trim()).ok_or_else(|| MethodError::Unknown { name: m.clone(), available: KINDS.join(", ") })
        })
        .collect::<Result<_, _>>()?;
    let has = |k: Kind| kinds.contains(&k);
    if parts.is_some() && !has(Kind::Phasewise) {
        return Err(MethodError::NotApplicable {
            what: "--parts chooses phasewise bundles, but --methods lists no `phasewise`".into(),
        });
    }
    if corrections.is_some() && !kinds.iter().any(|k| k.is_model()) {
        return Err(MethodError::NotApplicable {
            what: "--corrections applies to the models (`phasewise`, `motion_style`), but --methods lists none; the baselines take no corrections".into(),
        });
    }
    let parts = parts.map_or_else(|| vec![DEFAULT_PARTS], <[usize]>::to_vec);
    if let Some(p) = parts.iter().find(|&&p| p == 0) {
        return Err(MethodError::NotApplicable { what: format!("--parts {p}: a bundle has at least 1 part") });
    }
    let corrections: Vec<Corrections> = match corrections {
        None => vec![Corrections::none()],
        Some(list) => list
            .iter()
            .map(|c| Corrections::parse(c).map_err(|error| MethodError::Corrections { error }))
            .collect::<Result<_, _>>()?,
    };
    let mut out: Vec<MethodSpec> = Vec::new();
    for kind in kinds {
        let mut add = |spec: MethodSpec| {
            if out.contains(&spec) {
                return Err(MethodError::Twice { label: spec.label() });
            }
            out.push(spec);
            Ok(())
        };
        match kind {
            Kind::Phasewise => {
                for &p in &parts {
                    for &c in &corrections {
                        add(MethodSpec::phasewise(p, c))?;
                    }
                }
            }
            Kind::MotionStyle => {
                for &c in &corrections {
                    add(MethodSpec { kind, parts: None, corrections: c })?;
                }
            }
            _ => add(MethodSpec::baseline(kind))?,
        }
    }
    Ok(out)
}

/// The shipped bundles, resolved against this source tree at compile time.
const SHIPPED_MODELS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models");

/// Where `spec` reads its bundle: `<model>/<bundle name>/`, or `model` itself when it is a bundle directory
/// of that name, or the shipped `assets/models/<bundle name>/` without `model`. None for the baselines.
pub fn bundle_dir(spec: &MethodSpec, model: Option<&Path>) -> Option<PathBuf> {
    let b = spec.bundle_name()?;
    Some(match model {
        Some(m) if m.file_name().is_some_and(|f| f.to_string_lossy() == b) && m.join("model.toml").is_file() => {
            m.to_path_buf()
        }
        Some(m) => m.join(&b),
        None => Path::new(SHIPPED_MODELS).join(&b),
    })
}

/// Whether `spec` can run: the baselines always, a model when its bundle exists.
pub fn is_available(spec: &MethodSpec, model: Option<&Path>) -> bool {
    match bundle_dir(spec, model) {
        None => true,
        Some(d) => d.join(crate::api::bundle::MANIFEST_FILE).is_file(),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MethodError {
    #[error("unknown method `{name}`; the methods are {available} (--parts and --corrections choose the phasewise variants)")]
    Unknown { name: String, available: String },
    #[error("--corrections: {error}")]
    Corrections { error: crate::api::ApiError },
    #[error("{what}")]
    NotApplicable { what: String },
    #[error("`{label}` is asked for twice; list each method, part count and corrections once")]
    Twice { label: String },
    #[error("method `{name}` needs the model bundle {dir}, which does not exist; pass --model DIR (a folder holding the bundle directory, or the bundle itself) or build it with `phasewise bundle`; available: {available}")]
    NotAvailable { name: String, dir: String, available: String },
    #[error("method `{name}`: {error}")]
    Load { name: String, error: crate::api::ApiError },
}

/// What can run with this `--model`, as report labels without corrections, in [`Kind`] order: the
/// baselines, `phasewise N-part` for every N from 1 to 8 whose bundle exists, and `motion_style` when its
/// bundle does.
pub fn available(model: Option<&Path>) -> Vec<String> {
    let mut specs = vec![MethodSpec::baseline(Kind::ZeroVelocity), MethodSpec::baseline(Kind::Interpolation)];
    specs.extend((1..=8).map(|p| MethodSpec::phasewise(p, Corrections::none())));
    specs.push(MethodSpec::baseline(Kind::MotionStyle));
    specs.into_iter().filter(|s| is_available(s, model)).map(|s| s.label()).collect()
}

/// The method `spec`. `model`: where the bundles are read from (`--model`, see [`bundle_dir`]).
pub fn create(spec: &MethodSpec, model: Option<&Path>) -> Result<Box<dyn Inbetweener + Send>, MethodError> {
    match spec.kind {
        Kind::ZeroVelocity => Ok(Box::new(ZeroVelocity)),
        Kind::Interpolation => Ok(Box::new(Interpolation)),
        Kind::Phasewise | Kind::MotionStyle => {
            let dir = bundle_dir(spec, model).expect("a model kind has a bundle");
            if !is_available(spec, model) {
                return Err(MethodError::NotAvailable {
                    name: spec.label(),
                    dir: dir.display().to_string(),
                    available: available(model).join(", "),
                });
            }
            let m = Model::load(&dir).map_err(|error| MethodError::Load { name: spec.label(), error })?;
            Ok(Box::new(Phasewise::new(spec.clone(), m)))
        }
    }
}

/// Queries per sampler batch (bounds the batch's memory; the results do not depend on it beyond rounding).
const EVAL_BATCH: usize = 64;

/// A phasewise model bundle as an evaluation method.
///
/// Per query, in the library API's conventions (`api::bridge`): the window frame faces the last context
/// frame; the context states are featurised from the 10 context poses; the context phases are the PAE's
/// labels of the context frames from the query's lead frames ([`PhaseWindow::Centered`], the reference
/// protocol's: up to 30 frames after the context, which in the protocol are the ground truth, read for the
/// phases only), or without lead frames from the 10 context frames alone ([`PhaseWindow::Online`]: the
/// bundle's context phase estimator; docs/EVALUATION.md, "Protocol"); the target state is the
/// target pose with its velocity set to the mean displacement per frame from the last context frame (the
/// query has no frame before the target); the style input is the PAE's phases of the query's 120-frame style
/// clip. The latent noise is zero (RSMT's test condition), so the query's seed is not used. The sampler runs
/// L + 1 frames (its last lands on the target) and the first L are returned, as world poses from the
/// generated hip position and global rotations, with the spec's corrections as the library API runs them
/// (`api::Corrections`; the network alone turns the limbs toward the predicted joint positions,
/// `api::bridge::LimbIk`, RSMT's evaluation post-process).
pub struct Phasewise {
    spec: MethodSpec,
    model: Model,
    /// Style inputs by a digest of the style clip's body and poses: every length of a test set pairs a
    /// window with the same style clip, and labelling 120 frames with the PAE is most of a query's setup.
    style_cache: std::collections::HashMap<u64, Vec<f32>>,
    /// The landing poses (frame L + 1) of the last `infill_batch`, in query order ([`Inbetweener::landing`]).
    landings: Vec<Pose>,
}

/// Style inputs kept at most (each `2P x 119` floats, ~10 KB at P = 10).
const STYLE_CACHE: usize = 4096;

/// FNV-64 of everything a style input is computed from: the body's parents, offsets and rig, and the poses.
fn style_digest(style: &StyleClip, frames: usize) -> u64 {
    let mut h = crate::data::hash::Fnv64::new();
    let b = &style.body;
    for (p, o) in b.parents.iter().zip(&b.offsets_cm) {
        h.write_u64(p.map_or(u64::MAX, |p| p as u64));
        for v in o.iter() {
            h.write(&v.to_le_bytes());
        }
    }
    for j in [b.rig.root, b.rig.left_hip, b.rig.right_hip].iter().chain(&b.rig.feet) {
        h.write_u64(*j as u64);
    }
    for p in &style.poses[..frames] {
        for v in p.root.iter().chain(p.local.iter().flat_map(|q| q.coords.iter())) {
            h.write(&v.to_le_bytes());
        }
    }
    h.finish()
}

impl Phasewise {
    /// `spec`'s corrections run on `model`'s frames (`spec.kind` and `spec.parts` only name the rows).
    pub fn new(spec: MethodSpec, model: Model) -> Self {
        Phasewise { spec, model, style_cache: std::collections::HashMap::new(), landings: Vec::new() }
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Feature-joint frames of poses (FK with `body`), with zero contacts.
    fn frames(body: &Body, poses: &[Pose]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (pos, rot) = body.to_frames(poses);
        (pos, rot, vec![0.0; poses.len() * body.rig.feet.len()])
    }

    fn prepare(&mut self, q: &Query) -> Prepared {
        let model = &self.model;
        let pose = model.pose_layout();
        let ctx_n = model.context_frames();
        if let Err(e) = self.check(q.body, q.parts).and_then(|_| self.check(&q.style.body, q.parts)) {
            panic!("{}: {e}", self.spec.label());
        }
        assert!(
            q.context.len() == ctx_n,
            "{}: the query has {} context frames, the model reads {ctx_n}",
            self.spec.label(),
            q.context.len()
        );
        let (pos, rot, contacts) = Self::frames(q.body, q.context);
        let m = Motion {
            seq: crate::data::features::SeqFrames::new(ctx_n, q.body.joints(), &pos, &rot),
            rig: &q.body.rig,
            contacts: &contacts,
        };
        let last = ctx_n - 1;
        let len = q.length + 1;
        let facing = bridge::window_frame(&m, last, ctx_n, &q.target.root, len);
        let states = bridge::states(&m, 0, ctx_n, &facing, pose);
        let phases = match q.lead {
            None => bridge::context_phases(model, &m, last, ctx_n, PhaseWindow::Online),
            Some((lead, lead_last)) => {
                assert!(
                    lead_last + 1 >= ctx_n && lead_last < lead.len(),
                    "{}: the query's lead frames do not hold its context",
                    self.spec.label()
                );
                let (lp, lr, lc) = Self::frames(q.body, lead);
                let lm = Motion {
                    seq: crate::data::features::SeqFrames::new(lead.len(), q.body.joints(), &lp, &lr),
                    rig: &q.body.rig,
                    contacts: &lc,
                };
                bridge::context_phases(model, &lm, lead_last, ctx_n, PhaseWindow::Centered)
            }
        };
        let (tp, tr, tc) = Self::frames(q.body, std::slice::from_ref(q.target));
        let tm = Motion {
            seq: crate::data::features::SeqFrames::new(1, q.body.joints(), &tp, &tr),
            rig: &q.body.rig,
            contacts: &tc,
        };
        let mut target = bridge::states(&tm, 0, 1, &facing, pose);
        let s = pose.state_dim();
        bridge::set_mean_velocity(&mut target, &states[last * s..(last + 1) * s], len, pose);
        let sf = model.style_frames();
        assert!(
            q.style.poses.len() >= sf,
            "{}: the style clip has {} frames, the model reads {sf}",
            self.spec.label(),
            q.style.poses.len()
        );
        let key = style_digest(q.style, sf);
        let style = match self.style_cache.get(&key) {
            Some(v) => v.clone(),
            None => {
                let (sp, sr, sc) = Self::frames(&q.style.body, &q.style.poses[..sf]);
                let sm = Motion {
                    seq: crate::data::features::SeqFrames::new(sf, q.style.body.joints(), &sp, &sr),
                    rig: &q.style.body.rig,
                    contacts: &sc,
                };
                let v = bridge::style_input(model, &sm, 0, sf);
                if self.style_cache.len() >= STYLE_CACHE {
                    self.style_cache.clear();
                }
                self.style_cache.insert(key, v.clone());
                v
            }
        };
        let parts = model.part_names().len();
        let corr = self.spec.corrections;
        Prepared {
            facing,
            states,
            phases,
            target,
            style,
            noise: noise_of(model, 0),
            amp: vec![1.0; parts],
            freq: vec![1.0; parts],
            // The protocol never edits (scales of 1), so no unedited chain is ever run.
            isolate: true,
            ik: limb_ik(&corr, pose, &q.body.offsets_cm, || {
                (
                    (0..q.body.joints()).map(|j| m.seq.rot(last, j)).collect(),
                    (0..q.body.joints()).map(|j| tm.seq.rot(0, j)).collect(),
                )
            }),
            foot_lock: corr
                .foot_lock
                .then(|| {
                    let v = |x: &[f32]| {
                        x.chunks_exact(3)
                            .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                            .collect::<Vec<_>>()
                    };
                    FootLock::new(pose, q.body.offsets_cm.clone(), &v(&pos), &v(&tp), len)
                })
                .flatten(),
            steering: corr.steering,
            tracking: corr.tracking,
        }
    }
}

impl Inbetweener for Phasewise {
    fn spec(&self) -> MethodSpec {
        self.spec.clone()
    }

    fn check(&self, body: &Body, parts: &BTreeMap<String, Vec<PartInfo>>) -> Result<(), String> {
        let pose = self.model.pose_layout();
        if body.parents != pose.parents || body.rig.root != pose.root || body.rig.feet != pose.feet {
            return Err(format!(
                "the samples' skeleton ({} joints) is not the model's ({} joints, profile {}); evaluate it on data of the model's profile",
                body.joints(),
                pose.joints,
                self.model.profile().name
            ));
        }
        let n = self.model.manifest().parts.to_string();
        let want = &self.model.pae.config.part_joints;
        match parts.get(&n) {
            Some(ps) if ps.iter().map(|p| &p.joints).eq(want.iter()) => Ok(()),
            _ => Err(format!(
                "the data's {n}-part body parts are not the model's; evaluate it on data of the model's profile"
            )),
        }
    }

    fn infill(&mut self, q: &Query) -> Vec<Pose> {
        self.infill_batch(std::slice::from_ref(q)).remove(0)
    }

    fn landing(&self) -> Option<Pose> {
        self.landings.first().cloned()
    }

    fn infill_batch(&mut self, qs: &[Query]) -> Vec<Vec<Pose>> {
        let mut out = Vec::with_capacity(qs.len());
        let mut i = 0;
        while i < qs.len() {
            // One length per sampler batch.
            let l = qs[i].length;
            let mut j = i;
            while j < qs.len() && j - i < EVAL_BATCH && qs[j].length == l {
                j += 1;
            }
            let group = &qs[i..j];
            let preps: Vec<Prepared> = group.iter().map(|q| self.prepare(q)).collect();
            let mut batch = WorldBatch::start(&self.model, &preps, l + 1);
            // All L + 1 world poses per query (the last is where the network lands), warped onto the target
            // first when the corrections land, as `BatchTransition::run` does.
            let targets: Vec<WorldPose> = group.iter().map(|q| (q.target.root, q.body.fk(q.target).rot)).collect();
            let land_on: Vec<Option<&WorldPose>> =
                targets.iter().map(|t| self.spec.corrections.land.then_some(t)).collect();
            let worlds = batch.run(&land_on);
            if i == 0 {
                self.landings.clear();
            }
            for (mut w, q) in worlds.into_iter().zip(group) {
                let (root, rots) = &w[l];
                self.landings.push(q.body.pose_from_globals(*root, rots));
                w.truncate(l);
                out.push(w.iter().map(|(root, rots)| q.body.pose_from_globals(*root, rots)).collect());
            }
            i = j;
        }
        out
    }
}
