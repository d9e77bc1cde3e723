//! Landing: warp a generated transition so that its last frame is the target keyframe exactly.
//!
//! The network is asked to land on the target, and gets near it: 2-6 cm (mean over the joints) on transitions
//! cut from one clip, 22 cm on the demo's walk-to-run, and its root drifts more the longer the transition
//! (docs/EVALUATION.md). An engine that must hit its keyframe can warp the frames after generating them, the
//! classic motion-warping post-process (Witkin and Popović 1995): measure the last frame's miss and spread its
//! correction over the transition, zero at the context and whole at the end.
//!
//! For frames `i = 1..n` (frame n the one that should be on the target), with world root position `r_i` and
//! world rotations `G_ij` of the feature joints:
//! * the misses: `d = r_target - r_n` and, per joint, `C_j = G_target,j · G_n,j⁻¹` (the rotation that carries
//!   the last frame's joint onto the target's, in world space);
//! * the weight `w_i = s(i / n)`, `s(x) = 3x² - 2x³` (smoothstep): `s(0) = 0` and `s'(0) = 0`, so the first
//!   frames move least and the warp adds no velocity jump where the context ends; `s(1) = 1`;
//! * `r_i ← r_i + w_i d` and `G_ij ← exp(w_i log C_j) · G_ij`, the rotation scaled along its own axis
//!   (`log` in `[0, π]`, so the shorter way round; at `w = 1` it is `C_j` and `G_nj` becomes `G_target,j`).
//!
//! Each joint's world rotation is corrected on its own, so a child's correction does not inherit its
//! parent's; the local rotations the caller derives from the warped world rotations change smoothly too.
//! It needs the last frame, so it runs on a whole transition, not online: the `land` correction
//! ([`Corrections`](super::Corrections)) applies in `Transition::run` / `BatchTransition::run` (`step` returns
//! the unwarped frames), `--corrections land` in `phasewise infill` and `phasewise eval`. What it costs: the
//! warp moves a planted foot with the root (by `|d|` spread over the transition), so it adds foot skating
//! where the miss is large; the evaluation reports the skating of the landed rows for that reason. With the
//! foot lock on, `run` runs the lock after the warp, on the warped frames.

use nalgebra::{UnitQuaternion, Vector3};

/// The share `w_i` of the last frame's miss applied to frame `i` of `n` (1-based; frame `n` gets all of it).
pub fn landing_weight(i: usize, n: usize) -> f64 {
    if n == 0 {
        return 0.0;
    }
    let x = (i as f64 / n as f64).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Warps `frames` (world root positions and feature joints' world rotations, in order; the last should be on
/// the target) so that the last is `target` exactly (module docs). Frames with another joint count than the
/// target are a caller's bug: panics.
pub fn land(
    frames: &mut [(Vector3<f64>, Vec<UnitQuaternion<f64>>)], target: &(Vector3<f64>, Vec<UnitQuaternion<f64>>),
) {
    let n = frames.len();
    let Some(last) = frames.last() else { return };
    assert_eq!(last.1.len(), target.1.len(), "land: the frames and the target have different joint counts");
    let d_root = target.0 - last.0;
    // Per joint, the miss as a rotation vector (axis times angle, angle in [0, π]).
    let miss: Vec<Vector3<f64>> = last.1.iter().zip(&target.1).map(|(g, t)| (t * g.inverse()).scaled_axis()).collect();
    for (i, (root, rots)) in frames.iter_mut().enumerate() {
        let w = landing_weight(i + 1, n);
        *root += d_root * w;
        for (g, m) in rots.iter_mut().zip(&miss) {
            *g = UnitQuaternion::from_scaled_axis(m * w) * *g;
        }
    }
    // Exactly the target, not the target up to the rounding of exp(log C) (which can differ by 1e-16).
    if let Some(last) = frames.last_mut() {
        last.0 = target.0;
        last.1.clone_from(&target.1);
    }
}
