//! World poses <-> the model's state space, in exactly the trainers' conventions.
//!
//! # From a user's clips to the sampler's inputs
//! * **Binding.** A clip must fit the model's profile (`Profile::check`), run at the model's fps (to 0.1%:
//!   a BVH file's rounded frame time is taken as the model's, the clip is never resampled), and its
//!   feature joints (the profile's static joints removed, file order) must have the BPMoE's parent table, root,
//!   feet and the PAE's part joints. It is featurised exactly as the dataset featurises its clips
//!   (`data::build::clip_frames`: FK of the whole file, cm, Y up, global rotations).
//! * **The window frame** ([`window_frame`]): the facing (`data::features`) of the LAST CONTEXT FRAME (the
//!   trainers' `FACING_FRAME` = 9 of a window whose frames 0..=9 are the context), and as centre the mean hip XZ
//!   of the window the transition spans: the ctx context frames plus the N transition frames, those taken on the
//!   straight line from the last context hip to the target hip (the trainers centre on the mean hip XZ of the
//!   whole training window; the transition's frames are not known before they are generated). Y is not centred.
//! * **States**: `data::features::window_features` in that frame, then `PoseLayout::state_from_frame`, for the
//!   ctx context frames (velocities against the clip's own previous frame, as the dataset's windows inside a
//!   sequence) and for the target (the target clip's frame as it stands in its own world coordinates,
//!   expressed in the context's window frame; its velocity from the target clip's previous frame).
//! * **Context phases** ([`PhaseWindow`]): the phase vectors of the ctx context frames. By default
//!   ([`PhaseWindow::Online`]) they come from the bundle's context phase estimator (`models::context_phase`),
//!   which reads the ctx context frames and nothing else, exactly as the sampler's training computed them; a
//!   bundle without one falls back to the PAE run on the frames up to the last context frame. The reference
//!   protocol's [`PhaseWindow::Centered`] gives the PAE's labels (`data::phase_labels::phase_vector`), each
//!   frame labelled from the 61-frame window centred on it, so it reads up to 30 frames after the last context
//!   frame: frames a user does not have.
//! * **Style input** ([`style_input`]): PAE labels of a 120-frame stretch of the style clip (frames
//!   `start..start+120`, labelled with up to 30 more frames on each side, as the dataset's labels of its style
//!   windows), phase vectors of its frames 1..120, channel-major `(2P, 119)`, as `train::sampler::style_clip`.
//!   Shorter clips are refused. A style swap replaces one part's channels by another clip's (paper §4.3).
//!
//! # From generated states back to the world
//! [`state_to_world`]: the hip position and every joint's 6D global rotation (Gram-Schmidt decoded) leave the
//! window frame; by default ([`LimbIk`], RSMT's evaluation post-process) the limb rotations are then turned
//! toward the J_p positions the BPMoE also predicts, which place the limbs better than FK of its rotations. [`BoundClip::frame_from_world`] turns that into a row of the
//! source skeleton: local rotations by IK against each joint's parent, the root's translation from its world
//! position, every other translation and every static joint as in the source clip's last context frame.

use nalgebra::{UnitQuaternion, Vector3};

use super::bundle::Model;
use super::ApiError;
use crate::data::build::{clip_frames, ClipFrames};
use crate::data::features::{self, FacingFrame, Rig, SeqFrames};
use crate::data::phase_labels::phase_vector;
use crate::data::Settings;
use crate::models::moe::PoseLayout;
use crate::models::pae::SequenceLabels;
use crate::motion::rotation::sixd_to_quat;
use crate::motion::{Clip, Skeleton};

/// Which frames of the context clip the context phases are computed from.
///
/// Measured on the test split of the Bandai cache (both folders; `phasewise train context-phase` prints it),
/// as the mean norm of the phase-vector error over the mean norm of the label's phase vector at the last context
/// frame: the shipped 2-part estimator 0.34; the PAE on the frames up to the last context frame (reflected
/// windows, the fallback) 0.95; [`Centered`](PhaseWindow::Centered) gives the labels exactly.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PhaseWindow {
    /// The default: nothing after the last context frame is read. With a context phase estimator in the
    /// bundle, the ctx context frames alone; without one, the PAE over frames `first - 30 ..= last` where the
    /// clip has them, each window reflected at the last context frame.
    #[default]
    Online,
    /// The reference protocol's: frames `first - 30 ..= last + 30` of the clip where it has them (first and
    /// last context frame; 30 = half the PAE window), the same labels the trainers read (windows centred on
    /// each frame, reflected only at the clip's ends). It reads up to 30 frames past the context.
    Centered,
}

/// One frame of the source skeleton, as a row of `motion::Clip`: every joint of the file (static and end
/// joints included).
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Local rotation of each joint relative to its parent (the file's root: global).
    pub rotations: Vec<UnitQuaternion<f64>>,
    /// Local translation of each joint in the file's units: the profile root's carries the motion, every other
    /// joint's is the source clip's.
    pub translations: Vec<Vector3<f64>>,
}

impl Frame {
    /// Frame `f` of a clip (panics if the clip has no frame `f`, as slice indexing does).
    pub fn of_clip(clip: &Clip, f: usize) -> Frame {
        let j = clip.joints();
        Frame {
            rotations: clip.rotations[f * j..(f + 1) * j].to_vec(),
            translations: clip.translations[f * j..(f + 1) * j].to_vec(),
        }
    }
}

/// Frames as a clip of `skeleton` (`frame_time` seconds apart).
pub fn frames_to_clip(skeleton: &Skeleton, frame_time: f64, name: &str, frames: &[Frame]) -> Clip {
    let mut rotations = Vec::with_capacity(frames.len() * skeleton.len());
    let mut translations = Vec::with_capacity(frames.len() * skeleton.len());
    for f in frames {
        assert_eq!(f.rotations.len(), skeleton.len(), "frames_to_clip: a frame of another skeleton");
        rotations.extend_from_slice(&f.rotations);
        translations.extend_from_slice(&f.translations);
    }
    Clip { skeleton: skeleton.clone(), frame_time, rotations, translations, name: name.to_string() }
}

/// Feature-joint motion in world space (cm, Y up) with its rig: what every model input is computed from.
#[derive(Clone, Copy, Debug)]
pub struct Motion<'a> {
    pub seq: SeqFrames<'a>,
    pub rig: &'a Rig,
    /// `(T, F)` contact weights (they are in the frame features but not in the pose state).
    pub contacts: &'a [f32],
}

impl<'a> Motion<'a> {
    /// The first `end` frames only (so nothing later can be read).
    pub fn until(&self, end: usize) -> Motion<'a> {
        let (j, f) = (self.seq.joints, self.rig.feet.len());
        Motion {
            seq: SeqFrames::new(end, j, &self.seq.pos[..end * j * 3], &self.seq.rot[..end * j * 4]),
            rig: self.rig,
            contacts: &self.contacts[..end * f],
        }
    }

    pub fn hip(&self, t: usize) -> Vector3<f64> {
        self.seq.pos(t, self.rig.root)
    }
}

/// A user clip bound to a model.
#[derive(Clone, Debug)]
pub struct BoundClip {
    /// "context", "target", "style", "swap donor of part arms", ... (for error messages).
    pub which: String,
    pub clip: Clip,
    /// The dataset-style featurisation: feature joints' world positions (cm) and global rotations.
    pub frames: ClipFrames,
    /// The feature joint of each source joint (None: a static joint).
    pub feature_of: Vec<Option<usize>>,
    pub units_per_cm: f64,
}

impl BoundClip {
    pub fn motion(&self) -> Motion<'_> {
        Motion { seq: self.frames.view(), rig: &self.frames.rig, contacts: &self.frames.contacts }
    }

    /// Frames after featurisation (the clip's own count when its fps is the model's).
    pub fn len(&self) -> usize {
        self.frames.frames
    }

    pub fn is_empty(&self) -> bool {
        self.frames.frames == 0
    }

    /// A row of the source skeleton whose feature joints have these world globals: `root_cm` the profile
    /// root's world position (cm) and `globals` every feature joint's world rotation. Static joints and
    /// translations other than the root's are taken from source frame `reference`.
    pub fn frame_from_world(&self, reference: usize, root_cm: &Vector3<f64>, globals: &[UnitQuaternion<f64>]) -> Frame {
        let sk = &self.clip.skeleton;
        let n = sk.len();
        let reference = reference.min(self.clip.frames().saturating_sub(1));
        let root = self.frames.rig.root;
        let mut grot = vec![UnitQuaternion::identity(); n];
        let mut gpos = vec![Vector3::zeros(); n];
        let mut rotations = Vec::with_capacity(n);
        let mut translations = Vec::with_capacity(n);
        for j in 0..n {
            let (src_r, src_t) = (self.clip.rotation(reference, j), self.clip.translation(reference, j));
            let (pr, pp) =
                sk.joints[j].parent.map_or((UnitQuaternion::identity(), Vector3::zeros()), |p| (grot[p], gpos[p]));
            let (local, t, g) = match self.feature_of[j] {
                Some(f) => {
                    let g = globals[f];
                    let t = if f == root { pr.inverse() * (root_cm * self.units_per_cm - pp) } else { src_t };
                    (pr.inverse() * g, t, g)
                }
                None => (src_r, src_t, pr * src_r),
            };
            grot[j] = g;
            gpos[j] = pp + pr * t;
            rotations.push(local);
            translations.push(t);
        }
        Frame { rotations, translations }
    }

    /// World positions (cm) of the feature joints of a row of the source skeleton (FK of the whole file).
    pub fn feature_positions(&self, frame: &Frame) -> Vec<Vector3<f64>> {
        let (_, gpos) = self.globals(frame);
        let sk = &self.clip.skeleton;
        (0..sk.len()).filter(|&j| self.feature_of[j].is_some()).map(|j| gpos[j] / self.units_per_cm).collect()
    }

    /// World rotations of the feature joints of a row of the source skeleton, in the order of
    /// [`Self::feature_positions`] (file order, so the profile's root, an ancestor of the others, first).
    pub fn feature_rotations(&self, frame: &Frame) -> Vec<UnitQuaternion<f64>> {
        let (grot, _) = self.globals(frame);
        let sk = &self.clip.skeleton;
        (0..sk.len()).filter(|&j| self.feature_of[j].is_some()).map(|j| grot[j]).collect()
    }

    /// Forward kinematics of the whole file: every joint's world rotation and position (file units).
    fn globals(&self, frame: &Frame) -> (Vec<UnitQuaternion<f64>>, Vec<Vector3<f64>>) {
        let sk = &self.clip.skeleton;
        let mut grot = vec![UnitQuaternion::identity(); sk.len()];
        let mut gpos = vec![Vector3::zeros(); sk.len()];
        for (j, joint) in sk.joints.iter().enumerate() {
            let (r, t) = (frame.rotations[j], frame.translations[j]);
            match joint.parent {
                None => {
                    grot[j] = r;
                    gpos[j] = t;
                }
                Some(p) => {
                    gpos[j] = gpos[p] + grot[p] * t;
                    grot[j] = grot[p] * r;
                }
            }
        }
        (grot, gpos)
    }
}

/// Shape, finiteness and unit-quaternion checks of a clip built by anyone (the BVH reader's clips pass).
fn check_clip(clip: &Clip, which: &str) -> Result<(), ApiError> {
    let bad = |what: String| Err(ApiError::MalformedClip { which: which.into(), what });
    let j = clip.skeleton.len();
    if j == 0 {
        return bad("its skeleton has no joints".into());
    }
    if clip.rotations.len() != clip.translations.len() || clip.rotations.len() % j != 0 {
        return bad(format!(
            "{} rotations and {} translations for {j} joints; a clip holds (frames, joints) of each",
            clip.rotations.len(),
            clip.translations.len()
        ));
    }
    if clip.frames() == 0 {
        return bad("it has no frames".into());
    }
    if !(clip.frame_time.is_finite() && clip.frame_time > 0.0) {
        return bad(format!("its frame time {} is not a positive number of seconds", clip.frame_time));
    }
    for (i, (q, t)) in clip.rotations.iter().zip(&clip.translations).enumerate() {
        let norm = q.coords.norm();
        // 1e9 file units (10 000 km in cm) is no motion capture; beyond ~3e38 the f32 features overflow.
        let what = if !t.iter().all(|v| v.is_finite() && v.abs() < 1e9) {
            Some(format!("translation {t:?}"))
        } else if !q.coords.iter().all(|v| v.is_finite()) || !(0.5..2.0).contains(&norm) {
            Some(format!("rotation quaternion of norm {norm}"))
        } else {
            None
        };
        if let Some(what) = what {
            return Err(ApiError::NonFinite {
                which: which.into(),
                frame: i / j,
                joint: clip.skeleton.joints[i % j].name.clone(),
                what,
            });
        }
    }
    Ok(())
}

/// Binds a clip to a model (module docs, "Binding").
pub fn bind(model: &Model, clip: Clip, which: &str) -> Result<BoundClip, ApiError> {
    check_clip(&clip, which)?;
    let fps = model.fps();
    if (clip.fps() - fps).abs() > 1e-3 * fps {
        return Err(ApiError::Fps { which: which.into(), fps: clip.fps(), model_fps: fps });
    }
    // BVH files store the frame time rounded (bandai: 0.0333333 s). Within 0.1% the clip is taken at the
    // model's rate as it is: resampling it would shift frame i by ~1e-6 i frames and make frame indices
    // interpolate between the file's rows.
    let mut clip = clip;
    clip.frame_time = 1.0 / fps;
    let profile = &model.profile;
    let skel_err = |detail: String| ApiError::Skeleton { which: which.into(), profile: profile.name.clone(), detail };
    let bound = profile.check(&clip.skeleton).map_err(|e| skel_err(e.to_string()))?;
    let settings = Settings { fps, pae_input: model.pae.config.input, ..Settings::default() };
    let frames = clip_frames(&clip, profile, &settings).map_err(skel_err)?;
    let pose = &model.decoder.pose;
    if frames.skeleton.parents != pose.parents || frames.rig.root != pose.root || frames.rig.feet != pose.feet {
        return Err(skel_err(format!(
            "its {} feature joints ({}) are not in the order or hierarchy of the model's skeleton; export the clip with the joint order of the model's training data",
            frames.skeleton.joints.len(),
            frames.skeleton.joints.join(" ")
        )));
    }
    let parts = model.pae.config.parts;
    match frames.parts.get(&parts.to_string()) {
        Some(scheme) if scheme.iter().map(|p| &p.joints).eq(model.pae.config.part_joints.iter()) => {}
        _ => {
            return Err(skel_err(format!(
                "its {parts}-part body parts are not the model's (the profile changed since training)"
            )))
        }
    }
    let n = clip.joints();
    let mut feature_of = vec![None; n];
    let mut k = 0;
    for (j, slot) in feature_of.iter_mut().enumerate() {
        if !bound.static_joints.contains(&j) {
            *slot = Some(k);
            k += 1;
        }
    }
    Ok(BoundClip { which: which.into(), clip, frames, feature_of, units_per_cm: profile.units_per_cm })
}

/// The window frame of a transition whose context ends at frame `last` of `ctx` (module docs): facing of
/// frame `last`, centre the mean hip XZ of the `context` context frames and of `len` frames on the straight
/// line from the last context hip to `target_hip` (world, cm).
pub fn window_frame(ctx: &Motion, last: usize, context: usize, target_hip: &Vector3<f64>, len: usize) -> FacingFrame {
    let yaw = features::window_facing(&ctx.seq, ctx.rig, last, 1, 0).yaw;
    let first = last + 1 - context;
    let h_last = ctx.hip(last);
    let mut sum = Vector3::zeros();
    for t in first..=last {
        sum += ctx.hip(t);
    }
    // Σ_{j=1..L} (h_last + (h_target - h_last) j / L) = L h_last + (L + 1) / 2 (h_target - h_last)
    let l = len as f64;
    sum += h_last * l + (target_hip - h_last) * ((l + 1.0) / 2.0);
    let c = sum / (context as f64 + l);
    FacingFrame { yaw, center_xz: [c.x, c.z] }
}

/// `(len, S)` states of frames `start..start+len` of a motion in `facing`.
pub fn states(m: &Motion, start: usize, len: usize, facing: &FacingFrame, pose: &PoseLayout) -> Vec<f32> {
    let fl = features::FrameLayout { joints: m.seq.joints, feet: m.rig.feet.len() };
    let mut feats = vec![0.0f32; len * fl.width()];
    features::window_features(&m.seq, m.rig, m.contacts, start, len, facing, &mut feats);
    let s = pose.state_dim();
    let mut out = vec![0.0f32; len * s];
    for t in 0..len {
        pose.state_from_frame(&feats[t * fl.width()..(t + 1) * fl.width()], &fl, &mut out[t * s..(t + 1) * s]);
    }
    out
}

/// PAE labels of frames `centres` of `m`, each from the window centred on it within frames
/// `lo..m.seq.frames`, reflected at both ends of that range (`Pae::label_frames`, the windows of
/// `Pae::label_sequence` over that range). Velocities at `lo` use frame `lo - 1` when there is one.
fn label_range(model: &Model, m: &Motion, lo: usize, centres: std::ops::Range<usize>) -> SequenceLabels {
    let cfg = &model.pae.config;
    let n = m.seq.frames - lo;
    let facings = features::frame_facings(&m.seq, m.rig);
    let inputs: Vec<Vec<f32>> = cfg
        .part_joints
        .iter()
        .map(|j| {
            let mut out = vec![0.0; j.len() * cfg.input.per_joint() * n];
            features::part_inputs(&m.seq, m.rig, &facings, j, cfg.input, lo, n, &mut out);
            out
        })
        .collect();
    model.pae.label_frames(&model.pae_params, &inputs, n, centres.start - lo..centres.end - lo, &mut Vec::new())
}

/// `(n, 2P)` phase vectors of label frames `range` (relative to the labelled range).
fn phase_rows(labels: &SequenceLabels, m: usize, range: std::ops::Range<usize>) -> Vec<f32> {
    let parts = labels.amp.len();
    let w = parts * m;
    let (mut a, mut s) = (vec![0.0f32; w], vec![0.0f32; w]);
    let mut out = vec![0.0f32; range.len() * 2 * w];
    for (i, t) in range.enumerate() {
        for k in 0..parts {
            a[k * m..(k + 1) * m].copy_from_slice(&labels.amp[k][t * m..(t + 1) * m]);
            s[k * m..(k + 1) * m].copy_from_slice(&labels.shift[k][t * m..(t + 1) * m]);
        }
        phase_vector(&a, &s, &mut out[i * 2 * w..(i + 1) * 2 * w]);
    }
    out
}

/// `(context, 2P)` phase vectors of frames `last+1-context ..= last` (module docs, [`PhaseWindow`]).
pub fn context_phases(model: &Model, m: &Motion, last: usize, context: usize, window: PhaseWindow) -> Vec<f32> {
    let half = model.pae.config.window / 2;
    let first = last + 1 - context;
    if let (PhaseWindow::Online, Some(est)) = (window, &model.context_phase) {
        assert_eq!(est.config.context, context, "the estimator's context is the bundle's (checked at load)");
        return est.estimate(&model.pae_params, &m.until(last + 1).seq, m.rig, first);
    }
    let end = match window {
        PhaseWindow::Online => last + 1,
        PhaseWindow::Centered => (last + 1 + half).min(m.seq.frames),
    };
    let lo = first.saturating_sub(half);
    let labels = label_range(model, &m.until(end), lo, first..last + 1);
    phase_rows(&labels, model.pae.config.channels, 0..context)
}

/// The style encoder's input, channel-major `(C, frames - 1)`, of frames `start+1 .. start+frames` of `m`
/// (module docs): the phase vectors (C = 2P) for the paper's phase style encoder; for the motion-feature
/// ablation (`StyleInput::Motion`), RSMT's motion features z-scored with the trainer's fitted norm, exactly as
/// `train::sampler` builds its style clips. The caller checks that the motion has the frames.
pub fn style_input(model: &Model, m: &Motion, start: usize, frames: usize) -> Vec<f32> {
    if let Some(norm) = &model.style_norm {
        let facings = features::frame_facings(&m.seq, m.rig);
        let mut x = crate::models::style::motion_features_with(&m.seq, m.rig, &facings, start, frames);
        norm.apply(&mut x);
        return x;
    }
    let half = model.pae.config.window / 2;
    let end = (start + frames + half).min(m.seq.frames);
    let lo = start.saturating_sub(half);
    let labels = label_range(model, &m.until(end), lo, start + 1..start + frames);
    let rows = phase_rows(&labels, model.pae.config.channels, 0..frames - 1);
    let (t, c) = (frames - 1, rows.len() / (frames - 1));
    let mut out = vec![0.0f32; rows.len()];
    for f in 0..t {
        for ch in 0..c {
            out[ch * t + f] = rows[f * c + ch];
        }
    }
    out
}

/// Replaces part `part`'s channels of a style input ([`style_input`]'s layout) by those of `donor` (the same
/// layout): the part's phase channels, or for the motion-feature input the 12 feature channels of each of the
/// part's joints (the root has none: its motion is removed from the features).
pub fn swap_part(model: &Model, style: &mut [f32], donor: &[f32], part: usize) {
    assert_eq!(style.len(), donor.len(), "swap_part: the style inputs differ in size");
    let channels = if model.style_norm.is_some() {
        model.sampler.config.style_channels
    } else {
        2 * model.pae.config.channels * model.pae.config.parts
    };
    let t = style.len() / channels;
    let rows: Vec<usize> = if model.style_norm.is_some() {
        let root = model.pose_layout().root;
        let per = channels / crate::models::style::MOTION_PER_JOINT;
        let joints = model.pae.config.part_joints[part].iter().filter(|&&j| j != root);
        let ks: Vec<usize> = joints.map(|&j| if j > root { j - 1 } else { j }).collect();
        (0..crate::models::style::MOTION_PER_JOINT).flat_map(|c| ks.iter().map(move |k| c * per + k)).collect()
    } else {
        let m = model.pae.config.channels;
        (2 * m * part..2 * m * (part + 1)).collect()
    };
    for r in rows {
        style[r * t..(r + 1) * t].copy_from_slice(&donor[r * t..(r + 1) * t]);
    }
}

/// The profile root's world position (cm) and every feature joint's world rotation of a state; with `ik`,
/// the limb rotations are turned toward the state's predicted J_p positions ([`LimbIk`]).
pub fn state_to_world(
    state: &[f32], pose: &PoseLayout, facing: &FacingFrame, ik: Option<&LimbIk>,
) -> (Vector3<f64>, Vec<UnitQuaternion<f64>>) {
    let hp = &state[pose.hip_pos()];
    let root = facing.unpos(&Vector3::new(hp[0] as f64, hp[1] as f64, hp[2] as f64));
    let r0 = pose.rot().start;
    let mut rots: Vec<UnitQuaternion<f64>> = (0..pose.joints)
        .map(|j| {
            let r = &state[r0 + 6 * j..r0 + 6 * j + 6];
            facing.unrot(&sixd_to_quat(&[r[0] as f64, r[1] as f64, r[2] as f64, r[3] as f64, r[4] as f64, r[5] as f64]))
        })
        .collect();
    if let Some(ik) = ik {
        ik.apply(state, pose, facing, &root, &mut rots);
    }
    (root, rots)
}

/// Swing-only limb IK toward the BPMoE's own predicted positions: RSMT's evaluation post-process (METHOD
/// §10.7, "rotations are recomputed from the predicted positions, except at end effectors, joints with several
/// children, and the spine, neck and collars").
///
/// The BPMoE predicts the J_p joints' positions and every joint's rotation; FK of the rotations alone places
/// the limbs worse than those positions (measured on the shipped clips, 2-part `small` sampler at step 1300,
/// J_p joints over 20-40 generated frames: FK of the rotations 6.0-17.5 cm from the ground truth, the
/// predicted positions 2.5-16.8 cm, vertical error about half). So, parents first, each joint `j` whose single
/// child `c` is position-represented, and which is itself position-represented or heads a leg (a segment
/// holding a foot joint: the hips, not the collars or the neck), gets the smallest rotation that points its
/// bone to `c` at `c`'s predicted position: `G_j <- R(G_j o_c -> P_c - X_j) G_j`, with `X_j` FK of the
/// already corrected parents and `o_c` the character's bone offset. The twist of each rotation stays as
/// predicted; end effectors, the root and the spine keep their predicted rotations.
///
/// **The pelvis** ([`with_pelvis`](Self::with_pelvis), off unless asked for), first: the sampler hands the BPMoE the hip's rotation,
/// and the trained sampler gets it wrong. On the test split the hips' world rotation is about 20 degrees off
/// (median) at the first generated frame, while the spine, which the BPMoE predicts, is about right
/// (docs/API.md, "The pelvis"). The hip rotation is one more
/// input of the frozen BPMoE, and the sampler's losses weigh it as 2 of the 138 rotation entries, so training
/// uses it to steer the BPMoE rather than to place the pelvis. So the root's world rotation is rebuilt from its
/// child on the spine: `G_root = G_spine · D(w)`, where `D = G_spine⁻¹ G_root` is the root's rotation relative
/// to the spine. That relation is measured in the last context frame (`D_c`) and the target (`D_t`), and
/// `D(w)` runs from one to the other, `slerp(D_c, D_t, w)`, with `w` the transition's progress
/// ([`set_progress`](Self::set_progress), a smoothstep of the frame index as in landing). `D` is relative, so
/// it does not depend on the facing. The legs are then turned from the corrected pelvis as above. The state
/// the network continues from is untouched: only the output pose changes. What it costs: the network's hip
/// rotation also carries the pelvis' own swing, which follows the leg part's phase, and the rebuilt pelvis
/// follows the spine instead. So under a leg frequency edit the knees' lift keeps less of the edited rhythm
/// (`tests/edit_behaviour.rs`'s knee tests fail with it), which is why it is off by default.
#[derive(Clone, Debug, PartialEq)]
pub struct LimbIk {
    /// (joint, its child), parents first.
    pairs: Vec<(usize, usize)>,
    parents: Vec<Option<usize>>,
    root: usize,
    /// `(J)` bone offsets (cm) of the character.
    offsets: Vec<Vector3<f64>>,
    /// Slot of each joint among the J_p joints.
    slot: Vec<Option<usize>>,
    /// The root's child on the spine (None: a skeleton whose root has no child without a foot below it).
    spine: Option<usize>,
    /// The pelvis correction, when asked for ([`with_pelvis`](Self::with_pelvis)).
    pelvis: Option<Pelvis>,
}

/// The root's rotation relative to its spine child in the last context frame and the target, and the
/// progress between them.
#[derive(Clone, Debug, PartialEq)]
struct Pelvis {
    from: UnitQuaternion<f64>,
    to: UnitQuaternion<f64>,
    progress: f64,
}

impl LimbIk {
    /// The corrected joints of `pose`'s skeleton, with the character's bone offsets `(J)` in cm.
    pub fn new(pose: &PoseLayout, offsets: Vec<Vector3<f64>>) -> LimbIk {
        let n = pose.joints;
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (j, p) in pose.parents.iter().enumerate() {
            if let Some(p) = p {
                children[*p].push(j);
            }
        }
        let mut slot = vec![None; n];
        for (k, &j) in pose.pos_joints.iter().enumerate() {
            slot[j] = Some(k);
        }
        let heads_leg = |j: usize| {
            let mut q = j;
            loop {
                if pose.feet.contains(&q) {
                    return true;
                }
                match children[q].as_slice() {
                    [c] => q = *c,
                    _ => return false,
                }
            }
        };
        let pairs = (0..n)
            .filter(|&j| j != pose.root && pose.parents[j].is_some() && children[j].len() == 1)
            .map(|j| (j, children[j][0]))
            .filter(|&(j, c)| slot[c].is_some() && (slot[j].is_some() || heads_leg(j)))
            .collect();
        // The root's child on the spine: of the children with no foot below them, the one with the most
        // joints below it (Bandai: `Spine`, not the two legs).
        let below = |c: usize| {
            let mut n = 0usize;
            let mut foot = false;
            let mut stack = vec![c];
            while let Some(q) = stack.pop() {
                n += 1;
                foot |= pose.feet.contains(&q);
                stack.extend(children[q].iter().copied());
            }
            (n, foot)
        };
        let spine = children[pose.root]
            .iter()
            .copied()
            .map(|c| (c, below(c)))
            .filter(|(_, (_, foot))| !foot)
            .max_by_key(|(_, (n, _))| *n)
            .map(|(c, _)| c);
        LimbIk { pairs, parents: pose.parents.clone(), root: pose.root, offsets, slot, spine, pelvis: None }
    }

    /// With the pelvis correction (type docs), from the world rotations `(J)` of the last context frame and
    /// of the target. Unchanged for a skeleton without a spine child of the root.
    pub fn with_pelvis(mut self, context: &[UnitQuaternion<f64>], target: &[UnitQuaternion<f64>]) -> LimbIk {
        if let Some(sp) = self.spine {
            let rel = |g: &[UnitQuaternion<f64>]| g[sp].inverse() * g[self.root];
            self.pelvis = Some(Pelvis { from: rel(context), to: rel(target), progress: 0.0 });
        }
        self
    }

    /// Only the pelvis correction, no limb turned (a request with the pelvis correction but without limb IK).
    pub fn without_limbs(mut self) -> LimbIk {
        self.pairs.clear();
        self
    }

    /// The transition's progress for the pelvis correction: 0 at the context, 1 at the target.
    pub fn set_progress(&mut self, progress: f64) {
        if let Some(p) = &mut self.pelvis {
            p.progress = progress.clamp(0.0, 1.0);
        }
    }

    /// The root's child on the spine, which the pelvis correction follows.
    pub fn spine(&self) -> Option<usize> {
        self.spine
    }

    /// The (joint, child) pairs corrected, parents first.
    pub fn pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    fn apply(
        &self, state: &[f32], pose: &PoseLayout, facing: &FacingFrame, root: &Vector3<f64>,
        rots: &mut [UnitQuaternion<f64>],
    ) {
        let hp = &state[pose.hip_pos()];
        let predicted = |k: usize| {
            let v = |i: usize| (state[3 * k + i] + hp[i]) as f64;
            facing.unpos(&Vector3::new(v(0), v(1), v(2)))
        };
        if let (Some(p), Some(sp)) = (&self.pelvis, self.spine) {
            rots[self.root] = rots[sp] * crate::motion::rotation::slerp(&p.from, &p.to, p.progress);
        }
        let n = self.parents.len();
        let mut pos = vec![Vector3::zeros(); n];
        let mut next = self.pairs.iter().peekable();
        for j in 0..n {
            pos[j] = match self.parents[j] {
                Some(p) => pos[p] + rots[p] * self.offsets[j],
                None if j == self.root => *root,
                None => self.offsets[j],
            };
            while let Some(&&(pj, c)) = next.peek() {
                if pj != j {
                    break;
                }
                next.next();
                let cur = rots[j] * self.offsets[c];
                let want = predicted(self.slot[c].expect("pairs end at J_p joints")) - pos[j];
                if cur.norm() > 1e-6 && want.norm() > 1e-6 {
                    if let Some(r) = UnitQuaternion::rotation_between(&cur, &want) {
                        rots[j] = r * rots[j];
                    }
                }
            }
        }
    }
}

/// A target known by one pose only (the evaluation's queries): its velocity entries (the J_p joints' and the
/// hip's) set to the mean displacement per frame from `from` (the last context state) over `frames` frames.
pub fn set_mean_velocity(target: &mut [f32], from: &[f32], frames: usize, pose: &PoseLayout) {
    let n = frames.max(1) as f32;
    let (hp, hv, rp, vl) = (pose.hip_pos().start, pose.hip_vel().start, pose.rel_pos().start, pose.vel().start);
    for i in 0..3 {
        let dh = target[hp + i] - from[hp + i];
        target[hv + i] = dh / n;
        for k in 0..pose.jp() {
            // World displacement of J_p joint k: its hip-relative position moved plus the hip's move.
            let d = target[rp + 3 * k + i] - from[rp + 3 * k + i] + dh;
            target[vl + 3 * k + i] = d / n;
        }
    }
}
