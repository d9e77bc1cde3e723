//! Landing (`api::landing`): the warp that puts a transition's last frame on the target keyframe. The warp
//! itself on hand-made poses (exact landing, the smoothstep's small start, the shorter way round, nothing to
//! do when already landed), then the `land` correction in `Transition::run` on a tiny random-weight bundle
//! (whose frames miss the target by a lot, so the warp has work to do), which `step` leaves unwarped.

use nalgebra::{UnitQuaternion, Vector3};
use phasewise::api::landing::{land, landing_weight};
use phasewise::api::{testing, Corrections, Model, Request, Transition};
use phasewise::motion::{bvh, Clip};

type WorldPose = (Vector3<f64>, Vec<UnitQuaternion<f64>>);

fn clip(name: &str) -> Clip {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips").join(name);
    bvh::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `n` frames walking along x at 2 cm per frame, every joint turned `angle` about y.
fn straight(n: usize, joints: usize, angle: f64) -> Vec<WorldPose> {
    let r = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle);
    (1..=n).map(|i| (Vector3::new(2.0 * i as f64, 90.0, 0.0), vec![r; joints])).collect()
}

#[test]
fn weights_rise_from_zero_to_one_smoothly() {
    let n = 30;
    assert_eq!(landing_weight(0, n), 0.0);
    assert_eq!(landing_weight(n, n), 1.0);
    assert!((landing_weight(15, 30) - 0.5).abs() < 1e-12, "symmetric about the middle");
    for i in 1..=n {
        assert!(landing_weight(i, n) > landing_weight(i - 1, n), "not increasing at {i}");
    }
    // No velocity jump where the context ends: the first frame takes at most 3/n² of the miss (a linear
    // ramp would give it 1/n, ten times more at n = 30).
    assert!(landing_weight(1, n) <= 3.0 / (n * n) as f64);
    assert_eq!(landing_weight(1, 1), 1.0, "a one-frame transition is the target");
    assert_eq!(landing_weight(3, 0), 0.0);
}

#[test]
fn the_last_frame_becomes_the_target_and_the_first_barely_moves() {
    let (n, joints) = (30, 5);
    let mut frames = straight(n, joints, 0.1);
    let before = frames.clone();
    let turn = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.7);
    let target: WorldPose = (Vector3::new(80.0, 95.0, 25.0), vec![turn; joints]);
    land(&mut frames, &target);
    assert_eq!(frames[n - 1], target, "the last frame is the target exactly");
    let miss = (target.0 - before[n - 1].0).norm();
    let moved = |i: usize| (frames[i].0 - before[i].0).norm();
    assert!(moved(0) <= 3.0 / (n * n) as f64 * miss + 1e-12, "frame 1 moved {} of a {miss} cm miss", moved(0));
    // The root moves along the miss, by the weight's share of it.
    for i in 0..n {
        let want = landing_weight(i + 1, n) * miss;
        assert!((moved(i) - want).abs() < 1e-9, "frame {} moved {} cm, want {want}", i + 1, moved(i));
    }
    // Every frame's joints held one rotation G, so frame i must sit on the shortest arc from G to the target's
    // T, at the weight's share: slerp(G, T, w_i). (A correction multiplied on the other side of G leaves the
    // arc: this catches it.)
    for (i, f) in frames.iter().enumerate() {
        let want = before[i].1[1].slerp(&target.1[1], landing_weight(i + 1, n));
        assert!(f.1[1].angle_to(&want) < 1e-9, "frame {}: {} rad off the arc", i + 1, f.1[1].angle_to(&want));
    }
    // Each joint's rotation turns monotonically from its own toward the target's.
    let mut last_gap = f64::INFINITY;
    for (i, f) in frames.iter().enumerate() {
        let gap = f.1[2].angle_to(&target.1[2]);
        assert!(gap <= last_gap + 1e-12, "joint 2 turned away from the target at frame {}", i + 1);
        last_gap = gap;
    }
}

#[test]
fn a_miss_past_half_a_turn_is_corrected_the_shorter_way() {
    // The last frame's joint is at 170° about y, the target's at -170°: 20° apart the short way, 340° the
    // long way. Halfway (weight 0.5) the joint must have turned 10° toward the target, not 170°.
    let n = 2;
    let at = |deg: f64| UnitQuaternion::from_axis_angle(&Vector3::y_axis(), deg.to_radians());
    let mut frames: Vec<WorldPose> = vec![(Vector3::zeros(), vec![at(170.0)]); n];
    let target: WorldPose = (Vector3::zeros(), vec![at(-170.0)]);
    land(&mut frames, &target);
    let w = landing_weight(1, n);
    assert!((w - 0.5).abs() < 1e-12);
    let turned = frames[0].1[0].angle_to(&at(170.0));
    assert!((turned - 10f64.to_radians()).abs() < 1e-9, "turned {}°", turned.to_degrees());
    assert!(frames[0].1[0].angle_to(&target.1[0]) < 10.0001f64.to_radians());
}

#[test]
fn a_transition_already_on_the_target_is_unchanged() {
    let mut frames = straight(12, 4, -0.3);
    let before = frames.clone();
    let target = frames[11].clone();
    land(&mut frames, &target);
    for (a, b) in frames.iter().zip(&before) {
        assert!((a.0 - b.0).norm() < 1e-12);
        assert!(a.1.iter().zip(&b.1).all(|(x, y)| x.angle_to(y) < 1e-12));
    }
    let mut none: Vec<WorldPose> = Vec::new();
    land(&mut none, &target);
    assert!(none.is_empty());
}

#[test]
fn run_with_land_ends_on_the_target_and_starts_where_run_does() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let model = Model::from_bundle(testing::tiny_bundle("bandai", &walk, 2, 11).expect("bundle")).expect("model");
    // Context and target from one clip, so both have the same bones and the target error can reach 0.
    let req = || Request {
        corrections: Corrections::none(),
        ..Request::new(walk.clone(), 100, walk.clone(), 140, 30, walk.clone())
    };
    let mut plain = Transition::start(&model, req()).unwrap();
    let frames = plain.run();
    let landing = || {
        let mut r = req();
        r.corrections.land = true;
        r
    };
    let mut landed_t = Transition::start(&model, landing()).unwrap();
    let landed = landed_t.run();
    assert_eq!(landed.len(), 30);
    assert!(landed_t.done());
    let miss = plain.target_error_cm(&frames[29]).unwrap();
    let hit = landed_t.target_error_cm(&landed[29]).unwrap();
    // The random-weight network misses by metres; the landed one is on the target up to float rounding of
    // the frame conversion.
    assert!(miss > 5.0, "the tiny bundle was expected to miss the target (it missed by {miss} cm)");
    assert!(hit < 1e-6 * miss.max(1.0), "landed {hit} cm from the target (unlanded {miss} cm)");
    // The first frame moved by at most 3/n² of the root's miss (plus the joints' rotations, likewise small).
    // Only the root joint's translation carries motion (the others are the clip's bone offsets).
    let root_shift = |i: usize| {
        landed[i].translations.iter().zip(&frames[i].translations).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max)
    };
    let last_shift = root_shift(29);
    assert!(root_shift(0) <= 3.0 / 900.0 * last_shift + 1e-9, "frame 1 moved {} of {last_shift}", root_shift(0));
    // With the foot lock on, the lock runs after the warp and keeps the last frame: still on the target.
    let mut locked_req = req();
    locked_req.corrections = Corrections::parse("land+foot-lock").unwrap();
    let mut locked = Transition::start(&model, locked_req).unwrap();
    let lf = locked.run();
    assert!(locked.target_error_cm(&lf[29]).unwrap() < 1e-6 * miss.max(1.0), "the lock moved the landed last frame");
    // Frames taken online are left alone; the warp spreads over the rest.
    let mut half = Transition::start(&model, landing()).unwrap();
    let first: Vec<_> = (0..10).map(|_| half.step().unwrap()).collect();
    let rest = half.run();
    assert_eq!(rest.len(), 20);
    assert_eq!(first[..], frames[..10]);
    assert!(half.target_error_cm(&rest[19]).unwrap() < 1e-6 * miss.max(1.0));
    // Landing is not online: stepped to the end, a landed request gives the network's frames.
    let mut stepped = Transition::start(&model, landing()).unwrap();
    let all: Vec<_> = std::iter::from_fn(|| stepped.step()).collect();
    assert_eq!(all, frames);
}

/// What a user gets without choosing: `Request::new`'s corrections (`Corrections::default`, `track+land`)
/// put `run()`'s last frame on the keyframe exactly, where the network alone misses it.
#[test]
fn the_default_request_lands_on_the_keyframe() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let model = Model::from_bundle(testing::tiny_bundle("bandai", &walk, 2, 11).expect("bundle")).expect("model");
    let default_req = Request::new(walk.clone(), 100, walk.clone(), 140, 30, walk.clone());
    assert_eq!(default_req.corrections, Corrections::default());
    let mut alone =
        Transition::start(&model, Request { corrections: Corrections::none(), ..default_req.clone() }).unwrap();
    let frames = alone.run();
    let miss = alone.target_error_cm(&frames[29]).unwrap();
    let mut t = Transition::start(&model, default_req).unwrap();
    let out = t.run();
    let hit = t.target_error_cm(&out[29]).unwrap();
    assert!(miss > 5.0, "the tiny bundle was expected to miss the target alone (it missed by {miss} cm)");
    assert!(hit < 1e-6 * miss.max(1.0), "the default request ended {hit} cm from the target (alone: {miss} cm)");
}
