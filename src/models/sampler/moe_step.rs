//! The frozen BPMoE decoder seen through [`StepDecoder`]: what the sampler drives in training and in use.
//!
//! The sampler's losses use the state's own position blocks (J_p positions relative to the hip, and the hip
//! position) and its 6D rotations; the J_r positions that the MoE computes by FK (`MoeStepCache::pos`) are not
//! in the loss (their rotations are), so `d_pos` is passed empty.
//!
//! # A detached hip rotation ([`MoeStep::hip_rotation_detached`])
//! The sampler hands the decoder the hip's next rotation `hr`, and the decoder reads it twice as a condition:
//! as `hip_rot_{t+1}` and, at the following step, as the root's entry of `rot_t`. Through those two inputs the
//! position and rotation losses of every joint reach `hr`, which lets training use the hip rotation as one more
//! control of the frozen decoder, whatever it does to the hip itself (docs/API.md, "The pelvis").
//! Detached, both condition paths pass no gradient: `d hr` is what reaches the state's own hip-rotation
//! entries (`hip_rot'` and the root's `rot'`, which the decoder sets to `hr`), so the hip rotation is learned
//! from its own targets only, while the decoder's forward pass is unchanged. Implemented around the
//! decoder's backward: the two gradients it would add are replaced by the state's own, and the root's entry
//! of `d state_t`, which holds only the condition's gradient, is left as it was.

use super::decoder::{StateLayout, StepDecoder};
use crate::models::moe::{MoeDecoder, MoeStepCache, PoseLayout};
use crate::params::{Grads, Params};

/// A frozen [`MoeDecoder`] with its layout and the bone offsets `(J, 3)` (cm) it runs FK with.
#[derive(Clone, Debug)]
pub struct MoeStep<'a> {
    pub moe: &'a MoeDecoder,
    pub pose: &'a PoseLayout,
    pub layout: StateLayout,
    pub offsets: Vec<f32>,
    /// Pass no gradient through the decoder's hip-rotation conditions (module docs). Off by default.
    pub hip_rotation_detached: bool,
}

impl<'a> MoeStep<'a> {
    pub fn new(moe: &'a MoeDecoder, pose: &'a PoseLayout) -> Self {
        Self { moe, pose, layout: state_layout(pose), offsets: pose.offsets_cm.clone(), hip_rotation_detached: false }
    }
}

/// The sampler's view of a BPMoE pose state: positions `rel_pos` and `hip_pos`, rotations `rot` and `hip_rot`,
/// the feet's velocity triples (feet that are position-represented).
pub fn state_layout(pose: &PoseLayout) -> StateLayout {
    let foot_vel = pose
        .feet
        .iter()
        .filter_map(|f| pose.pos_joints.iter().position(|j| j == f))
        .map(|k| pose.vel().start + 3 * k)
        .collect();
    StateLayout {
        state_dim: pose.state_dim(),
        pos: vec![pose.rel_pos(), pose.hip_pos()],
        rot: vec![pose.rot(), pose.hip_rot()],
        hip_rot: pose.hip_rot(),
        hip_pos: pose.hip_pos(),
        foot_vel,
    }
}

impl StepDecoder for MoeStep<'_> {
    type Cache = MoeStepCache;
    fn layout(&self) -> &StateLayout {
        &self.layout
    }
    fn phase_dim(&self) -> usize {
        self.moe.phase_dim
    }
    fn z_dim(&self) -> usize {
        self.moe.z_dim
    }
    fn forward_step(
        &self, p: &Params, state_t: &[f32], hip_next: &[f32], z: &[f32], phase_next: &[f32], batch: usize,
        cache: &mut MoeStepCache, state_next: &mut [f32],
    ) {
        self.moe.forward_step(p, self.pose, state_t, hip_next, z, phase_next, &self.offsets, batch, cache, state_next);
    }
    fn backward_step(
        &self, p: &Params, g: &mut Grads, cache: &mut MoeStepCache, d_state_next: &[f32], d_state_t: &mut [f32],
        d_hip_next: &mut [f32], d_z: &mut [f32], d_phase_next: &mut [f32], frozen: bool,
    ) {
        let s = self.pose.state_dim();
        let batch = d_state_next.len() / s;
        let (hr, root_rot) = (self.pose.hip_rot(), self.pose.rot().start + 6 * self.pose.root);
        // What the detached rows hold before the decoder adds to them (module docs).
        let saved: Vec<[f32; 12]> = if self.hip_rotation_detached {
            (0..batch)
                .map(|b| {
                    let mut v = [0.0f32; 12];
                    v[..6].copy_from_slice(&d_hip_next[b * 9 + 3..b * 9 + 9]);
                    v[6..].copy_from_slice(&d_state_t[b * s + root_rot..b * s + root_rot + 6]);
                    v
                })
                .collect()
        } else {
            Vec::new()
        };
        self.moe.backward_step(
            p,
            g,
            self.pose,
            cache,
            d_state_next,
            &[],
            d_state_t,
            d_hip_next,
            d_z,
            d_phase_next,
            frozen,
        );
        for (b, v) in saved.iter().enumerate() {
            let dn = &d_state_next[b * s..(b + 1) * s];
            for i in 0..6 {
                d_hip_next[b * 9 + 3 + i] = v[i] + dn[hr.start + i] + dn[root_rot + i];
                d_state_t[b * s + root_rot + i] = v[6 + i];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::moe::cases::decoder_step_problem;
    use crate::models::moe::MoeStepCache;
    use crate::rng::Rng;

    /// Runs the step's backward from a random `d_state_next`, with the input gradients pre-filled (the
    /// backward accumulates), detached or not: `(d_state_t, d_hip_next, d_state_next)`.
    fn backward(detached: bool) -> (Vec<f32>, Vec<f32>, Vec<f32>, PoseLayout) {
        let (moe, p, pose, x) = decoder_step_problem(5);
        let mut step = MoeStep::new(&moe.decoder, &pose);
        step.hip_rotation_detached = detached;
        let s = pose.state_dim();
        let batch = x[0].len() / s;
        let mut cache = MoeStepCache::default();
        let mut next = vec![0.0; x[0].len()];
        step.forward_step(&p, &x[0], &x[1], &x[2], &x[3], batch, &mut cache, &mut next);
        let mut rng = Rng::new(9);
        let dn: Vec<f32> = (0..batch * s).map(|_| rng.normal()).collect();
        let mut d_state: Vec<f32> = (0..batch * s).map(|_| rng.normal()).collect();
        let mut d_hip: Vec<f32> = (0..batch * 9).map(|_| rng.normal()).collect();
        let mut d_z = vec![0.0; x[2].len()];
        let mut d_phase = vec![0.0; x[3].len()];
        let mut g = p.new_grads();
        step.backward_step(&p, &mut g, &mut cache, &dn, &mut d_state, &mut d_hip, &mut d_z, &mut d_phase, true);
        (d_state, d_hip, dn, pose)
    }

    #[test]
    fn a_detached_hip_rotation_gets_only_the_gradient_of_its_own_state_entries() {
        // The pre-filled values of the two buffers, as drawn in `backward`.
        let (moe, _p, pose, x) = decoder_step_problem(5);
        drop(moe);
        let s = pose.state_dim();
        let batch = x[0].len() / s;
        let mut rng = Rng::new(9);
        let _dn: Vec<f32> = (0..batch * s).map(|_| rng.normal()).collect();
        let d_state0: Vec<f32> = (0..batch * s).map(|_| rng.normal()).collect();
        let d_hip0: Vec<f32> = (0..batch * 9).map(|_| rng.normal()).collect();

        let (d_state, d_hip, dn, pose) = backward(true);
        let (hr, root_rot) = (pose.hip_rot(), pose.rot().start + 6 * pose.root);
        for b in 0..batch {
            for i in 0..6 {
                let own = d_hip0[b * 9 + 3 + i] + dn[b * s + hr.start + i] + dn[b * s + root_rot + i];
                assert!(
                    (d_hip[b * 9 + 3 + i] - own).abs() < 1e-5,
                    "row {b} entry {i}: {} vs {own}",
                    d_hip[b * 9 + 3 + i]
                );
                assert_eq!(d_state[b * s + root_rot + i], d_state0[b * s + root_rot + i], "the root's rot_t condition");
            }
        }
        // Attached, the conditions add to both: the same check fails, so it tests something.
        let (d_state_a, d_hip_a, _, _) = backward(false);
        let moved = (0..batch).any(|b| {
            (0..6).any(|i| {
                let own = d_hip0[b * 9 + 3 + i] + dn[b * s + hr.start + i] + dn[b * s + root_rot + i];
                (d_hip_a[b * 9 + 3 + i] - own).abs() > 1e-3
                    || (d_state_a[b * s + root_rot + i] - d_state0[b * s + root_rot + i]).abs() > 1e-3
            })
        });
        assert!(moved, "the attached backward should pass the condition's gradient to the hip rotation");
        // Every other input gradient is the attached one.
        for k in 0..d_state.len() {
            if !(root_rot..root_rot + 6).contains(&(k % s)) {
                assert_eq!(d_state[k], d_state_a[k], "d_state_t entry {k}");
            }
        }
        for k in 0..d_hip.len() {
            if k % 9 < 3 {
                assert_eq!(d_hip[k], d_hip_a[k], "d_hip_next entry {k}");
            }
        }
    }
}
