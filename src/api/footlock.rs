//! Foot locking: an optional post-process that pins a generated foot where it touches the ground, so planted
//! feet do not slide. Game engines run the same kind of pass over any animation; the network's own output is
//! what the paper's tables score, so the evaluation reports it with and without (`docs/EVALUATION.md`).
//!
//! # What counts as planted
//! The profile's foot joints (`PoseLayout::feet`: ankle and toe of each leg) of each generated frame, taken
//! from the network's output (FK of its world rotations after the limb IK, before any lock). A foot joint is
//! *in contact* when it is within [`CONTACT_HEIGHT_CM`] of its ground and moves less than [`CONTACT_SPEED_CM`]
//! horizontally since the previous frame (a height and a speed test, as contact labels are usually made,
//! with the skating metric's H as the height). Its ground is the lowest height it, or the same joint of the
//! other leg, reaches over the context frames and the target pose (a flat floor; in 10 context frames of a
//! walk each foot is planted for some), so no ground plane has to be given.
//!
//! # The lock
//! When a joint comes into contact it is locked at the position the network gives it in that frame; while
//! locked its target is that position. The lock opens when the network lifts the joint above twice the
//! contact height, or when the leg can no longer reach it (the ankle's target farther from the leg's upper
//! joint than thigh plus shin); then the offset between the lock and the network's position decays to zero,
//! linearly over [`RELEASE_FRAMES`] frames while the network holds the joint in the air; on the ground it is
//! held (the foot moves with the network's) for [`GROUND_HOLD_FRAMES`], then shrinks by at most
//! [`GROUND_RELEASE_CM`] a frame (a fast return along the floor would itself be a slide). So the foot rejoins
//! the network's motion without a jump; only then may the joint lock again. A joint in contact at the last
//! context frame starts locked there (continuity from the context).
//!
//! Per leg the targets combine so: a locked ankle is placed on its lock (and a locked toe then turns the foot
//! about it); a locked toe with a free ankle places the ankle at `T_t - G_A o_t`, so the network's foot
//! orientation (a raised heel at push-off) pivots about the planted toe; a releasing joint's target is the
//! network's position plus the decaying offset.
//!
//! Every correction is scaled by `min(1, (N - 1 - i) / END_FRAMES)` at generated frame i of N, so the last
//! [`END_FRAMES`] frames blend back to the network's output and the last frame is exactly the network's:
//! the lock never moves the transition off its target keyframe.
//!
//! # Reaching the targets (two-bone IK on global rotations)
//! The ankle A's target T is reached by turning the leg's upper joint H (the knee K's parent) and the knee:
//! with bone lengths l1 = |o_K|, l2 = |o_A| and d = |T - X_H| clamped to [|l1 - l2| + 1e-3 l, (l1 + l2)(1 -
//! 1e-4)], the knee goes to X_K' = X_H + a u + h b, where u = (T - X_H)/d, a = (l1² - l2² + d²)/(2d),
//! h = sqrt(l1² - a²) and b the unit part of the current knee offset X_K - X_H orthogonal to u (the knee keeps
//! its bend plane). Then G_H <- R(G_H o_K -> X_K' - X_H) G_H and G_K <- R(G_K o_A -> T - X_K') G_K with R the
//! shortest-arc rotation. Rotations are global, so nothing else changes: the foot keeps the network's
//! orientation. A toe target T_t then turns the ankle: G_A <- R(G_A o_t -> T_t - X_A) G_A (the toe's distance
//! from the ankle is fixed, so only its direction is matched).

use nalgebra::{UnitQuaternion, Vector3};

use crate::models::moe::PoseLayout;

/// A foot joint within this height of its ground can be in contact (cm; the skating metric's H).
pub const CONTACT_HEIGHT_CM: f64 = 2.5;
/// ... and moving less than this horizontally per frame (cm; 1.8 m/s at 30 fps: a generated planted foot
/// slides at up to a few cm a frame, a swing near the ground faster. On the shipped clips an earlier version
/// of the release removed the same slide at 3 and at 6: 603 and 602 of 642 cm with the step-5000 sampler,
/// `tests/api_trained.rs`).
pub const CONTACT_SPEED_CM: f64 = 6.0;
/// Frames over which an opened lock's offset decays while the joint is in the air.
pub const RELEASE_FRAMES: usize = 5;
/// While the joint stays on the ground the offset is held (moving with the network's joint) for this many
/// frames ...
pub const GROUND_HOLD_FRAMES: usize = 10;
/// ... and then shrinks by at most this much a frame (cm).
pub const GROUND_RELEASE_CM: f64 = 2.0;
/// Frames before the end over which every correction fades, so the last frame is the network's.
pub const END_FRAMES: usize = 5;

#[derive(Clone, Debug, PartialEq)]
enum Lock {
    Free,
    Locked(Vector3<f64>),
    /// The offset (lock - network), the frames left of its decay in the air, and the frames it has been
    /// held on the ground.
    Releasing(Vector3<f64>, usize, usize),
}

/// One character's foot lock over one transition (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct FootLock {
    parents: Vec<Option<usize>>,
    root: usize,
    /// `(J)` the character's bone offsets, cm.
    offsets: Vec<Vector3<f64>>,
    /// Foot joints, ankles (a foot joint whose parent is not one) before their foot-joint descendants.
    feet: Vec<usize>,
    ground: Vec<f64>,
    /// Per leg: its ankle's index in `feet` and the ankle's first foot-joint child (the toe), if any.
    legs: Vec<(usize, Option<usize>)>,
    state: Vec<Lock>,
    /// The network's position of each foot joint in the previous frame.
    prev: Vec<Vector3<f64>>,
    length: usize,
    frame: usize,
}

impl FootLock {
    /// `context`: the context frames' world positions `(ctx, J, 3)` (cm, Y up) of the feature joints, and
    /// `target` the target pose's `(J, 3)`; `offsets` the character's bone offsets; `length` the N frames the
    /// transition generates. `None` when the skeleton has no leg to lock (no foot joint with a knee and hip
    /// above it) or no context to start from.
    pub fn new(
        pose: &PoseLayout, offsets: Vec<Vector3<f64>>, context: &[Vector3<f64>], target: &[Vector3<f64>], length: usize,
    ) -> Option<FootLock> {
        let n = pose.joints;
        if n == 0 || context.len() < n || context.len() % n != 0 || target.len() != n || offsets.len() != n {
            return None;
        }
        let is_foot = |j: usize| pose.feet.contains(&j);
        let has_leg = |j: usize| {
            let k = pose.parents[j]?;
            let h = pose.parents[k]?;
            (k != pose.root && h != pose.root).then_some(())
        };
        let mut feet: Vec<usize> = pose
            .feet
            .iter()
            .copied()
            .filter(|&j| !pose.parents[j].is_some_and(is_foot) && has_leg(j).is_some())
            .collect();
        let ankles = feet.len();
        if ankles == 0 {
            return None;
        }
        // Each ankle's foot-joint descendants, in joint order: chains ankle -> toe.
        let mut legs = Vec::with_capacity(ankles);
        for a in 0..ankles {
            let mut q = feet[a];
            let mut toe = None;
            while let Some(c) = (0..n).find(|&c| pose.parents[c] == Some(q) && is_foot(c)) {
                toe.get_or_insert(feet.len());
                feet.push(c);
                q = c;
            }
            legs.push((a, toe));
        }
        let frames = context.len() / n;
        let lowest = |j: usize| (0..frames).map(|t| context[t * n + j].y).fold(target[j].y, f64::min);
        let mut ground: Vec<f64> = feet.iter().map(|&j| lowest(j)).collect();
        // The same joint of the other legs shares the floor: the i-th descendant of each ankle.
        let depth = |f: usize| {
            let mut d = 0;
            let mut q = feet[f];
            while let Some(p) = pose.parents[q].filter(|&p| is_foot(p)) {
                d += 1;
                q = p;
            }
            d
        };
        let depths: Vec<usize> = (0..feet.len()).map(depth).collect();
        for f in 0..feet.len() {
            let g =
                (0..feet.len()).filter(|&o| depths[o] == depths[f]).map(|o| ground[o]).fold(f64::INFINITY, f64::min);
            ground[f] = ground[f].min(g);
        }
        let last = |j: usize| context[(frames - 1) * n + j];
        let before = |j: usize| context[frames.saturating_sub(2) * n + j];
        let mut lock = FootLock {
            parents: pose.parents.clone(),
            root: pose.root,
            offsets,
            feet: feet.clone(),
            ground,
            legs,
            state: vec![Lock::Free; feet.len()],
            prev: feet.iter().map(|&j| last(j)).collect(),
            length,
            frame: 0,
        };
        for (f, &j) in feet.iter().enumerate() {
            if frames >= 2 && lock.in_contact(f, &last(j), &before(j)) {
                lock.state[f] = Lock::Locked(last(j));
            }
        }
        Some(lock)
    }

    fn in_contact(&self, f: usize, p: &Vector3<f64>, prev: &Vector3<f64>) -> bool {
        let speed = ((p.x - prev.x).powi(2) + (p.z - prev.z).powi(2)).sqrt();
        p.y - self.ground[f] <= CONTACT_HEIGHT_CM && speed <= CONTACT_SPEED_CM
    }

    fn fk(&self, root: &Vector3<f64>, rots: &[UnitQuaternion<f64>]) -> Vec<Vector3<f64>> {
        let mut pos = vec![Vector3::zeros(); self.parents.len()];
        for j in 0..self.parents.len() {
            pos[j] = match self.parents[j] {
                Some(p) => pos[p] + rots[p] * self.offsets[j],
                None if j == self.root => *root,
                None => self.offsets[j],
            };
        }
        pos
    }

    /// Corrects one generated frame (the root's world position and every feature joint's world rotation) in
    /// place; call once per frame, in order. Returns how many legs were corrected.
    pub fn apply(&mut self, root: &Vector3<f64>, rots: &mut [UnitQuaternion<f64>]) -> usize {
        let i = self.frame;
        self.frame += 1;
        if rots.len() != self.parents.len() {
            return 0;
        }
        let net = self.fk(root, rots);
        for (f, &j) in self.feet.iter().enumerate() {
            let p = net[j];
            let contact = self.in_contact(f, &p, &self.prev[f]);
            let lifted = p.y - self.ground[f] > 2.0 * CONTACT_HEIGHT_CM;
            self.state[f] = match std::mem::replace(&mut self.state[f], Lock::Free) {
                Lock::Locked(l) if lifted => Lock::Releasing(l - p, RELEASE_FRAMES, 0),
                Lock::Locked(l) => Lock::Locked(l),
                // On the ground the offset first moves with the network's joint for up to GROUND_HOLD_FRAMES
                // (a return along the floor would be a slide of its own; the network usually lifts the foot
                // soon after a lock opens), then shrinks by at most GROUND_RELEASE_CM a frame; in the air it
                // decays over RELEASE_FRAMES. A release runs its course before the joint can lock again.
                Lock::Releasing(off, k, held) if p.y - self.ground[f] <= CONTACT_HEIGHT_CM => {
                    let n = off.norm();
                    if held < GROUND_HOLD_FRAMES {
                        Lock::Releasing(off, k, held + 1)
                    } else if n <= GROUND_RELEASE_CM {
                        Lock::Free
                    } else {
                        Lock::Releasing(off * (1.0 - GROUND_RELEASE_CM / n), k, held)
                    }
                }
                Lock::Releasing(off, k, held) if k > 1 => {
                    Lock::Releasing(off * ((k - 1) as f64 / k as f64), k - 1, held)
                }
                Lock::Releasing(..) => Lock::Free,
                Lock::Free if contact => Lock::Locked(p),
                Lock::Free => Lock::Free,
            };
            self.prev[f] = p;
        }
        let fade = ((self.length.saturating_sub(1 + i)) as f64 / END_FRAMES as f64).min(1.0);
        let mut corrected = 0;
        for leg in 0..self.legs.len() {
            let (a, toe) = self.legs[leg];
            let (ja, jt) = (self.feet[a], toe.map(|t| self.feet[t]));
            let toe_offset = jt.map(|jt| self.offsets[jt]);
            let want = |state: &[Lock], f: usize, j: usize| match &state[f] {
                Lock::Locked(l) => (Some(*l), true),
                Lock::Releasing(off, _, _) => (Some(net[j] + off), false),
                Lock::Free => (None, false),
            };
            let (k, h) =
                (self.parents[ja].expect("ankle has a knee"), self.parents[self.parents[ja].unwrap()].unwrap());
            let reach = self.offsets[k].norm() + self.offsets[ja].norm();
            let from_toe = |tw: Vector3<f64>| tw - rots[ja] * toe_offset.expect("a toe target has a toe");
            // A lock the leg cannot reach any more opens (its offset then decays like a lifted one's): the
            // ankle's first, so a planted toe can still hold the foot as the heel comes up, then the toe's.
            let mut target = None;
            for _ in 0..3 {
                let (ankle_want, ankle_locked) = want(&self.state, a, ja);
                let (toe_want, toe_locked) = match (toe, jt) {
                    (Some(t), Some(jt)) => want(&self.state, t, jt),
                    _ => (None, false),
                };
                // The toe's lock places the ankle through the network's foot orientation when the ankle is
                // not itself locked: locked beats releasing, the ankle beats the toe.
                let t = match (ankle_locked, toe_locked) {
                    (true, _) => ankle_want,
                    (false, true) => toe_want.map(from_toe),
                    _ => ankle_want.or_else(|| toe_want.map(from_toe)),
                };
                let Some(t) = t else { break };
                target = Some((t, ankle_locked, toe_want));
                if (t - net[h]).norm() <= reach {
                    break;
                }
                let f = if ankle_locked {
                    a
                } else if toe_locked {
                    toe.expect("a locked toe")
                } else {
                    break;
                };
                if let Lock::Locked(l) = self.state[f] {
                    self.state[f] = Lock::Releasing(l - net[self.feet[f]], RELEASE_FRAMES, 0);
                }
            }
            let Some((target, ankle_locked, toe_want)) = target else { continue };
            if fade <= 0.0 {
                continue;
            }
            self.two_bone(root, rots, ja, &(net[ja] + (target - net[ja]) * fade));
            // Both locked: the toe's lock also turns the foot about the placed ankle.
            if let (true, Some(tw), Some(jt)) = (ankle_locked, toe_want, jt) {
                let pos = self.fk(root, rots);
                let t = net[jt] + (tw - net[jt]) * fade;
                swing(&mut rots[ja], &self.offsets[jt], &(t - pos[ja]));
            }
            corrected += 1;
        }
        corrected
    }

    /// Turns the knee's parent and the knee so ankle `a` reaches `t` (module docs).
    fn two_bone(&self, root: &Vector3<f64>, rots: &mut [UnitQuaternion<f64>], a: usize, t: &Vector3<f64>) {
        let k = self.parents[a].expect("ankle has a knee");
        let h = self.parents[k].expect("knee has a parent");
        let pos = self.fk(root, rots);
        let (l1, l2) = (self.offsets[k].norm(), self.offsets[a].norm());
        if l1 < 1e-6 || l2 < 1e-6 {
            return;
        }
        let to = t - pos[h];
        let d0 = to.norm();
        if d0 < 1e-9 {
            return;
        }
        let u = to / d0;
        let d = d0.clamp((l1 - l2).abs() + 1e-3 * (l1 + l2), (l1 + l2) * (1.0 - 1e-4));
        let a_len = (l1 * l1 - l2 * l2 + d * d) / (2.0 * d);
        let h_len = (l1 * l1 - a_len * a_len).max(0.0).sqrt();
        let bend = pos[k] - pos[h];
        let mut b = bend - u * bend.dot(&u);
        if b.norm() < 1e-6 {
            // A straight leg: bend toward the foot's forward (its toe direction), else any perpendicular.
            let fwd = rots[a] * Vector3::new(0.0, 0.0, 1.0);
            b = fwd - u * fwd.dot(&u);
            if b.norm() < 1e-6 {
                b = u.cross(&Vector3::x());
            }
        }
        let b = b.normalize();
        let knee = pos[h] + u * a_len + b * h_len;
        swing(&mut rots[h], &self.offsets[k], &(knee - pos[h]));
        let ankle_at = pos[h] + u * d;
        swing(&mut rots[k], &self.offsets[a], &(ankle_at - knee));
    }
}

/// `g <- R(g o -> want) g`: the shortest-arc turn that points bone `o` (in the joint's frame) along `want`.
fn swing(g: &mut UnitQuaternion<f64>, o: &Vector3<f64>, want: &Vector3<f64>) {
    let cur = *g * o;
    if cur.norm() > 1e-9 && want.norm() > 1e-9 {
        if let Some(r) = UnitQuaternion::rotation_between(&cur, want) {
            *g = r * *g;
        }
    }
}
