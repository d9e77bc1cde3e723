//! No user path reads a frame after the last context frame: a transition's frames are the same, bit for bit,
//! whatever the context clip holds after its context frame. Checked on the tiny random-weight bundle (whose
//! online phases come from the PAE on the frames up to the context) and on the shipped model (whose come from
//! its context phase estimator), with the request's defaults, and with every online correction on.

use phasewise::api::{testing, Frame, Model, Request, Transition};
use phasewise::motion::{bvh, Clip};

fn clip(name: &str) -> Clip {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips").join(name);
    bvh::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `c` with every frame after `last` replaced: the root moved 3 m and turned, every other joint's rotation
/// taken from `other` (cycled), so any read of those frames shows.
fn scrambled_after(c: &Clip, last: usize, other: &Clip) -> Clip {
    let mut out = c.clone();
    let j = c.joints();
    let turn = nalgebra::UnitQuaternion::from_euler_angles(0.0, 1.3, 0.0);
    for f in last + 1..c.frames() {
        let src = f % other.frames();
        for k in 0..j {
            out.rotations[f * j + k] = if k == 0 { turn * c.rotations[f * j] } else { other.rotations[src * j + k] };
        }
        out.translations[f * j] += nalgebra::Vector3::new(300.0, 0.0, -200.0);
    }
    out
}

fn frames(model: &Model, req: Request) -> Vec<Frame> {
    Transition::start(model, req).expect("start").run()
}

fn check(model: &Model, len: usize) {
    let (walk, run, wave) = (
        clip("dataset-2_walk_normal_013.bvh"),
        clip("dataset-2_run_normal_001.bvh"),
        clip("dataset-2_wave-left-hand_normal_001.bvh"),
    );
    let last = 100;
    let changed = scrambled_after(&walk, last, &run);
    assert_ne!(changed.rotations, walk.rotations, "the scramble changed nothing");
    let req = |context: Clip| Request::new(context, last, run.clone(), 40, len, wave.clone());
    assert_eq!(
        frames(model, req(walk.clone())),
        frames(model, req(changed.clone())),
        "the defaults read past the context"
    );
    // The online corrections too.
    let full = |context: Clip| {
        let mut r = req(context);
        r.corrections.foot_lock = true;
        r.corrections.steering = Some(Default::default());
        r.corrections.tracking = Some(Default::default());
        r
    };
    assert_eq!(frames(model, full(walk.clone())), frames(model, full(changed)), "a correction read past the context");
}

#[test]
fn the_tiny_bundle_reads_nothing_after_the_context_frame() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let model = Model::from_bundle(testing::tiny_bundle("bandai", &walk, 2, 11).expect("bundle")).expect("model");
    check(&model, 12);
}

#[test]
fn the_shipped_model_reads_nothing_after_the_context_frame() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/phasewise-2part");
    let model = Model::load(&dir).expect("the shipped model loads");
    assert!(model.has_context_phase_estimator(), "the shipped bundle gives online context phases by its estimator");
    check(&model, 30);
}
