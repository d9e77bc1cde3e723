//! The pose every in-betweener reads and writes: the root's world position and every feature joint's local
//! rotation, over the feature joints of the data module (`data::SkeletonInfo`: the profile's static joints
//! removed, Bandai's `joint_Root`). Global positions and rotations for the metrics come from forward
//! kinematics with the clip's own bone offsets ([`Body::fk`]), so every method, the ground truth included,
//! is scored through the same FK.
//!
//! FK (as motion::kinematics): `G_rot[j] = G_rot[p] L[j]`, `G_pos[j] = G_pos[p] + G_rot[p] o_j`; the root takes
//! `Pose::root` and `G_rot = L`. IK of the rotations: `L[j] = G_rot[p]^-1 G_rot[j]`.

use crate::data::features::{Rig, SeqFrames};
use nalgebra::{UnitQuaternion, Vector3};

/// One frame. World space (Y up, cm), as the dataset stores it, NOT in a window's facing frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    /// World position of the rig's root joint (Bandai `Hips`), cm.
    pub root: Vector3<f64>,
    /// (J) local rotation of each feature joint relative to its parent (the root's is global).
    pub local: Vec<UnitQuaternion<f64>>,
}

/// The skeleton of one clip: bone lengths differ between takes, so each sample carries its clip's own.
#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    /// Parent of each feature joint; parents come before their children.
    pub parents: Vec<Option<usize>>,
    /// Local offset of each joint from its parent, cm (a parentless non-root joint: its world position).
    pub offsets_cm: Vec<Vector3<f64>>,
    pub rig: Rig,
    /// Each foot joint's floor height (cm; rig.feet order), estimated on the GT sequence by the data module.
    pub foot_floors: Vec<f64>,
}

/// Global rotations and positions of one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Globals {
    pub rot: Vec<UnitQuaternion<f64>>,
    pub pos: Vec<Vector3<f64>>,
}

impl Body {
    pub fn new(parents: Vec<Option<usize>>, offsets_cm: Vec<Vector3<f64>>, rig: Rig, foot_floors: Vec<f64>) -> Body {
        assert_eq!(parents.len(), offsets_cm.len(), "Body: one offset per joint");
        assert!(
            parents.iter().enumerate().all(|(j, p)| p.is_none_or(|p| p < j)),
            "Body: parents must come before children"
        );
        assert!(
            rig.root < parents.len() && rig.feet.iter().all(|&f| f < parents.len()),
            "Body: rig joints out of range"
        );
        assert_eq!(rig.feet.len(), foot_floors.len(), "Body: one floor per foot joint");
        Body { parents, offsets_cm, rig, foot_floors }
    }

    pub fn joints(&self) -> usize {
        self.parents.len()
    }

    pub fn fk(&self, pose: &Pose) -> Globals {
        let n = self.joints();
        assert_eq!(pose.local.len(), n, "fk: pose has {} joints, body {n}", pose.local.len());
        let mut rot = Vec::with_capacity(n);
        let mut pos: Vec<Vector3<f64>> = Vec::with_capacity(n);
        for j in 0..n {
            match self.parents[j] {
                Some(p) => {
                    pos.push(pos[p] + rot[p] * self.offsets_cm[j]);
                    rot.push(rot[p] * pose.local[j]);
                }
                None => {
                    pos.push(if j == self.rig.root { pose.root } else { self.offsets_cm[j] });
                    rot.push(pose.local[j]);
                }
            }
        }
        Globals { rot, pos }
    }

    /// The pose whose FK has these global rotations and this root position.
    pub fn pose_from_globals(&self, root: Vector3<f64>, global_rot: &[UnitQuaternion<f64>]) -> Pose {
        assert_eq!(global_rot.len(), self.joints(), "pose_from_globals: one rotation per joint");
        let local = (0..self.joints())
            .map(|j| match self.parents[j] {
                Some(p) => global_rot[p].inverse() * global_rot[j],
                None => global_rot[j],
            })
            .collect();
        Pose { root, local }
    }

    /// Frame t of a stored sequence as a pose.
    pub fn pose_at(&self, seq: &SeqFrames, t: usize) -> Pose {
        let g: Vec<UnitQuaternion<f64>> = (0..seq.joints).map(|j| seq.rot(t, j)).collect();
        self.pose_from_globals(seq.pos(t, self.rig.root), &g)
    }

    /// FK of many poses into (T, J, 3) positions and (T, J, 4) quaternions (w, x, y, z) as f32, the layout of
    /// `data::features::SeqFrames`: a model can featurise generated or given frames with the data module.
    pub fn to_frames(&self, poses: &[Pose]) -> (Vec<f32>, Vec<f32>) {
        let mut pos = Vec::with_capacity(poses.len() * self.joints() * 3);
        let mut rot = Vec::with_capacity(poses.len() * self.joints() * 4);
        for p in poses {
            let g = self.fk(p);
            for (q, x) in g.rot.iter().zip(&g.pos) {
                pos.extend([x.x as f32, x.y as f32, x.z as f32]);
                rot.extend([q.w as f32, q.i as f32, q.j as f32, q.k as f32]);
            }
        }
        (pos, rot)
    }
}

pub use crate::motion::rotation::slerp;
