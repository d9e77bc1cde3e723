//! Steering: an online correction of the root's path toward the target keyframe, one frame at a time.
//!
//! Why: over long transitions (120-160 frames) the network's root wanders. Its root error is 2-3x the straight
//! line's in mid-transition (docs/EVAL.md, "Where the position error lies"), and the landing warp
//! ([`landing`](super::landing)) cannot fix a path that went astray on the way, because it only knows the miss
//! at the end. Steering is the online counterpart: after every generated frame it predicts where the root will
//! be when the transition ends and moves the root by a share of that predicted miss, so the network's next
//! step starts from the corrected state (its offset-to-target input sees the correction too). It needs only
//! the past and the target, so it works frame by frame like the rest of the API. Off by default: the paper's
//! method is the network alone.
//!
//! In the window's facing frame, on the ground plane (x, z), after the network's frame k of L (frame L should
//! be on the target), with r = L - k frames left:
//! * `h_k`: the root's position, and `v̄`: the network's own root velocity, averaged over the last
//!   [`VELOCITY_WINDOW`] frames (the context's frames fill the window at first). A whole gait cycle is about
//!   that long, so the average cancels the sway of the hips within a stride, which would otherwise turn into
//!   a per-frame wobble of the correction;
//! * the predicted end `ê = h_k + r v̄` (the network keeps its current velocity), and its miss `m = g - ê`
//!   with `g` the target's root;
//! * the correction `c_k = gain · m / (r + 1)`, its length clamped to `max_cm_per_frame`, added to `h_k`.
//!
//! Why `m / (r + 1)`: a shift of the root now shifts every later frame by the same amount (the network
//! integrates velocities), so if the velocity prediction holds, the next frame predicts the miss `m r / (r + 1)`
//! and corrects by `m / (r + 1)` again: the miss is spread evenly over the frames left, and at gain 1 the last
//! frame lands on `g`. A gain below 1 leaves part of the miss to the network. The clamp bounds what a frame
//! can add to the feet's sliding: the root moves under planted feet by at most `max_cm_per_frame`, a fraction
//! of a walk's 3-5 cm per frame; the foot lock ([`footlock`](super::footlock)) removes what remains.
//!
//! Only the ground-plane position is steered: height, facing and pose stay the network's.

/// Frames the network's root velocity is averaged over (one gait cycle at 30 fps is about 30 frames).
pub const VELOCITY_WINDOW: usize = 30;

/// How strongly to steer; [`Default`] is the evaluated setting (docs/EVAL.md, "Steering").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steering {
    /// Share of the predicted miss spread over the frames left (0: off; 1: all of it).
    pub gain: f32,
    /// Largest correction of one frame (cm).
    pub max_cm_per_frame: f32,
}

impl Default for Steering {
    fn default() -> Self {
        Steering { gain: 1.0, max_cm_per_frame: 1.0 }
    }
}

impl Steering {
    /// Whether both numbers are finite and in range (gain 0..=1, the clamp positive); the API refuses others.
    pub fn is_valid(&self) -> bool {
        (0.0..=1.0).contains(&self.gain) && self.max_cm_per_frame.is_finite() && self.max_cm_per_frame > 0.0
    }
}

/// One character's steering state (module docs).
#[derive(Clone, Debug)]
pub(crate) struct RootSteer {
    setting: Steering,
    /// The target's root on the ground plane, facing frame (cm).
    target: [f32; 2],
    /// The network's last root velocities (cm per frame), oldest first, at most [`VELOCITY_WINDOW`].
    velocities: std::collections::VecDeque<[f32; 2]>,
    /// L, and the frames generated so far.
    frames: usize,
    step: usize,
}

impl RootSteer {
    /// `context_velocities`: the context frames' root velocities (facing frame, cm per frame), oldest first.
    pub fn new(setting: Steering, target: [f32; 2], context_velocities: &[[f32; 2]], frames: usize) -> Self {
        let mut velocities = std::collections::VecDeque::with_capacity(VELOCITY_WINDOW + 1);
        for v in context_velocities.iter().rev().take(VELOCITY_WINDOW).rev() {
            velocities.push_back(*v);
        }
        RootSteer { setting, target, velocities, frames, step: 0 }
    }

    /// After the network's next frame, whose root is at `root` having moved by `velocity` (the network's own
    /// step, before any correction): the shift to add to the root.
    pub fn correction(&mut self, root: [f32; 2], velocity: [f32; 2]) -> [f32; 2] {
        self.step += 1;
        if self.velocities.len() == VELOCITY_WINDOW {
            self.velocities.pop_front();
        }
        self.velocities.push_back(velocity);
        if self.setting.gain == 0.0 {
            return [0.0, 0.0];
        }
        let n = self.velocities.len() as f32;
        let mean = self.velocities.iter().fold([0.0f32; 2], |a, v| [a[0] + v[0] / n, a[1] + v[1] / n]);
        // Past the last frame (a caller stepping on) nothing is left to spread over: correct what is left.
        let left = self.frames.saturating_sub(self.step) as f32;
        let miss = [self.target[0] - (root[0] + left * mean[0]), self.target[1] - (root[1] + left * mean[1])];
        let mut c = [self.setting.gain * miss[0] / (left + 1.0), self.setting.gain * miss[1] / (left + 1.0)];
        let len = (c[0] * c[0] + c[1] * c[1]).sqrt();
        if len > self.setting.max_cm_per_frame {
            let k = self.setting.max_cm_per_frame / len;
            c = [c[0] * k, c[1] * k];
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A root that walks at a constant velocity toward a point beside the target is steered onto the target
    /// at the last frame exactly (gain 1, no clamp in the way), with an even correction per frame.
    #[test]
    fn a_constant_velocity_miss_is_spread_evenly_and_lands() {
        let (l, v) = (40usize, [3.0f32, 0.0]);
        let target = [3.0 * l as f32, 20.0];
        let mut s = RootSteer::new(Steering { gain: 1.0, max_cm_per_frame: 10.0 }, target, &[v; 10], l);
        let mut root = [0.0f32, 0.0];
        let mut cs = Vec::new();
        for _ in 0..l {
            root = [root[0] + v[0], root[1] + v[1]];
            let c = s.correction(root, v);
            root = [root[0] + c[0], root[1] + c[1]];
            cs.push(c);
        }
        assert!((root[0] - target[0]).abs() < 1e-3 && (root[1] - target[1]).abs() < 1e-3, "ended at {root:?}");
        for c in &cs {
            assert!(c[0].abs() < 1e-4 && (c[1] - 20.0 / l as f32).abs() < 1e-4, "uneven correction {c:?}");
        }
    }

    /// The clamp bounds every frame's correction, and gain 0 never corrects.
    #[test]
    fn the_clamp_bounds_each_frame_and_gain_zero_is_off() {
        let mut s = RootSteer::new(Steering { gain: 1.0, max_cm_per_frame: 0.5 }, [1000.0, -1000.0], &[], 10);
        for k in 0..12 {
            let c = s.correction([k as f32, 0.0], [1.0, 0.0]);
            assert!((c[0] * c[0] + c[1] * c[1]).sqrt() <= 0.5 + 1e-6, "frame {k}: {c:?}");
        }
        let mut off = RootSteer::new(Steering { gain: 0.0, max_cm_per_frame: 0.5 }, [1000.0, 0.0], &[], 10);
        assert_eq!(off.correction([0.0, 0.0], [1.0, 0.0]), [0.0, 0.0]);
    }

    /// A sway that repeats every window's length cancels in the average: a root that sways sideways on its
    /// way straight to the target gets no sideways correction from it.
    #[test]
    fn a_sway_of_one_window_does_not_turn_into_corrections() {
        let w = VELOCITY_WINDOW;
        let sway = |k: usize| 1.5 * (2.0 * std::f32::consts::PI * k as f32 / w as f32).sin();
        let ctx: Vec<[f32; 2]> = (0..w).map(|k| [3.0, sway(k)]).collect();
        let l = 60;
        // The sway's displacement over a whole cycle is 0, so the target is straight ahead.
        let mut s = RootSteer::new(Steering::default(), [3.0 * l as f32, 0.0], &ctx, l);
        let mut root = [0.0f32, 0.0];
        for k in 0..l {
            let v = [3.0, sway(w + k)];
            root = [root[0] + v[0], root[1] + v[1]];
            let c = s.correction(root, v);
            // The sideways miss predicted from the averaged velocity is the sway's own offset, at most
            // 1.5 w / (2π) ≈ 7 cm, spread over the frames left: far below a sway's own step.
            assert!(c[1].abs() < 0.2 + 7.2 / (l - k) as f32, "frame {k}: {c:?}");
            root = [root[0] + c[0], root[1] + c[1]];
        }
    }
}
