//! The transition API's mechanics on a tiny random-weight bundle (no trained model needed): N frames of the
//! source skeleton, determinism per seed, batches equal single runs, edits act, and every bad input gets its
//! error.

use phasewise::api::bundle::FileEntry;
use phasewise::api::{
    testing, ApiError, BatchTransition, Bundle, Corrections, Edits, Frame, Model, PhaseWindow, Request, StyleSwap,
    Transition,
};
use phasewise::models::style::StyleInput;
use phasewise::motion::{bvh, Clip};
use std::sync::OnceLock;

fn clip(name: &str) -> Clip {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips").join(name);
    bvh::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

struct Fixture {
    model: Model,
    walk: Clip,
    run: Clip,
    wave: Clip,
}

fn fx() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let walk = clip("dataset-2_walk_normal_013.bvh");
        let model = Model::from_bundle(testing::tiny_bundle("bandai", &walk, 2, 11).expect("bundle")).expect("model");
        Fixture {
            model,
            walk,
            run: clip("dataset-2_run_normal_001.bvh"),
            wave: clip("dataset-2_wave-left-hand_normal_001.bvh"),
        }
    })
}

/// Walk frames 91..=100 as context, run frame 40 as target, the wave clip as style.
fn request(len: usize) -> Request {
    let f = fx();
    Request {
        corrections: Corrections::none(),
        ..Request::new(f.walk.clone(), 100, f.run.clone(), 40, len, f.wave.clone())
    }
}

fn run(req: Request) -> Vec<Frame> {
    Transition::start(&fx().model, req).expect("start").run()
}

fn max_diff(a: &[Frame], b: &[Frame]) -> f64 {
    assert_eq!(a.len(), b.len());
    let mut d = 0.0f64;
    for (x, y) in a.iter().zip(b) {
        for (p, q) in x.rotations.iter().zip(&y.rotations) {
            d = d.max((p.coords - q.coords).abs().max());
        }
        for (p, q) in x.translations.iter().zip(&y.translations) {
            d = d.max((p - q).abs().max());
        }
    }
    d
}

#[test]
fn n_frames_of_the_source_skeleton_then_none() {
    let f = fx();
    let mut t = Transition::start(&f.model, request(7)).unwrap();
    assert_eq!((t.length(), t.generated(), t.done()), (7, 0, false));
    let mut frames = Vec::new();
    while let Some(fr) = t.step() {
        assert_eq!(fr.rotations.len(), f.walk.joints());
        assert_eq!(fr.translations.len(), f.walk.joints());
        assert!(fr.translations.iter().all(|v| v.iter().all(|x| x.is_finite())));
        frames.push(fr);
    }
    assert_eq!(frames.len(), 7);
    assert!(t.done() && t.step().is_none() && t.run().is_empty());
    // Static joints (bandai's joint_Root) and every non-root translation are the source's last context frame.
    let src = Frame::of_clip(&f.walk, 100);
    let root_joint = f.walk.skeleton.index("joint_Root").unwrap();
    let hips = f.walk.skeleton.index("Hips").unwrap();
    for fr in &frames {
        assert_eq!(fr.rotations[root_joint], src.rotations[root_joint]);
        for j in (0..f.walk.joints()).filter(|&j| j != hips) {
            assert_eq!(fr.translations[j], src.translations[j]);
        }
    }
    // The clip: 10 context frames (the source's own) then the 7 generated, at the model's rate.
    let c = t.to_clip(&frames, true).unwrap();
    assert_eq!(c.frames(), 17);
    assert_eq!(Frame::of_clip(&c, 9), src);
    assert_eq!(Frame::of_clip(&c, 16), frames[6]);
    assert!((c.fps() - 30.0).abs() < 1e-9);
    assert!(t.target_error_cm(&frames[6]).unwrap().is_finite());
}

#[test]
fn one_frame_transitions_work() {
    assert_eq!(run(request(1)).len(), 1);
}

#[test]
fn same_seed_same_frames_and_the_seed_matters() {
    for seed in [0u64, 5] {
        let mut a = request(6);
        a.seed = seed;
        let b = a.clone();
        assert_eq!(run(a), run(b), "seed {seed}: two runs differ");
    }
    let mut a = request(6);
    a.seed = 5;
    let mut b = request(6);
    b.seed = 6;
    let mut z = request(6);
    z.seed = 0;
    let (fa, fb, fz) = (run(a), run(b), run(z));
    assert!(max_diff(&fa, &fb) > 1e-6, "seeds 5 and 6 give the same frames");
    assert!(max_diff(&fa, &fz) > 1e-6, "seed 5 gives the mean (seed 0) frames");
}

#[test]
fn a_batch_equals_its_single_runs() {
    let f = fx();
    let mut reqs = vec![request(5), request(5), request(5)];
    reqs[1].seed = 9;
    reqs[2] = Request {
        corrections: Corrections::none(),
        ..Request::new(f.run.clone(), 30, f.walk.clone(), 150, 5, f.walk.clone())
    };
    reqs[2].edits = Edits::none().amplitude("arms", 2.0).frequency("rest", 0.5);
    // The batch computes each distinct style input once: characters 0 and 1 share the wave clip, 2 has the
    // walk, 3 the wave from another start frame, 4 the wave with the walk's arms swapped in, and 5 the plain
    // wave again after that swap.
    let mut later = request(5);
    later.style_start = 20;
    let mut swapped = request(5);
    swapped.swaps.push(StyleSwap { part: "arms".into(), clip: f.walk.clone(), start: 0 });
    reqs.extend([later, swapped, request(5)]);
    let singles: Vec<Vec<Frame>> = reqs.iter().cloned().map(run).collect();
    let mut batch = BatchTransition::start(&f.model, reqs).unwrap();
    assert_eq!(batch.batch(), 6);
    let out = batch.run();
    for (b, (x, y)) in out.iter().zip(&singles).enumerate() {
        // One GEMM over 3 rows instead of three over 1 row sums in another order: float rounding only.
        let d = max_diff(x, y);
        assert!(d < 1e-4, "character {b}: batch and single runs differ by {d}");
    }
    assert!(max_diff(&out[0], &out[1]) > 1e-6, "different seeds in one batch gave the same frames");
    assert!(max_diff(&out[0], &out[3]) > 1e-6, "another style start frame gave the same frames");
    assert!(max_diff(&out[0], &out[4]) > 1e-6, "a swapped part's style gave the same frames");
}

#[test]
fn edits_change_the_frames_and_can_change_between_steps() {
    let f = fx();
    let plain = run(request(6));
    let mut r = request(6);
    r.edits = Edits::none().amplitude("arms", 0.0);
    assert!(max_diff(&run(r), &plain) > 1e-6, "zeroing the arms' amplitude changed nothing");
    // Unit scales are no edit at all.
    let mut r = request(6);
    r.edits = Edits::none().amplitude("arms", 1.0).frequency("rest", 1.0);
    assert_eq!(run(r), plain);
    // Edits set after step 3 leave steps 1-3 as they were.
    let mut t = Transition::start(&f.model, request(6)).unwrap();
    let mut frames: Vec<Frame> = (0..3).map(|_| t.step().unwrap()).collect();
    t.set_edits(&Edits::none().frequency("arms", 2.5)).unwrap();
    frames.extend(t.run());
    assert_eq!(&frames[..3], &plain[..3]);
    assert!(max_diff(&frames[3..], &plain[3..]) > 1e-6);
}

#[test]
fn style_swap_and_phase_window_are_inputs() {
    let f = fx();
    let plain = run(request(4));
    let mut r = request(4);
    r.swaps = vec![StyleSwap { part: "arms".into(), clip: f.walk.clone(), start: 20 }];
    assert!(max_diff(&run(r), &plain) > 1e-6, "a style swap changed nothing");
    let mut r = request(4);
    assert_eq!(r.phase_window, PhaseWindow::Online, "the default phase window reads nothing past the context");
    r.phase_window = PhaseWindow::Centered;
    assert!(max_diff(&run(r), &plain) > 1e-6, "the centred phase window changed nothing");
}

fn err(req: Request) -> ApiError {
    match Transition::start(&fx().model, req) {
        Ok(_) => panic!("the request was accepted"),
        Err(e) => e,
    }
}

#[test]
fn every_bad_input_gets_its_error() {
    let f = fx();
    assert!(matches!(err(request(0)), ApiError::Length { length: 0, .. }));
    assert!(matches!(err(request(usize::MAX)), ApiError::Length { .. }));
    let mut r = request(5);
    r.context_frame = 8; // needs 10 context frames: 9 is the first valid last frame
    assert!(matches!(err(r), ApiError::FrameOutOfRange { frame: 8, .. }));
    let mut r = request(5);
    r.context_frame = f.walk.frames();
    assert!(matches!(err(r), ApiError::FrameOutOfRange { .. }));
    let mut r = request(5);
    r.target_frame = f.run.frames();
    let e = err(r);
    assert!(matches!(e, ApiError::FrameOutOfRange { ref which, .. } if which == "target"), "{e}");
    // A style clip shorter than 120 frames (the run has 68), and a start too late in a long one.
    let mut r = request(5);
    r.style = f.run.clone();
    assert!(matches!(err(r), ApiError::TooShort { need: 120, .. }));
    let mut r = request(5);
    r.style_start = f.wave.frames() - 119;
    assert!(matches!(err(r), ApiError::TooShort { .. }));
    // Unknown part names, in edits and swaps; bad scales.
    let mut r = request(5);
    r.edits = Edits::none().amplitude("tail", 2.0);
    let e = err(r);
    assert!(matches!(e, ApiError::UnknownPart { ref name, .. } if name == "tail"), "{e}");
    assert!(e.to_string().contains("arms, rest"), "{e}");
    let mut r = request(5);
    r.swaps = vec![StyleSwap { part: "wings".into(), clip: f.walk.clone(), start: 0 }];
    assert!(matches!(err(r), ApiError::UnknownPart { .. }));
    // Beyond MAX_EDIT_SCALE too: a scale of 1e30 made every frame of the shipped model NaN.
    for bad in [f32::NAN, f32::INFINITY, -1.0, phasewise::api::MAX_EDIT_SCALE * 1.01, 1e30] {
        let mut r = request(5);
        r.edits = Edits::none().frequency("arms", bad);
        assert!(matches!(err(r), ApiError::BadEdit { .. }), "scale {bad} accepted");
        let mut r = request(5);
        r.edits = Edits::none().amplitude("arms", bad);
        assert!(matches!(err(r), ApiError::BadEdit { .. }), "amplitude {bad} accepted");
    }
    let mut r = request(5);
    r.edits = Edits::none().amplitude("arms", phasewise::api::MAX_EDIT_SCALE);
    assert!(Transition::start(&f.model, r).is_ok(), "the largest allowed scale is refused");
    // A clip of another skeleton: one joint renamed, or removed.
    let mut other = f.walk.clone();
    other.skeleton.joints[5].name = "Tail".into();
    let mut r = request(5);
    r.target = other;
    assert!(matches!(err(r), ApiError::Skeleton { ref which, .. } if which == "target"));
    // Another frame rate.
    let mut r = request(5);
    r.context.frame_time = 1.0 / 60.0;
    assert!(matches!(err(r), ApiError::Fps { .. }));
    // Non-finite values and malformed clips built in code.
    let mut r = request(5);
    r.style.translations[3] = nalgebra::Vector3::new(f64::NAN, 0.0, 0.0);
    assert!(matches!(err(r), ApiError::NonFinite { frame: 0, .. }));
    let mut r = request(5);
    r.context.rotations.pop();
    assert!(matches!(err(r), ApiError::MalformedClip { .. }));
    let mut r = request(5);
    r.target.rotations.clear();
    r.target.translations.clear();
    assert!(matches!(err(r), ApiError::MalformedClip { .. }));
    // Edits changed between steps are checked too, and leave the transition as it was.
    let mut t = Transition::start(&f.model, request(3)).unwrap();
    assert!(matches!(t.set_edits(&Edits::none().amplitude("nose", 1.0)), Err(ApiError::UnknownPart { .. })));
    assert_eq!(t.run(), run(request(3)));
}

#[test]
fn batch_errors_name_the_character() {
    let f = fx();
    match BatchTransition::start(&f.model, vec![request(4), request(5)]) {
        Err(ApiError::Batch { what }) => assert!(what.contains("one length"), "{what}"),
        other => panic!("{:?}", other.err()),
    }
    assert!(matches!(BatchTransition::start(&f.model, vec![]), Err(ApiError::Batch { .. })));
    let mut bad = request(4);
    bad.target_frame = 10_000;
    match BatchTransition::start(&f.model, vec![request(4), bad]) {
        Err(e @ ApiError::Character { index: 1, .. }) => {
            assert!(matches!(e.root(), ApiError::FrameOutOfRange { .. }));
            assert!(e.to_string().starts_with("character 1: "), "{e}");
        }
        other => panic!("{:?}", other.err()),
    }
    let mut b = BatchTransition::start(&f.model, vec![request(4)]).unwrap();
    assert!(matches!(b.set_edits(3, &Edits::none()), Err(ApiError::Batch { .. })));
    let frames = b.run().remove(0);
    assert!(matches!(b.target_error_cm(1, &frames[0]), Err(ApiError::Batch { .. })));
    assert!(matches!(b.to_clip(2, &frames, true), Err(ApiError::Batch { .. })));
    let alien = Frame { rotations: vec![], translations: vec![] };
    assert!(matches!(b.target_error_cm(0, &alien), Err(ApiError::Batch { .. })));
    assert!(matches!(b.to_clip(0, &[alien], false), Err(ApiError::Batch { .. })));
    assert_eq!(b.to_clip(0, &frames, false).unwrap().frames(), 4);
}

#[test]
fn bundles_save_load_and_refuse_damage() {
    let f = fx();
    let dir = std::env::temp_dir().join(format!("phasewise_api_bundle_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let b = testing::tiny_bundle("bandai", &f.walk, 2, 11).unwrap();
    b.save(&dir).unwrap();
    // Loading from the directory and from the bytes of the files gives the same model: the same frames.
    let from_dir = Model::load(&dir).unwrap();
    assert_eq!(from_dir.part_names(), ["arms", "rest"]);
    let rd = |n: &str| std::fs::read(dir.join(n)).unwrap();
    let from_bytes = Model::from_bundle(
        Bundle::from_bytes(
            &rd("model.toml"),
            &rd("profile.toml"),
            rd("pae.safetensors"),
            rd("moe.safetensors"),
            rd("sampler.safetensors"),
        )
        .unwrap(),
    )
    .unwrap();
    let frames = |m: &Model| Transition::start(m, request(3)).unwrap().run();
    assert_eq!(frames(&from_dir), run(request(3)));
    assert_eq!(frames(&from_bytes), run(request(3)));
    // The manifest is plain text with no path of this machine.
    let toml = String::from_utf8(rd("model.toml")).unwrap();
    assert!(toml.contains("format_version = 1") && toml.contains("profile = \"bandai\""), "{toml}");
    assert!(!toml.contains(&*std::env::temp_dir().to_string_lossy()), "{toml}");

    // Damage: a flipped byte in a weight file, a swapped file, another format version, a missing file.
    let mut pae = rd("pae.safetensors");
    let n = pae.len();
    pae[n - 3] ^= 1;
    let e = Bundle::from_bytes(
        &rd("model.toml"),
        &rd("profile.toml"),
        pae,
        rd("moe.safetensors"),
        rd("sampler.safetensors"),
    )
    .unwrap_err();
    assert!(matches!(e, ApiError::Digest { .. }), "{e}");
    let e = Bundle::from_bytes(
        &rd("model.toml"),
        &rd("profile.toml"),
        rd("moe.safetensors"),
        rd("pae.safetensors"),
        rd("sampler.safetensors"),
    )
    .unwrap_err();
    assert!(matches!(e, ApiError::Digest { .. }), "{e}");
    let v2 = toml.replace("format_version = 1", "format_version = 2");
    let e = Bundle::from_bytes(
        v2.as_bytes(),
        &rd("profile.toml"),
        rd("pae.safetensors"),
        rd("moe.safetensors"),
        rd("sampler.safetensors"),
    )
    .unwrap_err();
    assert!(matches!(e, ApiError::Version { .. }), "{e}");
    let e = Bundle::from_bytes(b"not toml [", &rd("profile.toml"), vec![], vec![], vec![]).unwrap_err();
    assert!(matches!(e, ApiError::Manifest { .. }), "{e}");
    std::fs::remove_file(dir.join("moe.safetensors")).unwrap();
    assert!(matches!(Model::load(&dir), Err(ApiError::Read { .. })));
    assert!(matches!(Model::load(&dir.join("nowhere")), Err(ApiError::NotABundle { .. })));

    // Pieces of two bundles (a 1-part PAE with a 2-part BPMoE and sampler), digests made consistent: the
    // validation names the disagreement.
    let one = testing::tiny_bundle("bandai", &f.walk, 1, 11).unwrap();
    let mut mixed = b.clone();
    mixed.pae = one.pae.clone();
    mixed.manifest.files.pae = one.manifest.files.pae.clone();
    let e = Model::from_bundle(mixed).unwrap_err();
    assert!(matches!(e, ApiError::Mismatch { .. }), "{e}");
    // A damaged checkpoint whose digest was updated: the checkpoint's own checksum catches it.
    let mut damaged = b.clone();
    let n = damaged.sampler.len();
    damaged.sampler[n - 5] ^= 4;
    damaged.manifest.files.sampler = FileEntry::of("sampler.safetensors", &damaged.sampler);
    let e = Model::from_bundle(damaged).unwrap_err();
    assert!(matches!(e, ApiError::Checkpoint { .. }), "{e}");
    // The PAE where the sampler belongs: not a sampler model.
    let mut swapped = b.clone();
    swapped.sampler = b.pae.clone();
    swapped.manifest.files.sampler = FileEntry::of("sampler.safetensors", &swapped.sampler);
    let e = Model::from_bundle(swapped).unwrap_err();
    assert!(matches!(e, ApiError::Component { .. }), "{e}");
    // A sampler whose pace input names a state entry it does not have (digests consistent): refused by name,
    // before any layer is sized by it.
    let ck = phasewise::io::checkpoint::Checkpoint::from_bytes(b.sampler.clone()).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(ck.config()).unwrap();
    let cfg: phasewise::models::sampler::SamplerConfig = serde_json::from_value(v["model"]["config"].clone()).unwrap();
    let mut p = phasewise::params::Params::new();
    let _ = phasewise::models::sampler::Sampler::new(&mut p, cfg, &mut phasewise::rng::Rng::new(0));
    ck.load_into(&mut p, |_| Ok(())).unwrap();
    v["model"]["config"]["pace_from"] = serde_json::json!([1_000_000_000]);
    let file = dir.join("hostile-sampler.safetensors");
    phasewise::io::checkpoint::save(&file, &p, &v.to_string(), None).unwrap();
    let mut hostile = b.clone();
    hostile.sampler = std::fs::read(&file).unwrap();
    hostile.manifest.files.sampler = FileEntry::of("sampler.safetensors", &hostile.sampler);
    let e = Model::from_bundle(hostile).unwrap_err();
    assert!(matches!(e, ApiError::Component { .. }) && e.to_string().contains("pace input"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn models_are_shared_across_threads_and_transitions_move_between_them() {
    fn shared<T: Send + Sync>() {}
    fn movable<T: Send>() {}
    shared::<Model>();
    movable::<Transition<'static>>();
    movable::<BatchTransition<'static>>();
    // Two threads, one model, the same request: the same frames.
    let f = fx();
    let frames = std::thread::scope(|s| {
        let a = s.spawn(|| run(request(3)));
        let b = s.spawn(|| run(request(3)));
        (a.join().unwrap(), b.join().unwrap())
    });
    assert_eq!(frames.0, frames.1);
    let _ = &f.model;
}

#[test]
fn the_output_clip_is_written_as_bvh_and_reads_back() {
    let f = fx();
    let mut t = Transition::start(&f.model, request(12)).unwrap();
    let frames = t.run();
    let c = t.to_clip(&frames, true).unwrap();
    let path = std::env::temp_dir().join(format!("phasewise_api_out_{}.bvh", std::process::id()));
    bvh::write(&c, &path).unwrap();
    let back = bvh::load(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(back.frames(), 22);
    assert_eq!(back.skeleton.names(), f.walk.skeleton.names());
    assert!((back.frame_time - 1.0 / 30.0).abs() < 1e-6, "frame time {}", back.frame_time);
    // The written root translations are the generated ones (to the file's printed precision).
    let hips = f.walk.skeleton.index("Hips").unwrap();
    for (k, fr) in frames.iter().enumerate() {
        let d = (back.translation(10 + k, hips) - fr.translations[hips]).norm();
        assert!(d < 1e-3, "frame {k}: the root moved {d} through the file");
    }
}

/// The sampler checkpoint of `b` rewritten with its config's `"model"` object changed by `edit` (the weights
/// kept), and the manifest's digest updated so only the config differs.
fn with_sampler_config(b: &Bundle, edit: impl Fn(&mut serde_json::Value)) -> Bundle {
    use phasewise::io::checkpoint::{to_bytes, Checkpoint};
    let ck = Checkpoint::from_bytes(b.sampler.clone()).unwrap();
    let mut cfg: serde_json::Value = serde_json::from_str(ck.config()).unwrap();
    let sc: phasewise::models::sampler::SamplerConfig = serde_json::from_value(cfg["model"]["config"].clone()).unwrap();
    let mut p = phasewise::params::Params::new();
    let _ = phasewise::models::sampler::Sampler::new(&mut p, sc, &mut phasewise::rng::Rng::new(0));
    ck.load_into(&mut p, |_| Ok(())).unwrap();
    edit(&mut cfg["model"]);
    let mut out = b.clone();
    out.sampler = to_bytes(&p, &cfg.to_string(), None).unwrap();
    out.manifest.files.sampler = FileEntry::of("sampler.safetensors", &out.sampler);
    out
}

#[test]
fn the_motion_style_ablation_reads_its_normalised_features_and_needs_the_norm() {
    let f = fx();
    let b = testing::tiny_bundle_with("bandai", &f.walk, 2, 11, StyleInput::Motion).expect("motion bundle");
    let model = Model::from_bundle(b.clone()).expect("the motion-style bundle loads");
    assert_eq!(model.manifest().style_input, StyleInput::Motion);
    let go = |r: Request| Transition::start(&model, r).expect("start").run();
    let plain = go(request(6));
    assert_eq!(plain.len(), 6);
    assert!(plain.iter().all(|fr| fr.translations.iter().all(|v| v.iter().all(|x| x.is_finite()))));
    assert_eq!(max_diff(&go(request(6)), &plain), 0.0, "same request, same frames");
    // The style clip is read: another clip changes the frames.
    let mut r = request(6);
    r.style = f.walk.clone();
    assert!(max_diff(&go(r), &plain) > 1e-6, "another style clip changed nothing");
    // A swap copies the part's joints' feature rows: from the style clip itself at the same start it is a
    // no-op; from another clip it changes the frames.
    let mut r = request(6);
    r.swaps = vec![StyleSwap { part: "arms".into(), clip: f.wave.clone(), start: 0 }];
    assert_eq!(max_diff(&go(r), &plain), 0.0, "swapping in the style clip's own arms changed the frames");
    let mut r = request(6);
    r.swaps = vec![StyleSwap { part: "arms".into(), clip: f.walk.clone(), start: 0 }];
    assert!(max_diff(&go(r), &plain) > 1e-6, "a swap from another clip changed nothing");

    // Row by row: the swap replaces exactly the 12 feature rows of each non-root joint of the part.
    use phasewise::api::bridge;
    let (style_c, donor_c) = (
        bridge::bind(&model, f.wave.clone(), "style").unwrap(),
        bridge::bind(&model, f.walk.clone(), "donor").unwrap(),
    );
    let sf = model.style_frames();
    let mut style = bridge::style_input(&model, &style_c.motion(), 0, sf);
    let donor = bridge::style_input(&model, &donor_c.motion(), 0, sf);
    let orig = style.clone();
    let arms = model.part_names().iter().position(|p| p == "arms").unwrap();
    bridge::swap_part(&model, &mut style, &donor, arms);
    let (t, joints) = (sf - 1, model.pose_layout().joints);
    let root = model.pose_layout().root;
    let scheme = model.profile().parts(2).unwrap();
    let arm_joints = &scheme[arms].joints;
    assert_eq!(style.len(), 12 * (joints - 1) * t);
    for j in (0..joints).filter(|&j| j != root) {
        let k = if j > root { j - 1 } else { j };
        for c in 0..12 {
            let r = (c * (joints - 1) + k) * t..(c * (joints - 1) + k + 1) * t;
            let want = if arm_joints.contains(&style_c.frames.skeleton.joints[j]) {
                &donor[r.clone()]
            } else {
                &orig[r.clone()]
            };
            assert_eq!(&style[r], want, "joint {j} component {c}");
        }
    }
    assert_ne!(style, orig, "the arms' rows differ between the clips");

    // Without the trainer's norm, or with one of the wrong size or non-finite, the bundle is refused.
    let rebuilt = with_sampler_config(&b, |_| {});
    assert!(Model::from_bundle(rebuilt).is_ok(), "rewriting the config unchanged keeps it loadable");
    let no_norm = with_sampler_config(&b, |m| {
        m.as_object_mut().unwrap().remove("style_norm");
    });
    let e = Model::from_bundle(no_norm).unwrap_err();
    assert!(matches!(e, ApiError::Component { .. }) && e.to_string().contains("style_norm"), "{e}");
    let short = with_sampler_config(&b, |m| {
        m["style_norm"]["mean"].as_array_mut().unwrap().pop();
    });
    assert!(matches!(Model::from_bundle(short).unwrap_err(), ApiError::Component { .. }));
    let zero_std = with_sampler_config(&b, |m| m["style_norm"]["std"][1] = serde_json::json!(0.0));
    assert!(matches!(Model::from_bundle(zero_std).unwrap_err(), ApiError::Component { .. }));
}

#[test]
fn the_foot_lock_leaves_the_last_frame_and_the_skeleton_alone() {
    let f = fx();
    let plain = run(request(12));
    let mut r = request(12);
    r.corrections.foot_lock = true;
    let locked = run(r);
    assert_eq!(locked.len(), plain.len());
    assert!(locked.iter().all(|fr| fr.rotations.len() == f.walk.joints()
        && fr.translations.iter().all(|v| v.iter().all(|x| x.is_finite()))
        && fr.rotations.iter().all(|q| q.coords.iter().all(|x| x.is_finite()))));
    assert_eq!(max_diff(&locked[11..], &plain[11..]), 0.0, "the foot lock moved the last frame");
    // It changes only rotations: every translation (the root's motion and the bones) is the network's.
    for (a, b) in locked.iter().zip(&plain) {
        assert_eq!(a.translations, b.translations);
    }
}
