//! Steering: an online correction of the root's path toward the target keyframe, one frame at a time.
//!
//! Why: over long transitions (120-160 frames) the network's root wanders. Its root error is 2-3x the straight
//! line's in mid-transition (docs/EVALUATION.md), and the landing warp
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

/// How strongly to steer; [`Default`] is the evaluated setting (docs/EVALUATION.md).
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
        valid_gain_and_clamp(self.gain, self.max_cm_per_frame)
    }
}

/// The settings both corrections accept: a gain from 0 to 1 and a positive finite clamp (cm per frame).
fn valid_gain_and_clamp(gain: f32, max_cm_per_frame: f32) -> bool {
    (0.0..=1.0).contains(&gain) && max_cm_per_frame.is_finite() && max_cm_per_frame > 0.0
}

/// `c` scaled down to length `max` if it is longer.
fn clamp_length(c: [f32; 2], max: f32) -> [f32; 2] {
    let len = (c[0] * c[0] + c[1] * c[1]).sqrt();
    if len > max {
        // One factor for both coordinates, as the committed reports were computed.
        let k = max / len;
        [c[0] * k, c[1] * k]
    } else {
        c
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
        let c = [self.setting.gain * miss[0] / (left + 1.0), self.setting.gain * miss[1] / (left + 1.0)];
        clamp_length(c, self.setting.max_cm_per_frame)
    }
}

/// Line tracking: the root follows interpolation's straight line from the last context frame to the target,
/// the pose and the gait stay the network's. Why (docs/EVALUATION.md): over 120-160 frames the
/// network's root strays 13-15 cm from the ground truth's even when steered, against the straight line's
/// 11, and L2P, which scores global positions, counts that stray at every joint; with the root's ground
/// position put on the line, the network's pose scores ahead of interpolation's. A game that drives the root
/// from its own trajectory and asks the in-betweener for the body is the same split.
///
/// After the network's frame k of N (frame N is on the target), the line's point is
/// `ℓ_k = s + (g - s) k / N` with `s` the last context frame's root and `g` the target's (interpolation's
/// parametrisation exactly). Then:
/// * ground plane (x, z): the root moves by `gain · (ℓ_k - h_k)`, its length clamped to `max_cm_per_frame`,
///   in the output and in the state the next step starts from, as steering does (the network's offset to
///   the target sees the correction). At gain 1 and a clamp above the network's drift per frame the root is
///   on the line; a lower gain keeps part of the network's sway;
/// * height (y), when `height` is set: the output's root height is moved by the difference of the line's
///   mean height and the network's own over the last [`VELOCITY_WINDOW`] frames (the context's heights fill
///   the window at first). The window is about a gait cycle, so this removes the network's drift in height
///   (it sinks 0.6-1.0 cm on average over long transitions) and keeps its bob. Only the output moves: the
///   network's own state keeps its heights, so the correction never feeds back into its window mean.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tracking {
    /// Share of the root's ground-plane distance from the line removed per frame (0..=1).
    pub gain: f32,
    /// Largest ground-plane correction of one frame (cm).
    pub max_cm_per_frame: f32,
    /// Whether the root's mean height follows the line's too.
    pub height: bool,
    /// The transition lengths over which tracking comes in, `(from, full)`: a transition of `from` frames or
    /// fewer is not tracked, one of `full` or more is tracked at `gain`, and between the two both the gain
    /// and the height shift grow linearly with the length. `(0, 0)`: every length at `gain`. The network's
    /// root stays as near the ground truth's as the line does over short transitions and strays over long
    /// ones (docs/EVALUATION.md, "The current tables"), so by default only long transitions follow the line.
    pub ramp_frames: (usize, usize),
}

impl Default for Tracking {
    fn default() -> Self {
        Tracking { gain: 0.25, max_cm_per_frame: 3.0, height: true, ramp_frames: (40, 120) }
    }
}

impl Tracking {
    /// Whether both numbers are finite and in range (gain 0..=1, the clamp positive) and the ramp is ordered;
    /// the API refuses others.
    pub fn is_valid(&self) -> bool {
        valid_gain_and_clamp(self.gain, self.max_cm_per_frame) && self.ramp_frames.0 <= self.ramp_frames.1
    }

    /// The share of the setting that applies to a transition of `frames` frames (`ramp_frames`).
    pub fn strength(&self, frames: usize) -> f32 {
        let (from, full) = self.ramp_frames;
        if frames >= full {
            1.0
        } else if frames <= from {
            0.0
        } else {
            (frames - from) as f32 / (full - from) as f32
        }
    }
}

/// One character's line-tracking state ([`Tracking`]).
#[derive(Clone, Debug)]
pub(crate) struct RootTrack {
    setting: Tracking,
    /// The last context frame's root and the target's, facing frame (cm).
    start: [f32; 3],
    target: [f32; 3],
    /// The network's root heights and the line's, oldest first, at most [`VELOCITY_WINDOW`] each.
    heights: std::collections::VecDeque<f32>,
    line_heights: std::collections::VecDeque<f32>,
    /// N, and the frames generated so far.
    frames: usize,
    step: usize,
    /// [`Tracking::strength`] for this transition's length: it scales the ground shift and the height shift.
    strength: f32,
}

impl RootTrack {
    /// `context_heights`: the context frames' root heights (cm), oldest first; `start` is the last one's root.
    pub fn new(setting: Tracking, start: [f32; 3], target: [f32; 3], context_heights: &[f32], frames: usize) -> Self {
        let recent: Vec<f32> = context_heights.iter().rev().take(VELOCITY_WINDOW).rev().copied().collect();
        RootTrack {
            strength: setting.strength(frames),
            setting,
            start,
            target,
            heights: recent.iter().copied().collect(),
            line_heights: recent.into_iter().collect(),
            frames: frames.max(1),
            step: 0,
        }
    }

    /// After the network's next frame, whose root is at `root` (facing frame, before any correction of this
    /// frame's): the ground-plane shift to add to the root (output and state) and the height shift to add to
    /// the output's root.
    pub fn correction(&mut self, root: [f32; 3]) -> ([f32; 2], f32) {
        self.step += 1;
        // Past the last frame (a caller stepping on) the line stays at the target.
        let a = self.step.min(self.frames) as f32 / self.frames as f32;
        let line: Vec<f32> = (0..3).map(|i| self.start[i] + (self.target[i] - self.start[i]) * a).collect();
        let gain = self.setting.gain * self.strength;
        let c = [gain * (line[0] - root[0]), gain * (line[2] - root[2])];
        let c = clamp_length(c, self.setting.max_cm_per_frame);
        for (window, y) in [(&mut self.heights, root[1]), (&mut self.line_heights, line[1])] {
            if window.len() == VELOCITY_WINDOW {
                window.pop_front();
            }
            window.push_back(y);
        }
        let mean = |w: &std::collections::VecDeque<f32>| w.iter().sum::<f32>() / w.len() as f32;
        let dy =
            if self.setting.height { self.strength * (mean(&self.line_heights) - mean(&self.heights)) } else { 0.0 };
        (c, dy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ramp: nothing up to its start, the full setting from its end, linear between; (0, 0) always full.
    #[test]
    fn tracking_strength_ramps_with_the_length() {
        let t = Tracking::default();
        assert_eq!(t.ramp_frames, (40, 120));
        let at: Vec<f32> = [10, 40, 60, 80, 120, 160].iter().map(|&n| t.strength(n)).collect();
        assert_eq!(at, vec![0.0, 0.0, 0.25, 0.5, 1.0, 1.0]);
        let always = Tracking { ramp_frames: (0, 0), ..t };
        assert!([0usize, 1, 40, 500].iter().all(|&n| always.strength(n) == 1.0));
    }

    /// Below the ramp's start the tracker moves nothing, ground or height.
    #[test]
    fn a_short_transition_is_not_tracked() {
        let (start, target) = ([0.0, 90.0, 0.0], [0.0, 95.0, 300.0]);
        let mut t = RootTrack::new(Tracking::default(), start, target, &[90.0; 10], 30);
        for k in 0..30 {
            let (c, dy) = t.correction([20.0, 80.0, k as f32]);
            assert_eq!((c, dy), ([0.0, 0.0], 0.0));
        }
    }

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

    /// A root that walks beside the line at the line's own speed comes onto it geometrically: at gain g each
    /// frame removes the share g of what is left, and gain 1 with a clamp that never binds puts it on the
    /// line at once; the clamp bounds every frame's correction.
    #[test]
    fn tracking_pulls_the_root_onto_the_line_at_its_gain_and_the_clamp_bounds_it() {
        let (n, side) = (40usize, 12.0f32);
        let (start, target) = ([0.0f32, 90.0, 0.0], [120.0f32, 90.0, 0.0]);
        for (gain, clamp) in [(0.25f32, 100.0f32), (1.0, 100.0), (1.0, 0.5)] {
            let setting = Tracking { gain, max_cm_per_frame: clamp, height: false, ramp_frames: (0, 0) };
            let mut t = RootTrack::new(setting, start, target, &[90.0; 10], n);
            let mut off = side;
            for k in 1..=n {
                // The network steps along the line and keeps its sideways offset.
                let x = 120.0 * k as f32 / n as f32;
                let (c, dy) = t.correction([x, 90.0, off]);
                assert_eq!(dy, 0.0, "height tracking is off");
                assert!(c[0].abs() < 1e-4, "gain {gain}: no correction along the line expected, got {c:?}");
                let want = (gain * off).min(clamp);
                assert!((-c[1] - want).abs() < 1e-4, "gain {gain}, clamp {clamp}, frame {k}: {c:?}, want {want}");
                off += c[1];
            }
            let left = if clamp < 100.0 { side - clamp * n as f32 } else { side * (1.0 - gain).powi(n as i32) };
            assert!((off - left.max(0.0)).abs() < 1e-3, "gain {gain}, clamp {clamp}: {off} left, want {left}");
        }
        let off = Tracking { gain: 0.0, max_cm_per_frame: 1.0, height: false, ramp_frames: (0, 0) };
        let mut t = RootTrack::new(off, start, target, &[], n);
        assert_eq!(t.correction([5.0, 80.0, 7.0]), ([0.0, 0.0], 0.0));
    }

    /// Height tracking removes a drift and keeps a bob of one window's period: a network that sinks 0.05 cm per
    /// frame while it bobs is moved, after a window, to the line's height plus its own bob (less the window's
    /// constant lag behind a steady drift).
    #[test]
    fn height_tracking_removes_the_drift_and_keeps_the_bob() {
        let w = VELOCITY_WINDOW;
        let bob = |k: usize| 1.2 * (2.0 * std::f32::consts::PI * k as f32 / w as f32).sin();
        let n = 4 * w;
        let context: Vec<f32> = (0..w).map(|k| 90.0 + bob(k)).collect();
        let setting = Tracking { gain: 0.0, max_cm_per_frame: 1.0, height: true, ramp_frames: (0, 0) };
        let mut t = RootTrack::new(setting, [0.0, 90.0, 0.0], [0.0, 90.0, 300.0], &context, n);
        for k in 1..=n {
            let y = 90.0 + bob(w + k) - 0.05 * k as f32;
            let (_, dy) = t.correction([0.0, y, 0.0]);
            if k >= w {
                // The window holds the network's last w frames: their mean is 90 - 0.05 (k - (w - 1) / 2).
                let sink = 0.05 * (k as f32 - (w as f32 - 1.0) / 2.0);
                assert!((dy - sink).abs() < 1e-3, "frame {k}: moved by {dy}, the drift's mean is {sink}");
                // So the output is the line's height plus the bob, less the window's lag behind a steady drift:
                // (w - 1) / 2 frames of it.
                let lag = 0.05 * (w as f32 - 1.0) / 2.0;
                assert!((y + dy - (90.0 + bob(w + k) - lag)).abs() < 1e-3, "frame {k}: output {}", y + dy);
            }
        }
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
