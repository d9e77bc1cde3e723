//! Line tracking (`api::steering::Tracking`): the root kept on interpolation's straight line from the last
//! context frame to the target, the body the network's, through the API. On a tiny random-weight bundle
//! (whose root strays by metres): gain 1 with a clamp that never binds puts every frame's root on the line's
//! point on the ground plane; the height's correction is exactly the documented window-mean difference, in the
//! output only; gain 0 without height changes nothing; bad settings are refused. On the shipped model, a
//! 120-frame transition cut from one walk stays nearer the ground truth's path tracked than alone.

use phasewise::api::{testing, ApiError, Corrections, Frame, Model, Request, Tracking, Transition};
use phasewise::motion::{bvh, Clip};

fn clip(name: &str) -> Clip {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips").join(name);
    bvh::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn run(model: &Model, req: Request) -> Vec<Frame> {
    Transition::start(model, req).expect("a valid request").run()
}

/// The joint whose translation carries the motion (the profile root; every other joint's translation is
/// the clip's constant offset): the one that moves most between two frames of the walk.
fn root_joint(walk: &Clip) -> usize {
    let (a, b) = (Frame::of_clip(walk, 0), Frame::of_clip(walk, 60));
    let moved = |j: usize| (a.translations[j] - b.translations[j]).norm();
    (0..a.translations.len()).max_by(|&i, &j| moved(i).total_cmp(&moved(j))).expect("joints")
}

#[test]
fn tracking_puts_the_root_on_the_line_and_moves_the_height_by_the_window_means() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let model = Model::from_bundle(testing::tiny_bundle("bandai", &walk, 2, 11).expect("bundle")).expect("model");
    let j = root_joint(&walk);
    let root = |f: &Frame| f.translations[j];
    let (last, tf, n) = (100usize, 140usize, 30usize);
    let req = || Request {
        corrections: Corrections::none(),
        ..Request::new(walk.clone(), last, walk.clone(), tf, n, walk.clone())
    };
    let (start, target) = (root(&Frame::of_clip(&walk, last)), root(&Frame::of_clip(&walk, tf)));
    let line = |k: usize| start.lerp(&target, k as f64 / n as f64);
    let plain = run(&model, req());
    let stray = (1..=n).map(|k| (root(&plain[k - 1]) - line(k)).xz().norm()).fold(0.0, f64::max);
    assert!(stray > 5.0, "the tiny bundle was expected to stray from the line (by {stray})");

    // Gain 1 and a clamp that never binds: every frame's root is on the line's point on the ground plane.
    let mut on = req();
    on.corrections.tracking = Some(Tracking { gain: 1.0, max_cm_per_frame: 1e6, height: false, ramp_frames: (0, 0) });
    let tracked = run(&model, on);
    for k in 1..=n {
        let d = (root(&tracked[k - 1]) - line(k)).xz().norm();
        // f32 states of positions of a few hundred cm: a few ulps of 3e-5.
        assert!(d < 1e-2, "frame {k}: the root is {d} from the line (the network alone strays {stray})");
    }

    // Gain 0 without height: the network's frames exactly.
    let mut zero = req();
    zero.corrections.tracking = Some(Tracking { gain: 0.0, max_cm_per_frame: 1.0, height: false, ramp_frames: (0, 0) });
    assert_eq!(run(&model, zero), plain, "gain 0 without height must give the network's frames exactly");

    // Height only: the ground path and the network's own state are untouched, so each frame's root height is
    // the plain one's plus the line's mean height over the last 30 frames less the network's (the 10 context
    // frames' heights fill both windows at first).
    let mut height = req();
    height.corrections.tracking =
        Some(Tracking { gain: 0.0, max_cm_per_frame: 1.0, height: true, ramp_frames: (0, 0) });
    let lifted = run(&model, height);
    let mut own: Vec<f64> = (last - 9..=last).map(|f| root(&Frame::of_clip(&walk, f)).y).collect();
    let mut straight = own.clone();
    let mut moved = 0.0f64;
    for k in 1..=n {
        let (p, h) = (root(&plain[k - 1]), root(&lifted[k - 1]));
        assert!((p.xz() - h.xz()).norm() < 1e-9, "frame {k}: height tracking moved the ground path");
        own.push(p.y);
        straight.push(line(k).y);
        let mean = |w: &[f64]| w[w.len().saturating_sub(30)..].iter().sum::<f64>() / w.len().min(30) as f64;
        let want = mean(&straight) - mean(&own);
        assert!((h.y - p.y - want).abs() < 1e-2, "frame {k}: height moved {} against {want}", h.y - p.y);
        moved = moved.max(want.abs());
    }
    // The check above means something only if the corrections are not all ~0 (0.46 cm at most on this bundle).
    assert!(moved > 0.1, "the tiny bundle was expected to drift in height (largest correction {moved})");
}

#[test]
fn bad_tracking_settings_are_refused_with_an_error() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let model = Model::from_bundle(testing::tiny_bundle("bandai", &walk, 2, 11).expect("bundle")).expect("model");
    for (gain, max) in [(1.5, 1.0), (-0.1, 1.0), (f32::NAN, 1.0), (1.0, 0.0), (1.0, -1.0), (1.0, f32::INFINITY)] {
        let mut req = Request {
            corrections: Corrections::none(),
            ..Request::new(walk.clone(), 100, walk.clone(), 140, 30, walk.clone())
        };
        req.corrections.tracking = Some(Tracking { gain, max_cm_per_frame: max, height: true, ramp_frames: (0, 0) });
        match Transition::start(&model, req) {
            Err(e @ ApiError::BadTracking { .. }) => assert!(e.to_string().contains("gain"), "{e}"),
            Err(e) => panic!("gain {gain}, max {max}: another error: {e}"),
            Ok(_) => panic!("gain {gain}, max {max} was accepted"),
        }
    }
    // A ramp that ends before it starts.
    let mut req = Request {
        corrections: Corrections::none(),
        ..Request::new(walk.clone(), 100, walk.clone(), 140, 30, walk.clone())
    };
    req.corrections.tracking = Some(Tracking { ramp_frames: (60, 20), ..Tracking::default() });
    match Transition::start(&model, req) {
        Err(e @ ApiError::BadTracking { .. }) => assert!(e.to_string().contains("ramp"), "{e}"),
        Err(e) => panic!("ramp (60, 20): another error: {e}"),
        Ok(_) => panic!("ramp (60, 20) was accepted"),
    }
}

/// The shipped model on a long transition cut from one walk (120 frames, so the ground truth is the clip's own
/// frames): tracked, the root's ground position stays nearer the ground truth's over the transition than the
/// network's own. Measured: 4.39 cm on average for the network alone (the sampler trained with the root-path
/// loss at weight 2; the ones before it 5.70 and 16.2), 3.13 tracked. The bound: tracking removes at least a quarter of the
/// network's own distance (with tracking off the two are equal).
#[test]
fn on_the_shipped_model_tracking_keeps_a_long_transition_nearer_the_ground_truths_path() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let model = Model::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/phasewise-2part"))
        .expect("the shipped bundle");
    let j = root_joint(&walk);
    let (last, n) = (40usize, 120usize);
    let req = || Request {
        corrections: Corrections::none(),
        ..Request::new(walk.clone(), last, walk.clone(), last + n, n, walk.clone())
    };
    let plain = run(&model, req());
    let mut t = req();
    t.corrections.tracking = Some(Tracking::default());
    let tracked = run(&model, t);
    let off = |frames: &[Frame]| {
        (1..=n)
            .map(|k| (frames[k - 1].translations[j] - Frame::of_clip(&walk, last + k).translations[j]).xz().norm())
            .sum::<f64>()
            / n as f64
    };
    let (a, b) = (off(&plain), off(&tracked));
    eprintln!("mean root ground distance from the ground truth over {n} frames: network {a:.2}, tracked {b:.2}");
    assert!(b < 0.75 * a, "tracked {b:.2} from the ground truth's path on average, the network alone {a:.2}");
}
