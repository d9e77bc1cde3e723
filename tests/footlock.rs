//! The foot lock (`api::footlock`) on a hand-built two-legged body whose every frame is one bent-knee pose
//! carried along by the root: the "network" slides both planted feet along the floor. Locked, the feet stay
//! where the context left them while the legs can reach, the knees keep their bend plane, the bones keep
//! their lengths, the last frame is the network's, and a foot in the air is left alone.

use nalgebra::{UnitQuaternion, Vector3};
use phasewise::api::footlock::{FootLock, END_FRAMES, GROUND_HOLD_FRAMES, GROUND_RELEASE_CM, RELEASE_FRAMES};
use phasewise::models::moe::PoseLayout;

/// Joints: 0 root; left 1 hip, 2 knee, 3 ankle, 4 toe; right 5 hip, 6 knee, 7 ankle, 8 toe.
const PARENTS: [Option<usize>; 9] = [None, Some(0), Some(1), Some(2), Some(3), Some(0), Some(5), Some(6), Some(7)];
const FEET: [usize; 4] = [3, 4, 7, 8];
const THIGH: f64 = 42.0;
const SHIN: f64 = 42.0;
/// Knee bend: the thigh turned forward by BEND about X, the shin back by BEND, so the ankle stands
/// 2 * 42 cos(BEND) below the hip joint, right under it.
const BEND: f64 = 0.35;

fn offsets() -> Vec<Vector3<f64>> {
    let leg = |side: f64| {
        [
            Vector3::new(side * 10.0, 0.0, 0.0),
            Vector3::new(0.0, -THIGH, 0.0),
            Vector3::new(0.0, -SHIN, 0.0),
            Vector3::new(0.0, -6.0, 12.0),
        ]
    };
    std::iter::once(Vector3::zeros()).chain(leg(1.0)).chain(leg(-1.0)).collect()
}

fn layout() -> PoseLayout {
    let o: Vec<f32> = offsets().iter().flat_map(|v| [v.x as f32, v.y as f32, v.z as f32]).collect();
    PoseLayout::new(&PARENTS, 0, &FEET, &o).unwrap()
}

/// The pose: identity everywhere but the bent thighs and shins.
fn rotations() -> Vec<UnitQuaternion<f64>> {
    let mut r = vec![UnitQuaternion::identity(); 9];
    for (hip, knee) in [(1, 2), (5, 6)] {
        r[hip] = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), BEND);
        r[knee] = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -BEND);
    }
    r
}

/// Standing height of the root with the toes on y = 0.
fn root_height() -> f64 {
    2.0 * THIGH * BEND.cos() + 6.0
}

fn fk(root: &Vector3<f64>, rots: &[UnitQuaternion<f64>]) -> Vec<Vector3<f64>> {
    let o = offsets();
    let mut pos = vec![Vector3::zeros(); 9];
    for j in 0..9 {
        pos[j] = match PARENTS[j] {
            Some(p) => pos[p] + rots[p] * o[j],
            None => *root,
        };
    }
    pos
}

/// The root at frame t (t < 0: context) sliding `speed` cm per frame along +Z, lifted by `lift`.
fn root_at(t: i64, speed: f64, lift: f64) -> Vector3<f64> {
    Vector3::new(0.0, root_height() + lift, speed * t as f64)
}

fn context(speed: f64, lift: f64) -> Vec<Vector3<f64>> {
    (-10..0).flat_map(|t| fk(&root_at(t, speed, lift), &rotations())).collect()
}

#[test]
fn planted_sliding_feet_stay_put_while_the_legs_reach_and_the_last_frame_is_the_networks() {
    let (speed, n) = (1.0, 24);
    let ctx = context(speed, 0.0);
    let target = fk(&root_at(n as i64, speed, 0.0), &rotations());
    let mut lock = FootLock::new(&layout(), offsets(), &ctx, &target, n).expect("two legs to lock");
    let planted = fk(&root_at(-1, speed, 0.0), &rotations());
    // The ankle is right under the hip joint; the legs reach sqrt((T + S)^2 - (2 T cos BEND)^2) ahead/behind.
    let slack = ((THIGH + SHIN).powi(2) - (2.0 * THIGH * BEND.cos()).powi(2)).sqrt();
    let mut held = 0;
    for i in 0..n {
        let root = root_at(i as i64, speed, 0.0);
        let mut rots = rotations();
        let net = fk(&root, &rots);
        lock.apply(&root, &mut rots);
        let out = fk(&root, &rots);
        // The knee keeps its bend plane (the legs move in the YZ plane: hip, knee and ankle share x), and
        // the thigh its length.
        for (hip, knee, ankle) in [(1, 2, 3), (5, 6, 7)] {
            assert!((out[knee].x - out[hip].x).abs() < 1e-9 && (out[ankle].x - out[hip].x).abs() < 1e-9);
            assert!(((out[knee] - out[hip]).norm() - THIGH).abs() < 1e-9);
        }
        let fade_free = i + 1 + END_FRAMES <= n;
        let reachable = (i as f64 + 1.0) * speed < slack - 1e-6;
        if fade_free && reachable {
            for &f in &FEET {
                let d = (out[f] - planted[f]).norm();
                assert!(d < 1e-6, "frame {i}: foot joint {f} moved {d} cm from where it was planted");
            }
            held += 1;
        } else if i + 1 == n {
            for j in 0..9 {
                assert!((out[j] - net[j]).norm() < 1e-9, "the last frame differs from the network's at joint {j}");
            }
        }
    }
    assert!(held >= n - END_FRAMES - 1, "the lock held only {held} of {n} frames");
}

#[test]
fn a_lock_the_leg_cannot_reach_opens_and_decays_to_the_network() {
    // 2.5 cm per frame (under the contact speed): the hip outruns the planted foot after about slack / 2.5
    // frames; then the lock opens, its offset decays, and the still-sliding foot may lock again.
    let (speed, n) = (2.5, 60);
    let slack = (THIGH + SHIN) * BEND.sin();
    let ctx = context(speed, 0.0);
    let target = fk(&root_at(n as i64, speed, 0.0), &rotations());
    let mut lock = FootLock::new(&layout(), offsets(), &ctx, &target, n).unwrap();
    let mut gaps = Vec::new();
    for i in 0..n {
        let root = root_at(i as i64, speed, 0.0);
        let mut rots = rotations();
        let net = fk(&root, &rots);
        lock.apply(&root, &mut rots);
        gaps.push((fk(&root, &rots)[3] - net[3]).norm());
    }
    // Held at first: the foot lags the network by the distance the root has slid.
    assert!((gaps[2] - 3.0 * speed).abs() < 1e-6, "not held: {gaps:?}");
    // Never farther than the leg reaches (plus the frame in which it stops reaching).
    assert!(gaps.iter().all(|&g| g <= slack + speed + 1e-6), "held past the leg's reach: {gaps:?}");
    // Let go: back on the network's foot well before the end.
    let back = gaps.iter().position(|&g| g < 1e-9).expect("the lock never opened");
    // It opens when the hip is a leg's reach away; the foot, still on the floor, keeps its offset for
    // GROUND_HOLD_FRAMES, then comes back by GROUND_RELEASE_CM a frame.
    let opens = (slack / speed).ceil() as usize;
    let returns = ((slack + speed) / GROUND_RELEASE_CM).ceil() as usize;
    assert!(back <= opens + 2 + GROUND_HOLD_FRAMES + returns, "opened late: {gaps:?}");
    assert!(back + END_FRAMES < n, "the test must see the return before the end's fade: {gaps:?}");
    let steps = &gaps[opens + 1..=back];
    assert!(steps.windows(2).all(|w| w[0] - w[1] <= GROUND_RELEASE_CM + 1e-9), "returned too fast: {gaps:?}");
}

#[test]
fn feet_in_the_air_are_left_alone() {
    let (speed, n) = (1.0, 20);
    // The context plants the feet (and sets the ground); the generated frames lift the body 10 cm at once.
    let ctx = context(speed, 0.0);
    let target = fk(&root_at(n as i64, speed, 0.0), &rotations());
    let mut lock = FootLock::new(&layout(), offsets(), &ctx, &target, n).unwrap();
    for i in 0..n {
        let root = root_at(i as i64, speed, 10.0);
        let mut rots = rotations();
        lock.apply(&root, &mut rots);
        let out = fk(&root, &rots);
        let net = fk(&root, &rotations());
        if i >= RELEASE_FRAMES {
            // Once the release of the lift has decayed, nothing is corrected.
            for j in 0..9 {
                assert!((out[j] - net[j]).norm() < 1e-9, "frame {i}: joint {j} corrected in the air");
            }
        }
    }
}

#[test]
fn a_skeleton_without_legs_gets_no_lock() {
    // Root with two single-joint "feet": no knee and upper leg joint to turn.
    let parents = [None, Some(0), Some(0)];
    let o = [0.0f32; 9];
    let pose = PoseLayout::new(&parents, 0, &[1, 2], &o).unwrap();
    let zero = vec![Vector3::zeros(); 3];
    assert!(FootLock::new(&pose, zero.clone(), &[zero.clone(), zero.clone()].concat(), &zero, 10).is_none());
    // Mismatched sizes are refused too, not a panic.
    assert!(FootLock::new(&layout(), offsets(), &[Vector3::zeros(); 5], &[Vector3::zeros(); 9], 10).is_none());
}
