//! Rotations: Euler angles (BVH channel order) <-> unit quaternions <-> the 6D representation.
//!
//! Conventions. Column vectors, `v' = R v`. A BVH joint whose rotation channels are listed `Zrotation
//! Xrotation Yrotation` has the local rotation `R = Rz(z) Rx(x) Ry(y)`: the matrices multiply in the order the
//! channels are listed (intrinsic rotations, as Blender and MotionBuilder read them).
//!
//! Euler decomposition. Write the order as axes `(a, b, c)` and `s = +1` when `(a, b, c)` is a cyclic
//! permutation of `(X, Y, Z)`, `-1` otherwise. Expanding `Ra(α) Rb(β) Rc(γ)` gives
//! `M[a][c] = s sin β`, `M[b][c] = -s sin α cos β`, `M[c][c] = cos α cos β`, `M[a][b] = -s cos β sin γ`,
//! `M[a][a] = cos β cos γ`, hence `β = asin(s M[a][c])`, `α = atan2(-s M[b][c], M[c][c])`,
//! `γ = atan2(-s M[a][b], M[a][a])`. At gimbal lock (`cos β = 0`) only `α ± γ` is defined; we set `γ = 0`,
//! then `M e_b = Ra(α) e_b` gives `α = atan2(s M[c][b], M[b][b])`.
//!
//! 6D (Zhou et al. 2019, as RSMT stores it): the first two ROWS of the rotation matrix. Decoding normalises the
//! first row, removes its component from the second (Gram-Schmidt), and takes the third row as their cross
//! product (rows of a rotation matrix form a right-handed orthonormal basis).

use nalgebra::{Matrix3, Quaternion, Rotation3, Unit, UnitQuaternion, Vector3};

/// Order of the rotation channels as listed in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EulerOrder {
    XYZ,
    XZY,
    YXZ,
    YZX,
    ZXY,
    ZYX,
}

impl EulerOrder {
    pub const ALL: [EulerOrder; 6] =
        [EulerOrder::XYZ, EulerOrder::XZY, EulerOrder::YXZ, EulerOrder::YZX, EulerOrder::ZXY, EulerOrder::ZYX];

    /// Axis indices (0 = X, 1 = Y, 2 = Z) in channel order.
    pub fn axes(self) -> [usize; 3] {
        match self {
            EulerOrder::XYZ => [0, 1, 2],
            EulerOrder::XZY => [0, 2, 1],
            EulerOrder::YXZ => [1, 0, 2],
            EulerOrder::YZX => [1, 2, 0],
            EulerOrder::ZXY => [2, 0, 1],
            EulerOrder::ZYX => [2, 1, 0],
        }
    }

    pub fn from_axes(axes: [usize; 3]) -> Option<EulerOrder> {
        EulerOrder::ALL.into_iter().find(|o| o.axes() == axes)
    }
}

/// The rotation by `deg` degrees about axis `axis` (0 = X, 1 = Y, 2 = Z).
pub fn axis_rotation(axis: usize, deg: f64) -> UnitQuaternion<f64> {
    let v = match axis {
        0 => Vector3::x_axis(),
        1 => Vector3::y_axis(),
        _ => Vector3::z_axis(),
    };
    UnitQuaternion::from_axis_angle(&v, deg.to_radians())
}

/// `angles_deg` are in channel order: for `ZXY`, `[z, x, y]`.
pub fn euler_to_quat(order: EulerOrder, angles_deg: [f64; 3]) -> UnitQuaternion<f64> {
    let [a, b, c] = order.axes();
    axis_rotation(a, angles_deg[0]) * axis_rotation(b, angles_deg[1]) * axis_rotation(c, angles_deg[2])
}

/// Inverse of [`euler_to_quat`]; angles in degrees, in channel order, the middle one in [-90, 90].
pub fn quat_to_euler(order: EulerOrder, q: &UnitQuaternion<f64>) -> [f64; 3] {
    let m = q.to_rotation_matrix().into_inner();
    let [a, b, c] = order.axes();
    let s = if matches!(order, EulerOrder::XYZ | EulerOrder::YZX | EulerOrder::ZXY) { 1.0 } else { -1.0 };
    let sin_beta = (s * m[(a, c)]).clamp(-1.0, 1.0);
    let beta = sin_beta.asin();
    let (alpha, gamma);
    // cos β below ~1e-7 leaves α and γ ill-conditioned; treat it as gimbal lock.
    if sin_beta.abs() < 1.0 - 1e-12 {
        alpha = (-s * m[(b, c)]).atan2(m[(c, c)]);
        gamma = (-s * m[(a, b)]).atan2(m[(a, a)]);
    } else {
        alpha = (s * m[(c, b)]).atan2(m[(b, b)]);
        gamma = 0.0;
    }
    [alpha.to_degrees(), beta.to_degrees(), gamma.to_degrees()]
}

/// The first two rows of the rotation matrix: `[m00, m01, m02, m10, m11, m12]`.
pub fn quat_to_6d(q: &UnitQuaternion<f64>) -> [f64; 6] {
    let m = q.to_rotation_matrix().into_inner();
    [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 0)], m[(1, 1)], m[(1, 2)]]
}

/// Gram-Schmidt decode of [`quat_to_6d`]. A degenerate input (zero or parallel rows) decodes to the closest
/// defined rotation: a zero first row becomes the X axis, a second row parallel to it is replaced by the
/// axis least aligned with the first.
pub fn sixd_to_quat(r: &[f64; 6]) -> UnitQuaternion<f64> {
    let a = Vector3::new(r[0], r[1], r[2]);
    let b = Vector3::new(r[3], r[4], r[5]);
    let r0 = a.try_normalize(1e-12).unwrap_or_else(Vector3::x);
    let b_perp = b - r0 * r0.dot(&b);
    let r1 = b_perp.try_normalize(1e-12).unwrap_or_else(|| {
        let i = r0.iamin();
        let mut e = Vector3::zeros();
        e[i] = 1.0;
        (e - r0 * r0[i]).normalize()
    });
    let r2 = r0.cross(&r1);
    let m = Matrix3::from_rows(&[r0.transpose(), r1.transpose(), r2.transpose()]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// Flips quaternion signs so that each joint's sequence over time is continuous (`q` and `-q` are the same
/// rotation; networks and slerp want the one nearer the previous frame). `qs` is (frames, `stride`) row-major.
pub fn make_continuous(qs: &mut [UnitQuaternion<f64>], stride: usize) {
    if stride == 0 {
        return;
    }
    assert!(qs.len() % stride == 0, "make_continuous: {} quaternions is not a multiple of stride {stride}", qs.len());
    for i in stride..qs.len() {
        if qs[i].coords.dot(&qs[i - stride].coords) < 0.0 {
            qs[i] = Unit::new_unchecked(-qs[i].into_inner());
        }
    }
}

/// Angle in radians between two rotations (0..=π), insensitive to the quaternion sign.
///
/// For unit 4-vectors at angle `φ`, `|a - b| = 2 sin(φ/2)` and the rotation angle is `2φ`, so
/// `angle = 4 asin(|a - b| / 2)` with `b` sign-aligned to `a`. Unlike `2 acos(|a·b|)`, this keeps full
/// precision for nearly equal rotations (acos loses half the digits near 1).
pub fn angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    let s = if a.coords.dot(&b.coords) < 0.0 { -1.0 } else { 1.0 };
    let d = (a.coords - b.coords * s).norm();
    4.0 * (d / 2.0).min(1.0).asin()
}

/// Spherical interpolation along the shorter arc, a in [0, 1]. Never panics: the sign flip keeps the two
/// quaternions within 90 degrees of each other on the 4-sphere, and nearly equal ones are lerped.
pub fn slerp(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, t: f64) -> UnitQuaternion<f64> {
    let (qa, mut qb) = (a.into_inner(), b.into_inner());
    let mut dot = qa.coords.dot(&qb.coords);
    if dot < 0.0 {
        qb = -qb;
        dot = -dot;
    }
    let q: Quaternion<f64> = if dot > 1.0 - 1e-9 {
        qa * (1.0 - t) + qb * t
    } else {
        let theta = dot.min(1.0).acos();
        let s = theta.sin();
        qa * (((1.0 - t) * theta).sin() / s) + qb * ((t * theta).sin() / s)
    };
    Unit::new_normalize(q)
}
