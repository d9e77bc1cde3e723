//! Transitions: a request (context, target, length, style, seed, edits) in, world frames out, one per step.
//!
//! * **Context**: the `model.context_frames()` (10) frames of `Request::context` ending at `context_frame`;
//!   the first generated frame continues from `context_frame`. Their phases come from those frames alone (the
//!   bundle's context phase estimator; [`PhaseWindow`]): nothing after `context_frame` is read, unless the
//!   reference protocol's [`PhaseWindow::Centered`] is asked for.
//! * **Target**: frame `target_frame` of `Request::target`, as it stands in that clip's world coordinates
//!   (not moved next to the context). The N-th (last) generated frame should land on it.
//! * **Style**: `model.style_frames()` (120) frames of `Request::style` from `style_start`; a [`StyleSwap`]
//!   replaces one part's phases in it by another clip's (paper §4.3: "replaces the selected body part's phase
//!   with that of the target style").
//! * **Seed**: 0 is the mean behaviour (the latent noise ε is zero, as at test time in RSMT); any other seed
//!   draws ε ~ N(0, σ²) from `Rng::new(seed)`, so one seed always gives the same frames, bit for bit.
//! * **Edits** ([`Edits`]): per part, by the profile's part names, a scale of the phase amplitude and of the
//!   phase frequency (paper §4.4: Â, p̂ and F̂ of the part's channels are scaled before each phase update);
//!   [`Transition::set_edits`] changes them between steps.
//! * **Isolated edits** (the default, [`Edits::isolate`]): the edited phases reach the whole body through the
//!   sampler (it reads them and emits the BPMoE's latent), so on our trained models an edit of the legs also
//!   moves the arms about as much (measured in `tests/edit_behaviour.rs`). With `isolate`, an unedited copy
//!   of the sampler runs beside the edited one from the first edited step on (the two are the same chain
//!   until then, so the copy is exact), and each output frame takes the joints of every part edited so far
//!   from the edited chain and every other joint from the unedited one, each as its rotation relative to its
//!   parent ([`compose_parts`]): the other parts keep exactly the motion they would have had, riding on the
//!   edited parts they hang from. The root (position and rotation) follows the part that holds it. It costs
//!   a second sampler step per frame while any character of the batch is edited. `coupled()` gives the
//!   paper's behaviour (one chain, the whole body responds).
//! * **Corrections** ([`Corrections`]): what runs on the network's frames (limb IK, pelvis, steering, line
//!   tracking, landing, foot lock), one value with one documented default; `land` applies in `run()`.
//!
//! [`BatchTransition`] advances B requests of one length together (one sampler step for all B); frame k of
//! character b is the same as a [`Transition`] of that request alone gives, to float rounding (the batched
//! matrix products sum in another order).

use nalgebra::{UnitQuaternion, Vector3};

use super::bridge::{self, BoundClip, Frame, PhaseWindow};
use super::bundle::Model;
use super::corrections::Corrections;
use super::engine::{Engine, EngineInputs};
use super::footlock::FootLock;
use super::landing;
use super::steering::{RootSteer, RootTrack, Steering, Tracking};
use super::{ApiError, MAX_EDIT_SCALE, MAX_LENGTH};
use crate::data::features::FacingFrame;
use crate::models::sampler::PartEdits;
use crate::motion::Clip;
use crate::rng::Rng;

/// One part's edit. Scales are finite, from 0 to [`MAX_EDIT_SCALE`]; 1 leaves the part as the model generates it.
#[derive(Clone, Debug, PartialEq)]
pub struct PartEdit {
    pub part: String,
    /// Multiplies the part's phase amplitude (the size of its motion): 0.5 halves it, 2.5 as the paper's arms.
    pub amplitude: f32,
    /// Multiplies the part's phase frequency (the speed of its cycles).
    pub frequency: f32,
}

/// Per-part edits; parts not listed are unedited.
#[derive(Clone, Debug, PartialEq)]
pub struct Edits {
    pub parts: Vec<PartEdit>,
    /// Keep the unedited parts' motion as it would be without the edits (module docs, "Isolated edits");
    /// default true. False: the paper's single chain, where the whole body responds to an edited phase.
    pub isolate: bool,
}

impl Default for Edits {
    fn default() -> Self {
        Edits { parts: Vec::new(), isolate: true }
    }
}

impl Edits {
    pub fn none() -> Self {
        Edits::default()
    }

    /// The paper's behaviour: the edited phases drive one chain and every part may respond.
    pub fn coupled(mut self) -> Self {
        self.isolate = false;
        self
    }

    /// Sets [`Edits::isolate`].
    pub fn isolated(mut self, isolate: bool) -> Self {
        self.isolate = isolate;
        self
    }

    fn entry(&mut self, part: &str) -> &mut PartEdit {
        if let Some(i) = self.parts.iter().position(|e| e.part == part) {
            return &mut self.parts[i];
        }
        self.parts.push(PartEdit { part: part.to_string(), amplitude: 1.0, frequency: 1.0 });
        self.parts.last_mut().expect("just pushed")
    }

    /// Sets the amplitude scale of `part` (names are checked when the edits are applied).
    pub fn amplitude(mut self, part: &str, scale: f32) -> Self {
        self.entry(part).amplitude = scale;
        self
    }

    /// Sets the frequency scale of `part`.
    pub fn frequency(mut self, part: &str, scale: f32) -> Self {
        self.entry(part).frequency = scale;
        self
    }

    /// `(parts)` amplitude and frequency scales in the model's part order.
    fn resolve(&self, model: &Model) -> Result<(Vec<f32>, Vec<f32>), ApiError> {
        let names = model.part_names();
        let (mut amp, mut freq) = (vec![1.0f32; names.len()], vec![1.0f32; names.len()]);
        let mut seen = vec![false; names.len()];
        for e in &self.parts {
            let k = part_index(model, &e.part)?;
            if seen[k] {
                return Err(ApiError::BadEdit {
                    part: e.part.clone(),
                    what: "it is edited twice; list each part once".into(),
                });
            }
            seen[k] = true;
            for (what, v) in [("amplitude", e.amplitude), ("frequency", e.frequency)] {
                if !(v.is_finite() && (0.0..=MAX_EDIT_SCALE).contains(&v)) {
                    return Err(ApiError::BadEdit {
                        part: e.part.clone(),
                        what: format!(
                            "the {what} scale {v} must be a finite number from 0 to {MAX_EDIT_SCALE} (1 = unchanged)"
                        ),
                    });
                }
            }
            (amp[k], freq[k]) = (e.amplitude, e.frequency);
        }
        Ok((amp, freq))
    }
}

fn part_index(model: &Model, name: &str) -> Result<usize, ApiError> {
    let names = model.part_names();
    names
        .iter()
        .position(|n| n == name)
        .ok_or_else(|| ApiError::UnknownPart { name: name.to_string(), known: names.join(", ") })
}

/// Style swap (paper §4.3): part `part`'s channels of the style input come from `clip`'s frames
/// `start..start + model.style_frames()` instead of the style clip's.
#[derive(Clone, Debug)]
pub struct StyleSwap {
    pub part: String,
    pub clip: Clip,
    pub start: usize,
}

/// Everything one transition needs. Build with [`Request::new`] and set the optional fields.
#[derive(Clone, Debug)]
pub struct Request {
    /// The clip the context comes from, and its last context frame.
    pub context: Clip,
    pub context_frame: usize,
    /// The clip of the target keyframe and its frame (in that clip's own world coordinates).
    pub target: Clip,
    pub target_frame: usize,
    /// N >= 1 frames to generate; the last lands on the target.
    pub length: usize,
    pub style: Clip,
    /// First frame of the 120 style frames (default 0).
    pub style_start: usize,
    /// 0: the mean behaviour (no latent noise); otherwise the seed of the noise.
    pub seed: u64,
    pub swaps: Vec<StyleSwap>,
    /// Edits of the first step (change them later with `set_edits`).
    pub edits: Edits,
    /// Which frames the context phases read (default [`PhaseWindow::Online`]: none after the context).
    pub phase_window: PhaseWindow,
    /// What runs on the network's frames: limb IK, pelvis, steering, tracking, landing, foot lock
    /// ([`Corrections`]; default [`Corrections::default`]).
    pub corrections: Corrections,
}

impl Request {
    pub fn new(
        context: Clip, context_frame: usize, target: Clip, target_frame: usize, length: usize, style: Clip,
    ) -> Self {
        Request {
            context,
            context_frame,
            target,
            target_frame,
            length,
            style,
            style_start: 0,
            seed: 0,
            swaps: Vec::new(),
            edits: Edits::none(),
            phase_window: PhaseWindow::default(),
            corrections: Corrections::default(),
        }
    }
}

/// One character's state-space inputs, ready for the engine.
pub(crate) struct Prepared {
    pub facing: FacingFrame,
    /// `(ctx, S)`, `(ctx, 2P)`, `(S)`, `(2P, T_style - 1)`, `(2E)`.
    pub states: Vec<f32>,
    pub phases: Vec<f32>,
    pub target: Vec<f32>,
    pub style: Vec<f32>,
    pub noise: Vec<f32>,
    /// `(parts)` edit scales, and whether the edits are isolated.
    pub amp: Vec<f32>,
    pub freq: Vec<f32>,
    pub isolate: bool,
    /// The character's limb IK (None: FK of the predicted rotations).
    pub ik: Option<bridge::LimbIk>,
    /// The character's foot lock (None: the feet as the network places them).
    pub foot_lock: Option<FootLock>,
    /// The character's steering (None: the network's own root path).
    pub steering: Option<Steering>,
    /// The character's line tracking (None: off).
    pub tracking: Option<Tracking>,
}

/// The latent noise of a seed (module docs).
pub(crate) fn noise_of(model: &Model, seed: u64) -> Vec<f32> {
    if seed == 0 {
        vec![0.0; model.sampler.noise_dim()]
    } else {
        model.sampler.draw_noise(1, &mut Rng::new(seed))
    }
}

fn frame_in(which: &str, what: &str, frame: usize, frames: usize, lo: usize) -> Result<(), ApiError> {
    if frame >= lo && frame < frames {
        return Ok(());
    }
    let range = if frames <= lo {
        format!("at least {lo} (the clip is too short: it needs {} frames)", lo + 1)
    } else {
        format!("between {lo} and {}", frames - 1)
    };
    Err(ApiError::FrameOutOfRange { which: which.into(), what: what.into(), frame, frames, range })
}

fn same_joints(a: &BoundClip, b: &BoundClip) -> Result<(), ApiError> {
    if a.frames.skeleton.joints == b.frames.skeleton.joints {
        return Ok(());
    }
    let first = a.frames.skeleton.joints.iter().zip(&b.frames.skeleton.joints).find(|(x, y)| x != y);
    let detail = match first {
        Some((x, y)) => format!("{x} in the context, {y} in the {}", b.which),
        None => format!("{} vs {} joints", a.frames.skeleton.joints.len(), b.frames.skeleton.joints.len()),
    };
    Err(ApiError::SkeletonsDiffer { which: b.which.clone(), detail })
}

fn style_of(model: &Model, c: &BoundClip, start: usize) -> Result<Vec<f32>, ApiError> {
    let need = model.style_frames();
    if start + need > c.len() {
        return Err(ApiError::TooShort {
            which: c.which.clone(),
            start,
            available: c.len().saturating_sub(start),
            need,
            seconds: need as f64 / model.fps(),
            fps: model.fps(),
        });
    }
    Ok(bridge::style_input(model, &c.motion(), start, need))
}

/// What a character keeps to turn states into frames of its source skeleton.
struct Character {
    context: BoundClip,
    last: usize,
    target_positions: Vec<Vector3<f64>>,
    /// The target keyframe as a world pose (root position cm, feature joints' world rotations): what
    /// [`BatchTransition::run`] warps the last frame onto when `land` is set.
    target_world: WorldPose,
    /// [`Corrections::land`].
    land: bool,
}

/// The style inputs a batch's start has computed, by style clip (as bound) and start frame. Running the phase
/// autoencoder over a clip's 120 style frames is most of a transition's start (about 60 ms of one core for
/// the shipped bundle); a crowd of characters that share a few style clips pays it once per clip.
#[derive(Default)]
struct StyleMemo {
    done: Vec<(Clip, usize, Vec<f32>)>,
}

impl StyleMemo {
    /// [`style_of`], or its earlier result for an equal clip and start.
    fn style_of(&mut self, model: &Model, c: &BoundClip, start: usize) -> Result<Vec<f32>, ApiError> {
        if let Some((_, _, s)) = self.done.iter().find(|(clip, st, _)| *st == start && *clip == c.clip) {
            return Ok(s.clone());
        }
        let s = style_of(model, c, start)?;
        self.done.push((c.clip.clone(), start, s.clone()));
        Ok(s)
    }
}

fn prepare(model: &Model, req: Request, memo: &mut StyleMemo) -> Result<(Prepared, Character), ApiError> {
    if req.length == 0 || req.length > MAX_LENGTH {
        return Err(ApiError::Length { length: req.length, max: MAX_LENGTH });
    }
    let corr = req.corrections;
    corr.check()?;
    let (amp, freq) = req.edits.resolve(model)?;
    let ctx_n = model.context_frames();
    let context = bridge::bind(model, req.context, "context")?;
    frame_in("context", "the last context", req.context_frame, context.len(), ctx_n - 1)?;
    let target = bridge::bind(model, req.target, "target")?;
    same_joints(&context, &target)?;
    frame_in("target", "the target", req.target_frame, target.len(), 0)?;
    let style_clip = bridge::bind(model, req.style, "style")?;
    same_joints(&context, &style_clip)?;
    let mut style = memo.style_of(model, &style_clip, req.style_start)?;
    let mut swapped = vec![false; model.part_names().len()];
    for sw in req.swaps {
        let k = part_index(model, &sw.part)?;
        if swapped[k] {
            return Err(ApiError::BadEdit { part: sw.part, what: "it is swapped twice; swap each part once".into() });
        }
        swapped[k] = true;
        let donor = bridge::bind(model, sw.clip, &format!("style swap of part {}", sw.part))?;
        same_joints(&context, &donor)?;
        let d = memo.style_of(model, &donor, sw.start)?;
        bridge::swap_part(model, &mut style, &d, k);
    }
    let pose = &model.decoder.pose;
    let (cm, tm) = (context.motion(), target.motion());
    let last = req.context_frame;
    let facing = bridge::window_frame(&cm, last, ctx_n, &tm.hip(req.target_frame), req.length);
    let states = bridge::states(&cm, last + 1 - ctx_n, ctx_n, &facing, pose);
    let phases = bridge::context_phases(model, &cm, last, ctx_n, req.phase_window);
    let target_state = bridge::states(&tm, req.target_frame, 1, &facing, pose);
    let target_positions: Vec<Vector3<f64>> = (0..tm.seq.joints).map(|j| tm.seq.pos(req.target_frame, j)).collect();
    let offsets: Vec<Vector3<f64>> = context
        .frames
        .skeleton
        .offsets_cm
        .iter()
        .map(|o| Vector3::new(o[0] as f64, o[1] as f64, o[2] as f64))
        .collect();
    let world_rots = |m: &bridge::Motion, t: usize| (0..m.seq.joints).map(|j| m.seq.rot(t, j)).collect::<Vec<_>>();
    let ik = limb_ik(&corr, pose, &offsets, || (world_rots(&cm, last), world_rots(&tm, req.target_frame)));
    let foot_lock = if corr.foot_lock {
        let ctx_pos: Vec<Vector3<f64>> = (last + 1 - ctx_n..=last)
            .flat_map(|t| (0..cm.seq.joints).map(move |j| (t, j)))
            .map(|(t, j)| cm.seq.pos(t, j))
            .collect();
        FootLock::new(pose, offsets, &ctx_pos, &target_positions, req.length)
    } else {
        None
    };
    let prep = Prepared {
        facing,
        states,
        phases,
        target: target_state,
        style,
        noise: noise_of(model, req.seed),
        amp,
        freq,
        isolate: req.edits.isolate,
        ik,
        foot_lock,
        steering: corr.steering,
        tracking: corr.tracking,
    };
    let target_world: WorldPose =
        (tm.hip(req.target_frame), (0..tm.seq.joints).map(|j| tm.seq.rot(req.target_frame, j)).collect());
    Ok((prep, Character { context, last, target_positions, target_world, land: corr.land }))
}

/// The limb IK the corrections ask for (None: FK of the predicted rotations): limbs turned toward the
/// predicted positions with `limb_ik`, the pelvis rebuilt from the spine with `pelvis_from_spine`, between
/// the world rotations `pelvis_ends()` gives (the last context frame's, the target's).
pub(crate) fn limb_ik(
    corr: &Corrections, pose: &crate::models::moe::PoseLayout, offsets: &[Vector3<f64>],
    pelvis_ends: impl FnOnce() -> (Vec<UnitQuaternion<f64>>, Vec<UnitQuaternion<f64>>),
) -> Option<bridge::LimbIk> {
    (corr.limb_ik || corr.pelvis_from_spine).then(|| {
        let ik = bridge::LimbIk::new(pose, offsets.to_vec());
        let ik = if corr.pelvis_from_spine {
            let (from, to) = pelvis_ends();
            ik.with_pelvis(&from, &to)
        } else {
            ik
        };
        if corr.limb_ik {
            ik
        } else {
            ik.without_limbs()
        }
    })
}

/// One generated frame in the world: the profile root's position (cm) and every feature joint's rotation.
pub(crate) type WorldPose = (Vector3<f64>, Vec<UnitQuaternion<f64>>);

/// The state-space batch shared by the clip API and the evaluation: B prepared characters of one length,
/// stepped together, each step's states turned into world globals.
pub(crate) struct WorldBatch<'m> {
    model: &'m Model,
    /// The chain that carries the edits.
    engine: Engine<'m>,
    /// The unedited chain of isolated edits: a copy of `engine` made before the first step in which some
    /// character has an isolated edit (the chains are identical until then); `None` until that step.
    plain: Option<Engine<'m>>,
    /// `(B, S)` the unedited chain's last states.
    plain_out: Vec<f32>,
    /// Per character: whether its edits are isolated, and per part whether it has been edited at any step
    /// so far (once edited, a part keeps coming from the edited chain, so undoing an edit does not jump).
    isolate: Vec<bool>,
    edited: Vec<Vec<bool>>,
    facings: Vec<FacingFrame>,
    iks: Vec<Option<bridge::LimbIk>>,
    locks: Vec<Option<FootLock>>,
    steers: Vec<Option<RootSteer>>,
    tracks: Vec<Option<RootTrack>>,
    edits: PartEdits,
    len: usize,
    produced: usize,
    /// `(B, S)` the last step's states.
    out: Vec<f32>,
}

impl<'m> WorldBatch<'m> {
    pub fn start(model: &'m Model, chars: &[Prepared], len: usize) -> Self {
        let (b, cfg) = (chars.len(), &model.sampler.config);
        let (s, ctx, p2) = (cfg.state_dim, cfg.context, 2 * cfg.phase_channels());
        let mut context = vec![0.0f32; ctx * b * s];
        let mut phases = vec![0.0f32; ctx * b * p2];
        for (bi, c) in chars.iter().enumerate() {
            for t in 0..ctx {
                context[(t * b + bi) * s..(t * b + bi + 1) * s].copy_from_slice(&c.states[t * s..(t + 1) * s]);
                phases[(t * b + bi) * p2..(t * b + bi + 1) * p2].copy_from_slice(&c.phases[t * p2..(t + 1) * p2]);
            }
        }
        let cat =
            |f: &dyn Fn(&Prepared) -> &[f32]| chars.iter().flat_map(|c| f(c).iter().copied()).collect::<Vec<f32>>();
        let (target, style, noise) = (cat(&|c| &c.target), cat(&|c| &c.style), cat(&|c| &c.noise));
        let inputs = EngineInputs {
            batch: b,
            len,
            context: &context,
            context_phases: &phases,
            target: &target,
            style: &style,
            style_frames: model.style_frames() - 1,
            noise: &noise,
        };
        let engine = Engine::start(model, &inputs);
        let edits =
            PartEdits { amp_scale: cat(&|c| &c.amp), freq_scale: cat(&|c| &c.freq), phase_override: Vec::new() };
        let parts = model.part_names().len();
        let pose = &model.decoder.pose;
        let (hp, hv) = (pose.hip_pos(), pose.hip_vel());
        let steers = chars
            .iter()
            .map(|c| {
                let st = c.steering?;
                let ground = |x: &[f32]| [x[0], x[2]];
                let vels: Vec<[f32; 2]> = c.states.chunks_exact(s).map(|x| ground(&x[hv.clone()])).collect();
                Some(RootSteer::new(st, ground(&c.target[hp.clone()]), &vels, len))
            })
            .collect();
        let tracks = chars
            .iter()
            .map(|c| {
                let t = c.tracking?;
                let last = &c.states[c.states.len() - s..];
                let heights: Vec<f32> = c.states.chunks_exact(s).map(|x| x[hp.start + 1]).collect();
                let at = |x: &[f32]| [x[hp.start], x[hp.start + 1], x[hp.start + 2]];
                Some(RootTrack::new(t, at(last), at(&c.target), &heights, len))
            })
            .collect();
        WorldBatch {
            model,
            engine,
            plain: None,
            plain_out: Vec::new(),
            isolate: chars.iter().map(|c| c.isolate).collect(),
            edited: vec![vec![false; parts]; b],
            facings: chars.iter().map(|c| c.facing).collect(),
            iks: chars.iter().map(|c| c.ik.clone()).collect(),
            locks: chars.iter().map(|c| c.foot_lock.clone()).collect(),
            steers,
            tracks,
            edits,
            len,
            produced: 0,
            out: vec![0.0; b * s],
        }
    }

    fn set_scales(&mut self, character: usize, amp: &[f32], freq: &[f32], isolate: bool) {
        let parts = amp.len();
        self.edits.amp_scale[character * parts..(character + 1) * parts].copy_from_slice(amp);
        self.edits.freq_scale[character * parts..(character + 1) * parts].copy_from_slice(freq);
        self.isolate[character] = isolate;
    }

    /// Marks the parts each character edits in this step; true when some character's edits are isolated.
    fn note_edits(&mut self) -> bool {
        let parts = self.model.part_names().len();
        let mut any = false;
        for (c, edited) in self.edited.iter_mut().enumerate() {
            for (k, e) in edited.iter_mut().enumerate() {
                let i = c * parts + k;
                *e |= self.edits.amp_scale[i] != 1.0 || self.edits.freq_scale[i] != 1.0;
            }
            any |= self.isolate[c] && edited.iter().any(|&e| e);
        }
        any
    }

    /// The next frame of every character as (root world position cm, feature joints' world rotations).
    pub fn step(&mut self) -> Option<Vec<WorldPose>> {
        let mut world = self.step_unlocked()?;
        self.lock_feet(&mut world);
        Some(world)
    }

    /// Every remaining frame of every character, `[character][frame]`: those with a target in `land_on`
    /// warped onto it ([`landing::land`]; the frames before this call are not changed, the warp spreads over
    /// the ones returned), then every character's foot lock run over its frames in order (on the warped
    /// frames, so the warp does not drag a planted foot; the lock keeps the last frame on the target).
    /// Without landing this gives what [`step`](Self::step) gives frame by frame: the lock reads only the
    /// frames it is given, in order.
    pub fn run(&mut self, land_on: &[Option<&WorldPose>]) -> Vec<Vec<WorldPose>> {
        let mut worlds: Vec<Vec<WorldPose>> = vec![Vec::new(); self.facings.len()];
        while let Some(poses) = self.step_unlocked() {
            for (w, p) in worlds.iter_mut().zip(poses) {
                w.push(p);
            }
        }
        for (poses, target) in worlds.iter_mut().zip(land_on) {
            if let Some(target) = target {
                landing::land(poses, target);
            }
        }
        // The locks, frame by frame across the characters (each lock is stateful and must see its frames in
        // order).
        let frames = worlds.first().map_or(0, Vec::len);
        for f in 0..frames {
            let mut frame: Vec<WorldPose> = worlds.iter().map(|w| w[f].clone()).collect();
            self.lock_feet(&mut frame);
            for (w, p) in worlds.iter_mut().zip(frame) {
                w[f] = p;
            }
        }
        worlds
    }

    /// Applies each character's foot lock (if it has one) to its pose of the next frame, in order: what
    /// [`step`](Self::step) does after the network's frame, and what a caller that post-processes the
    /// unlocked frames first (the landing warp) does afterwards, once per frame.
    pub fn lock_feet(&mut self, world: &mut [WorldPose]) {
        for ((root, rots), lock) in world.iter_mut().zip(&mut self.locks) {
            if let Some(lock) = lock {
                lock.apply(root, rots);
            }
        }
    }

    /// Moves each steered character's root by its correction ([`steering`](super::steering)), then each
    /// tracked character's by its own ([`Tracking`]), in the output and in the state the next step starts from
    /// (tracking's height in the output only); the unedited chain of isolated edits gets the same shifts, so
    /// the two chains keep one root path.
    fn steer(&mut self, s: usize) {
        let pose = &self.model.decoder.pose;
        let (hp, hv) = (pose.hip_pos(), pose.hip_vel());
        for (b, steer) in self.steers.iter_mut().enumerate() {
            let Some(steer) = steer else { continue };
            let row = &self.out[b * s..(b + 1) * s];
            let c = steer.correction([row[hp.start], row[hp.start + 2]], [row[hv.start], row[hv.start + 2]]);
            let shift = |x: &mut [f32]| {
                x[b * s + hp.start] += c[0];
                x[b * s + hp.start + 2] += c[1];
            };
            shift(&mut self.out);
            shift(self.engine.state_mut());
            if let Some(plain) = &mut self.plain {
                shift(&mut self.plain_out);
                shift(plain.state_mut());
            }
        }
        for (b, track) in self.tracks.iter_mut().enumerate() {
            let Some(track) = track else { continue };
            let row = &self.out[b * s + hp.start..b * s + hp.start + 3];
            let (c, dy) = track.correction([row[0], row[1], row[2]]);
            let shift = |x: &mut [f32]| {
                x[b * s + hp.start] += c[0];
                x[b * s + hp.start + 2] += c[1];
            };
            shift(&mut self.out);
            shift(self.engine.state_mut());
            // The height moves in the output only (`Tracking`): the state keeps the network's own.
            self.out[b * s + hp.start + 1] += dy;
            if let Some(plain) = &mut self.plain {
                shift(&mut self.plain_out);
                shift(plain.state_mut());
                self.plain_out[b * s + hp.start + 1] += dy;
            }
        }
    }

    /// [`step`](Self::step) without the foot lock.
    pub fn step_unlocked(&mut self) -> Option<Vec<WorldPose>> {
        if self.produced >= self.len {
            return None;
        }
        if self.note_edits() && self.plain.is_none() {
            self.plain = Some(self.engine.clone());
            self.plain_out = vec![0.0; self.out.len()];
        }
        self.engine.step(&self.edits, &mut self.out);
        if let Some(plain) = &mut self.plain {
            plain.step(&PartEdits::none(), &mut self.plain_out);
        }
        self.produced += 1;
        let pose = &self.model.decoder.pose;
        let s = pose.state_dim();
        self.steer(s);
        let part_joints = &self.model.pae.config.part_joints;
        let mut world: Vec<WorldPose> = Vec::with_capacity(self.facings.len());
        let progress = landing::landing_weight(self.produced, self.len);
        for (b, f) in self.facings.iter().enumerate() {
            if let Some(ik) = &mut self.iks[b] {
                ik.set_progress(progress);
            }
            let ik = self.iks[b].as_ref();
            let main = bridge::state_to_world(&self.out[b * s..(b + 1) * s], pose, f, ik);
            let edited = &self.edited[b];
            if !(self.isolate[b] && edited.iter().any(|&e| e) && self.plain.is_some()) {
                world.push(main);
                continue;
            }
            let shadow = bridge::state_to_world(&self.plain_out[b * s..(b + 1) * s], pose, f, ik);
            let mut from_main = vec![false; pose.joints];
            for (k, joints) in part_joints.iter().enumerate() {
                if edited[k] {
                    for &j in joints {
                        from_main[j] = true;
                    }
                }
            }
            world.push(compose_parts(&pose.parents, pose.root, &from_main, &main, &shadow));
        }
        Some(world)
    }
}

/// One pose from two: joint `j` takes its rotation relative to its parent from `main` where `from_main[j]`,
/// else from `shadow`, and the root its position and rotation likewise; world rotations are rebuilt parents
/// first, `G_j = G_parent(j) · (S_parent(j)⁻¹ · S_j)` with `S` the source pose's world rotations. A joint
/// whose whole chain to the root comes from one source gets exactly that source's world rotation.
pub(crate) fn compose_parts(
    parents: &[Option<usize>], root: usize, from_main: &[bool], main: &WorldPose, shadow: &WorldPose,
) -> WorldPose {
    let src = |j: usize| if from_main[j] { main } else { shadow };
    let position = src(root).0;
    let mut rots: Vec<UnitQuaternion<f64>> = Vec::with_capacity(parents.len());
    for (j, parent) in parents.iter().enumerate() {
        let (_, s) = src(j);
        rots.push(match parent {
            None => s[j],
            Some(p) => rots[*p] * (s[*p].inverse() * s[j]),
        });
    }
    (position, rots)
}

/// B transitions of one length advanced together.
pub struct BatchTransition<'m> {
    model: &'m Model,
    world: WorldBatch<'m>,
    chars: Vec<Character>,
}

impl<'m> BatchTransition<'m> {
    /// Validates and prepares every request (an error names the character), then runs the sampler's
    /// per-transition work (style and target encoders, LSTM warm-up over the context) for all of them.
    pub fn start(model: &'m Model, requests: Vec<Request>) -> Result<Self, ApiError> {
        let Some(len) = requests.first().map(|r| r.length) else {
            return Err(ApiError::Batch { what: "a batch needs at least one request".into() });
        };
        if let Some((i, r)) = requests.iter().enumerate().find(|(_, r)| r.length != len) {
            return Err(ApiError::Batch {
                what: format!(
                    "every transition of a batch has one length: character 0 asks for {len} frames, character {i} for {}; run them in separate batches",
                    r.length
                ),
            });
        }
        let mut preps = Vec::with_capacity(requests.len());
        let mut chars = Vec::with_capacity(requests.len());
        let mut memo = StyleMemo::default();
        for (i, r) in requests.into_iter().enumerate() {
            let (p, c) = prepare(model, r, &mut memo).map_err(|e| e.of_character(i))?;
            preps.push(p);
            chars.push(c);
        }
        let world = WorldBatch::start(model, &preps, len);
        Ok(BatchTransition { model, world, chars })
    }

    /// Characters B.
    pub fn batch(&self) -> usize {
        self.chars.len()
    }

    /// N, the frames each transition generates.
    pub fn length(&self) -> usize {
        self.world.len
    }

    /// Frames generated so far.
    pub fn generated(&self) -> usize {
        self.world.produced
    }

    pub fn done(&self) -> bool {
        self.world.produced >= self.world.len
    }

    /// Replaces character `character`'s edits from the next step on.
    pub fn set_edits(&mut self, character: usize, edits: &Edits) -> Result<(), ApiError> {
        if character >= self.chars.len() {
            return Err(ApiError::Batch {
                what: format!("character {character} does not exist; the batch has {}", self.chars.len()),
            });
        }
        let (amp, freq) = edits.resolve(self.model).map_err(|e| e.of_character(character))?;
        self.world.set_scales(character, &amp, &freq, edits.isolate);
        Ok(())
    }

    /// Sets character `character`'s [`Corrections::land`] after the start: the warp is read in
    /// [`run`](Self::run) only, so it may change until then (the other corrections run from the first step).
    pub fn set_land(&mut self, character: usize, land: bool) -> Result<(), ApiError> {
        let n = self.chars.len();
        let c = self.chars.get_mut(character).ok_or_else(|| ApiError::Batch {
            what: format!("character {character} does not exist; the batch has {n}"),
        })?;
        c.land = land;
        Ok(())
    }

    /// The next frame of every character (`None` once all N frames are out): the network's frame with the
    /// online corrections; [`Corrections::land`] applies in [`run`](Self::run) only (it needs the last frame).
    pub fn step(&mut self) -> Option<Vec<Frame>> {
        let world = self.world.step()?;
        Some(
            world
                .iter()
                .zip(&self.chars)
                .map(|((root, rots), c)| c.context.frame_from_world(c.last, root, rots))
                .collect(),
        )
    }

    /// The remaining frames: `[character][frame]`. A character whose corrections `land` gets its frames warped
    /// so that its last frame is its target keyframe exactly ([`landing`]: the root's and every joint's miss at
    /// the last frame, spread over the frames by a smoothstep, none at the context). Landing is not online: it
    /// runs every remaining step before returning, and frames already taken with [`step`](Self::step) (which
    /// does not warp) are not changed; the warp spreads over the remaining ones. With the foot lock on too,
    /// the lock runs on the warped frames (so the warp does not drag a planted foot; the lock keeps the last
    /// frame on the target).
    pub fn run(&mut self) -> Vec<Vec<Frame>> {
        let land_on: Vec<Option<&WorldPose>> = self.chars.iter().map(|c| c.land.then_some(&c.target_world)).collect();
        let worlds = self.world.run(&land_on);
        worlds
            .into_iter()
            .zip(&self.chars)
            .map(|(poses, c)| poses.iter().map(|(root, rots)| c.context.frame_from_world(c.last, root, rots)).collect())
            .collect()
    }

    fn character(&self, character: usize) -> Result<&Character, ApiError> {
        self.chars.get(character).ok_or_else(|| ApiError::Batch {
            what: format!("character {character} does not exist; the batch has {}", self.chars.len()),
        })
    }

    fn check_frames(c: &Character, frames: &[Frame]) -> Result<(), ApiError> {
        let j = c.context.clip.joints();
        match frames.iter().position(|f| f.rotations.len() != j || f.translations.len() != j) {
            None => Ok(()),
            Some(i) => Err(ApiError::Batch {
                what: format!(
                    "frame {i} does not have the context skeleton's {j} joints; pass frames this transition generated"
                ),
            }),
        }
    }

    /// Mean distance (cm) over the feature joints between `frame` of character `character` (FK with the
    /// context clip's bones) and the target keyframe (FK with the target clip's bones).
    pub fn target_error_cm(&self, character: usize, frame: &Frame) -> Result<f64, ApiError> {
        let c = self.character(character)?;
        Self::check_frames(c, std::slice::from_ref(frame))?;
        let pos = c.context.feature_positions(frame);
        Ok(pos.iter().zip(&c.target_positions).map(|(a, b)| (a - b).norm()).sum::<f64>() / pos.len() as f64)
    }

    /// Character `character`'s context frames (as in the source clip; with `with_context`) followed by
    /// `generated`, as a clip of the context clip's skeleton at the model's frame rate (for `motion::bvh::write`).
    pub fn to_clip(&self, character: usize, generated: &[Frame], with_context: bool) -> Result<Clip, ApiError> {
        let c = self.character(character)?;
        Self::check_frames(c, generated)?;
        let ctx = self.model.context_frames();
        let mut frames: Vec<Frame> = Vec::new();
        if with_context {
            frames.extend((c.last + 1 - ctx..=c.last).map(|f| Frame::of_clip(&c.context.clip, f)));
        }
        frames.extend_from_slice(generated);
        Ok(bridge::frames_to_clip(&c.context.clip.skeleton, 1.0 / self.model.fps(), &c.context.clip.name, &frames))
    }

    /// `(B, 2P)` the phase vectors the last step produced (for plots of what an edit does).
    pub fn phases(&self) -> &[f32] {
        self.world.engine.phase()
    }
}

/// One transition: a [`BatchTransition`] of one character.
pub struct Transition<'m> {
    inner: BatchTransition<'m>,
}

impl<'m> Transition<'m> {
    pub fn start(model: &'m Model, request: Request) -> Result<Self, ApiError> {
        let inner = BatchTransition::start(model, vec![request]).map_err(|e| match e {
            ApiError::Character { source, .. } => *source,
            e => e,
        })?;
        Ok(Transition { inner })
    }

    pub fn length(&self) -> usize {
        self.inner.length()
    }

    pub fn generated(&self) -> usize {
        self.inner.generated()
    }

    pub fn done(&self) -> bool {
        self.inner.done()
    }

    /// Replaces the edits from the next step on.
    pub fn set_edits(&mut self, edits: &Edits) -> Result<(), ApiError> {
        self.inner.set_edits(0, edits).map_err(|e| match e {
            ApiError::Character { source, .. } => *source,
            e => e,
        })
    }

    /// The next generated frame (`None` once all N are out), with the online corrections; `land` applies in
    /// [`run`](Self::run) only ([`BatchTransition::step`]).
    pub fn step(&mut self) -> Option<Frame> {
        self.inner.step().map(|mut v| v.remove(0))
    }

    /// The remaining generated frames, warped onto the target keyframe when the corrections `land`
    /// ([`BatchTransition::run`]).
    pub fn run(&mut self) -> Vec<Frame> {
        self.inner.run().remove(0)
    }

    /// Mean distance (cm) over the feature joints between `frame` and the target keyframe.
    pub fn target_error_cm(&self, frame: &Frame) -> Result<f64, ApiError> {
        self.inner.target_error_cm(0, frame)
    }

    /// The context frames (with `with_context`) followed by `generated`, as a clip of the context clip's
    /// skeleton at the model's frame rate.
    pub fn to_clip(&self, generated: &[Frame], with_context: bool) -> Result<Clip, ApiError> {
        self.inner.to_clip(0, generated, with_context)
    }

    /// `(2P)` the phase vector the last step produced.
    pub fn phase(&self) -> &[f32] {
        self.inner.phases()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(x: f64, y: f64, z: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(x, y, z)
    }

    /// A 4-joint tree: 0 root, 1 under 0, 2 under 1, 3 under 0.
    const PARENTS: [Option<usize>; 4] = [None, Some(0), Some(1), Some(0)];

    fn poses() -> (WorldPose, WorldPose) {
        let main = (
            Vector3::new(1.0, 2.0, 3.0),
            vec![q(0.1, 0.2, 0.3), q(0.5, -0.2, 0.1), q(-0.3, 0.4, 0.9), q(0.2, 0.2, -0.7)],
        );
        let shadow = (
            Vector3::new(-4.0, 5.0, 0.5),
            vec![q(-0.6, 0.1, 0.2), q(0.3, 0.8, -0.1), q(0.0, -0.5, 0.4), q(1.1, -0.3, 0.2)],
        );
        (main, shadow)
    }

    fn local(p: &WorldPose, j: usize) -> UnitQuaternion<f64> {
        match PARENTS[j] {
            None => p.1[j],
            Some(k) => p.1[k].inverse() * p.1[j],
        }
    }

    #[test]
    fn one_source_gives_that_pose_and_a_mix_keeps_each_joints_local_rotation() {
        let (main, shadow) = poses();
        let all = compose_parts(&PARENTS, 0, &[true; 4], &main, &shadow);
        let none = compose_parts(&PARENTS, 0, &[false; 4], &main, &shadow);
        for j in 0..4 {
            assert!(all.1[j].angle_to(&main.1[j]) < 1e-12 && none.1[j].angle_to(&shadow.1[j]) < 1e-12, "joint {j}");
        }
        assert_eq!((all.0, none.0), (main.0, shadow.0));
        // Joints 1 and 2 (a limb) from main, the root and joint 3 from the shadow.
        let from_main = [false, true, true, false];
        let mix = compose_parts(&PARENTS, 0, &from_main, &main, &shadow);
        assert_eq!(mix.0, shadow.0, "the root's position follows the root's source");
        for j in 0..4 {
            let want = if from_main[j] { local(&main, j) } else { local(&shadow, j) };
            let got = match PARENTS[j] {
                None => mix.1[j],
                Some(k) => mix.1[k].inverse() * mix.1[j],
            };
            assert!(got.angle_to(&want) < 1e-12, "joint {j}: local rotation from the wrong source");
        }
        // The limb rides on the shadow's root: its world rotation is not main's.
        assert!(mix.1[1].angle_to(&main.1[1]) > 0.1);
    }
}
