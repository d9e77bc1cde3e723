//! In-betweeners as the evaluation sees them, the two classical baselines (Harvey et al. 2020), and the
//! registry of method names the CLI accepts.
//!
//! A method gets the 10 context frames, the target frame, the transition length L, a style clip and a seed,
//! and returns exactly L poses: the frames strictly between the last context frame and the target
//! (window frames 10 .. 10 + L - 1; the target is frame 10 + L). Poses are in world space and FK'd with
//! [`Query::body`] for scoring.
//!
//! The phasewise methods ([`Phasewise`]) run a model bundle (`api::Model`) through the same state-space
//! batch the library API uses. `phasewise_1part`, `phasewise_2part`, `phasewise_5part` and
//! `phasewise_motion_style` read the bundle `<model>/phasewise-1part/` (`-2part`, `-5part`,
//! `-motion-style`) under `--model`, or `--model` itself when it is that directory; without `--model`, the
//! shipped bundles under `assets/models/` ([`bundle_dir`]). A method is available when its bundle exists.

use super::pose::{slerp, Body, Pose};
use crate::api::bridge::{self, Motion, PhaseWindow};
use crate::api::footlock::FootLock;
use crate::api::transition::{noise_of, Prepared, WorldBatch, WorldPose};
use crate::api::Model;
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
    /// The method's name in reports (`zero_velocity`, `phasewise_2part`, ...).
    fn name(&self) -> &str;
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
    fn name(&self) -> &str {
        "zero_velocity"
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
    fn name(&self) -> &str {
        "interpolation"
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

/// Every method name the evaluation knows, in report order. A `_footlock` method is its bundle's with the
/// API's foot lock after the limb IK (`api::footlock`, a post-process; the plain name is the network's output,
/// what the paper's tables score). A `_landed` method is its bundle's output warped so that the frame the
/// network puts on the target is the target exactly (`api::landing`, a post-process that needs the whole
/// transition: not the paper's method, and not online); `_landed_footlock` is both, the lock after the warp.
/// A `_steered` method steers the root toward the target online (`api::steering` at its default setting;
/// not the paper's method either), and `_steered_footlock` locks the feet of the steered frames. A `_pelvis`
/// method rebuilds the pelvis' rotation from the spine's (`api::bridge::LimbIk`, "The pelvis"), alone or
/// before the landing warp or with steering. A `_steered_landed` method steers while it generates and then
/// warps the result onto the target. A `_tracked` method keeps the root on interpolation's straight line to
/// the target, the body the network's (`api::steering::Tracking` at its default setting; not the paper's
/// method), alone, with the pelvis rebuilt, or before the landing warp. The suffixes come in this order:
/// `[_pelvis][_steered|_tracked][_landed][_footlock]`.
pub const METHODS: [&str; 48] = [
    "zero_velocity",
    "interpolation",
    "phasewise_1part",
    "phasewise_2part",
    "phasewise_5part",
    "phasewise_motion_style",
    "phasewise_1part_footlock",
    "phasewise_2part_footlock",
    "phasewise_5part_footlock",
    "phasewise_1part_landed",
    "phasewise_2part_landed",
    "phasewise_5part_landed",
    "phasewise_1part_landed_footlock",
    "phasewise_2part_landed_footlock",
    "phasewise_5part_landed_footlock",
    "phasewise_1part_steered",
    "phasewise_2part_steered",
    "phasewise_5part_steered",
    "phasewise_1part_steered_footlock",
    "phasewise_2part_steered_footlock",
    "phasewise_5part_steered_footlock",
    "phasewise_1part_pelvis",
    "phasewise_2part_pelvis",
    "phasewise_5part_pelvis",
    "phasewise_1part_pelvis_landed",
    "phasewise_2part_pelvis_landed",
    "phasewise_5part_pelvis_landed",
    "phasewise_1part_pelvis_steered",
    "phasewise_2part_pelvis_steered",
    "phasewise_5part_pelvis_steered",
    "phasewise_1part_steered_landed",
    "phasewise_2part_steered_landed",
    "phasewise_5part_steered_landed",
    "phasewise_1part_pelvis_steered_landed",
    "phasewise_2part_pelvis_steered_landed",
    "phasewise_5part_pelvis_steered_landed",
    "phasewise_1part_tracked",
    "phasewise_2part_tracked",
    "phasewise_5part_tracked",
    "phasewise_1part_pelvis_tracked",
    "phasewise_2part_pelvis_tracked",
    "phasewise_5part_pelvis_tracked",
    "phasewise_1part_tracked_landed",
    "phasewise_2part_tracked_landed",
    "phasewise_5part_tracked_landed",
    "phasewise_1part_pelvis_tracked_landed",
    "phasewise_2part_pelvis_tracked_landed",
    "phasewise_5part_pelvis_tracked_landed",
];

/// The suffix of a method whose feet are locked.
const FOOT_LOCK_SUFFIX: &str = "_footlock";
/// The suffix of a method whose transition is warped onto the target.
const LANDED_SUFFIX: &str = "_landed";
/// The suffix of a method whose root is steered toward the target.
const STEERED_SUFFIX: &str = "_steered";
/// The suffix of a method whose root tracks the straight line to the target.
const TRACKED_SUFFIX: &str = "_tracked";
/// The suffix of a method whose pelvis is rebuilt from the spine (before `_landed` or `_steered`).
const PELVIS_SUFFIX: &str = "_pelvis";

/// The shipped bundles, resolved against this source tree at compile time.
const SHIPPED_MODELS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models");

/// The bundle directory name of a phasewise method (`phasewise_2part` and `phasewise_2part_footlock` ->
/// `phasewise-2part`).
fn bundle_name(method: &str) -> Option<String> {
    let mut base = method;
    for suffix in [FOOT_LOCK_SUFFIX, LANDED_SUFFIX, STEERED_SUFFIX, TRACKED_SUFFIX, PELVIS_SUFFIX] {
        base = base.strip_suffix(suffix).unwrap_or(base);
    }
    base.starts_with("phasewise_").then(|| base.replace('_', "-"))
}

/// Where method `name` reads its bundle: `<model>/<bundle name>/`, or `model` itself when it is a bundle
/// directory of that name, or the shipped `assets/models/<bundle name>/` without `model`. None for the
/// baselines.
pub fn bundle_dir(name: &str, model: Option<&Path>) -> Option<PathBuf> {
    let b = bundle_name(name)?;
    Some(match model {
        Some(m) if m.file_name().is_some_and(|f| f.to_string_lossy() == b) && m.join("model.toml").is_file() => {
            m.to_path_buf()
        }
        Some(m) => m.join(&b),
        None => Path::new(SHIPPED_MODELS).join(&b),
    })
}

/// Whether method `name` can run: the baselines always, a phasewise method when its bundle exists.
pub fn is_available(name: &str, model: Option<&Path>) -> bool {
    match bundle_dir(name, model) {
        None => METHODS.contains(&name),
        Some(d) => d.join(crate::api::bundle::MANIFEST_FILE).is_file(),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MethodError {
    #[error("unknown method `{name}`; available: {available}")]
    Unknown { name: String, available: String },
    #[error("method `{name}` needs the model bundle {dir}, which does not exist; pass --model DIR (a folder holding the bundle directory, or the bundle itself) or build it with `phasewise bundle`; available: {available}")]
    NotAvailable { name: String, dir: String, available: String },
    #[error("method `{name}`: {error}")]
    Load { name: String, error: crate::api::ApiError },
}

/// The methods that can run with this `--model`, in report order.
pub fn available(model: Option<&Path>) -> Vec<&'static str> {
    METHODS.iter().copied().filter(|m| is_available(m, model)).collect()
}

/// The method called `name`. `model`: where the phasewise bundles are read from (`--model`, see [`bundle_dir`]).
pub fn create(name: &str, model: Option<&Path>) -> Result<Box<dyn Inbetweener + Send>, MethodError> {
    let list = || available(model).join(", ");
    match name {
        "zero_velocity" => Ok(Box::new(ZeroVelocity)),
        "interpolation" => Ok(Box::new(Interpolation)),
        n if METHODS.contains(&n) => {
            let dir = bundle_dir(n, model).expect("every other method is a phasewise one");
            if !is_available(n, model) {
                return Err(MethodError::NotAvailable {
                    name: n.into(),
                    dir: dir.display().to_string(),
                    available: list(),
                });
            }
            let m = Model::load(&dir).map_err(|error| MethodError::Load { name: n.into(), error })?;
            let name = METHODS.iter().copied().find(|m| *m == n).expect("listed");
            let mut p = Phasewise::new(name, m, name.ends_with(FOOT_LOCK_SUFFIX));
            let base = name.strip_suffix(FOOT_LOCK_SUFFIX).unwrap_or(name);
            p.landed = base.ends_with(LANDED_SUFFIX);
            let base = base.strip_suffix(LANDED_SUFFIX).unwrap_or(base);
            if base.ends_with(STEERED_SUFFIX) {
                p.steering = Some(crate::api::Steering::default());
            }
            let base = base.strip_suffix(STEERED_SUFFIX).unwrap_or(base);
            if base.ends_with(TRACKED_SUFFIX) {
                p.tracking = Some(crate::api::Tracking::default());
            }
            let base = base.strip_suffix(TRACKED_SUFFIX).unwrap_or(base);
            p.pelvis = base.ends_with(PELVIS_SUFFIX);
            Ok(Box::new(p))
        }
        n => Err(MethodError::Unknown { name: n.into(), available: list() }),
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
/// phases only), or without lead frames from the 10 context poses alone ([`PhaseWindow::Online`]: each PAE
/// window reflected inside them, far less accurate: docs/EVAL.md, "Context phases"); the target state is the
/// target pose with its velocity set to the mean displacement per frame from the last context frame (the
/// query has no frame before the target); the style input is the PAE's phases of the query's 120-frame style
/// clip. The latent noise is zero (RSMT's test condition), so the query's seed is not used. The sampler runs
/// L + 1 frames (its last lands on the target) and the first L are returned, as world poses from the
/// generated hip position and global rotations, the limbs turned toward the predicted joint positions
/// (`api::bridge::LimbIk`, RSMT's evaluation post-process).
pub struct Phasewise {
    name: &'static str,
    model: Model,
    /// Style inputs by a digest of the style clip's body and poses: every length of a test set pairs a
    /// window with the same style clip, and labelling 120 frames with the PAE is most of a query's setup.
    style_cache: std::collections::HashMap<u64, Vec<f32>>,
    /// The landing poses (frame L + 1) of the last `infill_batch`, in query order ([`Inbetweener::landing`]).
    landings: Vec<Pose>,
    /// Lock the feet after the limb IK (`api::footlock`).
    foot_lock: bool,
    /// Warp each transition so that the network's landing frame (L + 1) is the target exactly
    /// (`api::landing`; the L frames before it are returned).
    pub landed: bool,
    /// Steer the root toward the target online (`api::steering`).
    pub steering: Option<crate::api::Steering>,
    /// Keep the root on the straight line to the target (`api::steering::Tracking`).
    pub tracking: Option<crate::api::Tracking>,
    /// Rebuild the pelvis' rotation from the spine's (`api::bridge::LimbIk`, "The pelvis").
    pub pelvis: bool,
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
    pub fn new(name: &'static str, model: Model, foot_lock: bool) -> Self {
        Phasewise {
            name,
            model,
            style_cache: std::collections::HashMap::new(),
            landings: Vec::new(),
            foot_lock,
            landed: false,
            steering: None,
            tracking: None,
            pelvis: false,
        }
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
            panic!("{}: {e}", self.name);
        }
        assert!(
            q.context.len() == ctx_n,
            "{}: the query has {} context frames, the model reads {ctx_n}",
            self.name,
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
                    self.name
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
            self.name,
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
            ik: Some({
                let ik = bridge::LimbIk::new(pose, q.body.offsets_cm.clone());
                if self.pelvis {
                    ik.with_pelvis(
                        &(0..q.body.joints()).map(|j| m.seq.rot(last, j)).collect::<Vec<_>>(),
                        &(0..q.body.joints()).map(|j| tm.seq.rot(0, j)).collect::<Vec<_>>(),
                    )
                } else {
                    ik
                }
            }),
            foot_lock: self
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
            steering: self.steering,
            tracking: self.tracking,
        }
    }
}

impl Inbetweener for Phasewise {
    fn name(&self) -> &str {
        self.name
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
            // World poses per query: all L + 1 (the last is where the network lands).
            let steps = l + 1;
            let mut worlds: Vec<Vec<WorldPose>> = vec![Vec::with_capacity(steps); group.len()];
            for _ in 0..steps {
                // Landing warps the network's frames first; the foot lock (if any) then runs on the warped
                // frames, as `BatchTransition::run_landed` does.
                let world = if self.landed { batch.step_unlocked() } else { batch.step() };
                for (w, p) in worlds.iter_mut().zip(world.expect("the batch runs L + 1 frames")) {
                    w.push(p);
                }
            }
            if self.landed {
                for (w, q) in worlds.iter_mut().zip(group) {
                    crate::api::landing::land(w, &(q.target.root, q.body.fk(q.target).rot));
                }
                for f in 0..steps {
                    let mut frame: Vec<WorldPose> = worlds.iter().map(|w| w[f].clone()).collect();
                    batch.lock_feet(&mut frame);
                    for (w, p) in worlds.iter_mut().zip(frame) {
                        w[f] = p;
                    }
                }
            }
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
