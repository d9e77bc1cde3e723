//! Steering (`api::steering`): the online root correction toward the target keyframe, through the API. On a
//! tiny random-weight bundle (whose root misses the target by metres): an unbounded steer puts the last frame's
//! root on the target's ground position, gain 0 changes nothing, bad settings are refused. On the shipped model,
//! over a long transition, the default setting lands the root nearer than the network alone.

use phasewise::api::{testing, ApiError, Corrections, Frame, Model, Request, Steering, Transition};
use phasewise::motion::{bvh, Clip};

fn clip(name: &str) -> Clip {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips").join(name);
    bvh::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The largest ground-plane (x, z) distance between two frames' joint translations, in the file's units:
/// only the root's translation carries motion, so this is the root's horizontal distance.
fn ground_distance(a: &Frame, b: &Frame) -> f64 {
    a.translations.iter().zip(&b.translations).map(|(p, q)| (p.x - q.x).hypot(p.z - q.z)).fold(0.0, f64::max)
}

fn run(model: &Model, req: Request) -> Vec<Frame> {
    Transition::start(model, req).expect("a valid request").run()
}

#[test]
fn an_unbounded_steer_lands_the_root_and_gain_zero_changes_nothing() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let model = Model::from_bundle(testing::tiny_bundle("bandai", &walk, 2, 11).expect("bundle")).expect("model");
    let (tf, n) = (140, 30);
    let req = || Request {
        corrections: Corrections::none(),
        ..Request::new(walk.clone(), 100, walk.clone(), tf, n, walk.clone())
    };
    let target = Frame::of_clip(&walk, tf);
    let plain = run(&model, req());
    let miss = ground_distance(&plain[n - 1], &target);
    assert!(miss > 5.0, "the tiny bundle was expected to miss the target's ground position (by {miss})");

    // Gain 1 and a clamp that never binds: the last frame's correction is the whole miss left.
    let mut steered_req = req();
    steered_req.corrections.steering = Some(Steering { gain: 1.0, max_cm_per_frame: 1e6 });
    let steered = run(&model, steered_req);
    let hit = ground_distance(&steered[n - 1], &target);
    // f32 states of positions of a few hundred cm: a few ulps of 3e-5.
    assert!(hit < 1e-2, "steered root ended {hit} from the target's (unsteered {miss})");
    assert!(steered.iter().zip(&plain).any(|(a, b)| a != b), "steering changed nothing");

    let mut zero = req();
    zero.corrections.steering = Some(Steering { gain: 0.0, max_cm_per_frame: 1.0 });
    assert_eq!(run(&model, zero), plain, "gain 0 must give the network's frames exactly");

    // A bounded steer moves the last frame's root by at most its clamp per frame beyond what the network does;
    // it lands nearer than the network alone, but (with 1 cm per frame over 30 frames) not necessarily on it.
    let mut bounded = req();
    bounded.corrections.steering = Some(Steering::default());
    let b = run(&model, bounded);
    let near = ground_distance(&b[n - 1], &target);
    assert!(near < miss, "the default steer ended {near} from the target, the network alone {miss}");
}

#[test]
fn bad_steering_settings_are_refused_with_an_error() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let model = Model::from_bundle(testing::tiny_bundle("bandai", &walk, 2, 11).expect("bundle")).expect("model");
    for (gain, max) in [(1.5, 1.0), (-0.1, 1.0), (f32::NAN, 1.0), (1.0, 0.0), (1.0, -1.0), (1.0, f32::INFINITY)] {
        let mut req = Request {
            corrections: Corrections::none(),
            ..Request::new(walk.clone(), 100, walk.clone(), 140, 30, walk.clone())
        };
        req.corrections.steering = Some(Steering { gain, max_cm_per_frame: max });
        match Transition::start(&model, req) {
            Err(e @ ApiError::BadSteering { .. }) => assert!(e.to_string().contains("gain"), "{e}"),
            Err(e) => panic!("gain {gain}, max {max}: another error: {e}"),
            Ok(_) => panic!("gain {gain}, max {max} was accepted"),
        }
    }
}

/// The shipped model on a long transition (120 frames between two frames of one walk, so the target is
/// reachable exactly): the default steer lands nearer than the network alone. Measured on the shipped bundle:
/// see the assertion's message for the figures of a failing run.
#[test]
fn on_the_shipped_model_steering_brings_a_long_transition_nearer_its_target() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let model = Model::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/phasewise-2part"))
        .expect("the shipped bundle");
    let (last, n) = (40, 120);
    let tf = last + n;
    let req = || Request {
        corrections: Corrections::none(),
        ..Request::new(walk.clone(), last, walk.clone(), tf, n, walk.clone())
    };
    let target = Frame::of_clip(&walk, tf);
    let plain = run(&model, req());
    let mut s = req();
    s.corrections.steering = Some(Steering::default());
    let steered = run(&model, s);
    let (miss, near) = (ground_distance(&plain[n - 1], &target), ground_distance(&steered[n - 1], &target));
    eprintln!("root ground miss at frame {n}: network {miss:.2}, steered {near:.2} (file units)");
    assert!(near < 0.5 * miss, "steered {near:.2} from the target's root, the network alone {miss:.2}");
}
