//! The phasewise methods as the evaluation names them (`MethodSpec`: kind, parts, corrections): the command
//! line's cross product and its refusals, bundle lookup under --model, availability, and the
//! Inbetweener contract (exactly L poses of the query's body; a batch equals its single queries; another
//! skeleton is refused), on a tiny random-weight bundle.

use nalgebra::Vector3;
use phasewise::api::testing;
use phasewise::api::Corrections;
use phasewise::data::build::clip_frames;
use phasewise::data::features::{foot_floors, SeqFrames};
use phasewise::data::{PartInfo, Settings};
use phasewise::eval::method::{self, Inbetweener, Kind, MethodError, MethodSpec, Query, StyleClip};
use phasewise::eval::pose::{Body, Pose};
use phasewise::motion::{bvh, profile, Clip};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn clip(name: &str) -> Clip {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips").join(name);
    bvh::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The evaluation's view of a clip: its body, every frame as a pose, and the part schemes.
fn eval_view(c: &Clip) -> (Body, Vec<Pose>, BTreeMap<String, Vec<PartInfo>>) {
    let settings = Settings::default();
    let cf = clip_frames(c, &profile::builtin("bandai").unwrap(), &settings).unwrap();
    let seq = SeqFrames::new(cf.frames, cf.skeleton.joints.len(), &cf.pos, &cf.rot);
    let offsets = cf.skeleton.offsets_cm.iter().map(|o| Vector3::new(o[0] as f64, o[1] as f64, o[2] as f64)).collect();
    let floors = foot_floors(&seq, &cf.rig.feet, &settings.contacts);
    let body = Body::new(cf.skeleton.parents.clone(), offsets, cf.rig.clone(), floors);
    let poses = (0..cf.frames).map(|t| body.pose_at(&seq, t)).collect();
    (body, poses, cf.parts)
}

/// The walk's frames 30..150 as the style clip of a query.
fn walk_style(walk: &Clip, body: &Body, poses: &[Pose]) -> StyleClip {
    StyleClip {
        style: "walk".into(),
        clip: walk.name.clone(),
        start: 30,
        body: body.clone(),
        poses: poses[30..150].to_vec(),
        modified: None,
    }
}

/// A query of `l` frames after the walk's context frames 40..50, styled by the walk.
fn walk_query<'a>(
    body: &'a Body, parts: &'a BTreeMap<String, Vec<PartInfo>>, poses: &'a [Pose], style: &'a StyleClip, l: usize,
) -> Query<'a> {
    Query { body, parts, context: &poses[40..50], target: &poses[50 + l], length: l, style, seed: 0, lead: None }
}

/// The phasewise bundle of `parts` parts with the corrections `list` (`track+land`).
fn pw(parts: usize, list: &str) -> MethodSpec {
    MethodSpec::phasewise(parts, Corrections::parse(list).unwrap())
}

/// The walk clip, and a fresh models folder holding a tiny 2-part bundle trained on it (5 steps per stage).
fn walk_and_tiny_bundle(tag: &str) -> (Clip, PathBuf) {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let dir = models_dir(tag);
    testing::tiny_bundle("bandai", &walk, 2, 5).unwrap().save(&dir.join("phasewise-2part")).unwrap();
    (walk, dir)
}

fn models_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("phasewise_api_eval_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn phasewise_methods_resolve_their_bundles_and_fill_in() {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let dir = models_dir("registry");
    // Nothing there yet: the phasewise methods are not available, and say which directory they need.
    assert_eq!(method::available(Some(&dir)), vec!["zero_velocity", "interpolation"]);
    match method::create(&pw(2, "none"), Some(&dir)) {
        Err(e @ MethodError::NotAvailable { .. }) => {
            assert!(e.to_string().contains(&*dir.join("phasewise-2part").to_string_lossy()), "{e}")
        }
        _ => panic!("phasewise 2-part must not be available without its bundle"),
    }
    testing::tiny_bundle("bandai", &walk, 2, 5).unwrap().save(&dir.join("phasewise-2part")).unwrap();
    // The bundle serves its method with any corrections (`api::Corrections`): one bundle directory whatever
    // the corrections.
    assert_eq!(method::available(Some(&dir)), vec!["zero_velocity", "interpolation", "phasewise 2-part"]);
    assert_eq!(method::bundle_dir(&pw(2, "track+land+foot-lock"), Some(&dir)), Some(dir.join("phasewise-2part")));
    assert_eq!(method::bundle_dir(&MethodSpec::baseline(Kind::Interpolation), Some(&dir)), None);
    // --model may also be the bundle directory itself.
    assert!(method::is_available(&pw(2, "land"), Some(&dir.join("phasewise-2part"))));
    assert!(!method::is_available(&pw(5, "none"), Some(&dir.join("phasewise-2part"))));
    // A directory that is not a bundle is refused with the bundle's own error.
    std::fs::create_dir_all(dir.join("phasewise-1part")).unwrap();
    std::fs::write(dir.join("phasewise-1part/model.toml"), "format = \"other\"").unwrap();
    assert!(matches!(method::create(&pw(1, "none"), Some(&dir)), Err(MethodError::Load { .. })));

    let mut m = method::create(&pw(2, "none"), Some(&dir)).unwrap();
    assert_eq!(m.name(), "phasewise 2-part");
    let (body, poses, parts) = eval_view(&walk);
    assert!(m.check(&body, &parts).is_ok());
    let style = walk_style(&walk, &body, &poses);
    let query = |start: usize, l: usize| Query {
        body: &body,
        parts: &parts,
        context: &poses[start..start + 10],
        target: &poses[start + 10 + l],
        length: l,
        style: &style,
        seed: 77,
        lead: None,
    };
    let one = m.infill(&query(40, 12));
    assert_eq!(one.len(), 12);
    assert!(one.iter().all(|p| p.local.len() == body.joints() && p.root.iter().all(|v| v.is_finite())));
    // Deterministic, seed unused (zero noise), and a batch equals its single queries up to float rounding.
    assert_eq!(m.infill(&Query { seed: 1, ..query(40, 12) }), one);
    let qs = [query(40, 12), query(60, 12), query(90, 12)];
    let batch = m.infill_batch(&qs);
    for (q, b) in qs.iter().zip(&batch) {
        let single = m.infill(q);
        assert_eq!(b.len(), 12);
        let d = single
            .iter()
            .zip(b)
            .map(|(x, y)| {
                let r = x.local.iter().zip(&y.local).map(|(a, c)| a.angle_to(c)).fold(0.0, f64::max);
                r.max((x.root - y.root).norm())
            })
            .fold(0.0, f64::max);
        assert!(d < 1e-3, "batched and single infill differ by {d}");
    }
    // The foot-lock variant reads the same bundle: same length, same root path (the lock turns rotations
    // only), and its batch equals its single queries too (each character's lock is its own).
    let mut locked = method::create(&pw(2, "foot-lock"), Some(&dir)).unwrap();
    assert_eq!(locked.name(), "phasewise 2-part + foot-lock");
    let l1 = locked.infill(&query(40, 12));
    assert_eq!(l1.len(), 12);
    for (a, b) in l1.iter().zip(&one) {
        assert!((a.root - b.root).norm() < 1e-9, "the foot lock moved the root");
    }
    let lb = locked.infill_batch(&qs);
    assert!(lb[0].iter().zip(&l1).all(|(x, y)| (x.root - y.root).norm() < 1e-3));
    // Another rig is refused before scoring.
    let mut other = body.clone();
    other.parents[3] = Some(0);
    assert!(m.check(&other, &parts).unwrap_err().contains("skeleton"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `phasewise 2-part + land` (`api::landing`): the same bundle as `phasewise 2-part`, its L frames warped so that
/// the network's landing frame L + 1 is the target.
#[test]
fn the_landed_method_reads_the_same_bundle_and_pulls_frame_l_to_the_target() {
    let (walk, dir) = walk_and_tiny_bundle("landed");
    let mut plain = method::create(&pw(2, "none"), Some(&dir)).unwrap();
    let mut landed = method::create(&pw(2, "land"), Some(&dir)).unwrap();
    assert_eq!(landed.name(), "phasewise 2-part + land");
    let (body, poses, parts) = eval_view(&walk);
    let style = walk_style(&walk, &body, &poses);
    let l = 20;
    let q = walk_query(&body, &parts, &poses, &style, l);
    let a = plain.infill(&q);
    let b = landed.infill(&q);
    assert_eq!(b.len(), l);
    // The L frames before the target: the last of them is pulled toward the target, the first barely moves.
    let gap = |p: &Pose| (p.root - q.target.root).norm();
    assert!(gap(&b[l - 1]) < gap(&a[l - 1]), "landing did not bring frame L nearer the target");
    // Each hands over the frame it generated onto the keyframe: the network's own, and the landed one's is the
    // keyframe itself.
    let (own, warped) = (plain.landing().expect("the network's landing"), landed.landing().expect("landed"));
    assert!(gap(&own) > 1e-3, "a random-weight network landed exactly");
    assert!(gap(&warped) < 1e-6, "the landing warp's last frame is {} cm from the keyframe", gap(&warped));
    // Landed and locked: the same bundle; the lock turns rotations only, so the root path is the landed one.
    let mut both = method::create(&pw(2, "land+foot-lock"), Some(&dir)).unwrap();
    assert_eq!(both.name(), "phasewise 2-part + land+foot-lock");
    let c = both.infill(&q);
    assert_eq!(c.len(), l);
    assert!(c.iter().zip(&b).all(|(x, y)| (x.root - y.root).norm() < 1e-9), "the lock moved the landed root");
    let shift0 = (b[0].root - a[0].root).norm();
    let shift_end = (b[l - 1].root - a[l - 1].root).norm();
    assert!(shift0 < 0.02 * shift_end, "frame 1 moved {shift0} cm against frame L's {shift_end}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `phasewise 2-part + steer` (`api::steering`): the same bundle as `phasewise 2-part`, its root steered toward
/// the target while it generates, so the network's own frames change (not only a warp of them afterwards).
#[test]
fn the_steered_method_reads_the_same_bundle_and_steers_the_root_toward_the_target() {
    let (walk, dir) = walk_and_tiny_bundle("steered");
    let mut plain = method::create(&pw(2, "none"), Some(&dir)).unwrap();
    let mut steered = method::create(&pw(2, "steer"), Some(&dir)).unwrap();
    assert_eq!(steered.name(), "phasewise 2-part + steer");
    let (body, poses, parts) = eval_view(&walk);
    let style = walk_style(&walk, &body, &poses);
    let l = 30;
    let q = walk_query(&body, &parts, &poses, &style, l);
    let a = plain.infill(&q);
    let b = steered.infill(&q);
    assert_eq!(b.len(), l);
    let ground = |p: &Pose| (p.root.x - q.target.root.x).hypot(p.root.z - q.target.root.z);
    assert!(ground(&b[l - 1]) < ground(&a[l - 1]), "steering did not bring frame L nearer the target");
    // The first frame's correction is at most the default clamp (1 cm) on the ground plane, plus what the
    // network does differently from the corrected state it has not yet seen (nothing: frame 1 is its first).
    let first = (b[0].root.x - a[0].root.x).hypot(b[0].root.z - a[0].root.z);
    assert!(first <= 1.0 + 1e-4, "frame 1 moved {first} cm on the ground plane");
    let mut both = method::create(&pw(2, "steer+foot-lock"), Some(&dir)).unwrap();
    let c = both.infill(&q);
    assert!(c.iter().zip(&b).all(|(x, y)| (x.root - y.root).norm() < 1e-9), "the lock moved the steered root");
    // Steered then landed: the steered frames warped onto the target. Frame 1 moves by the smoothstep's share
    // w_1 of the landing frame's miss, which is at most frame L's miss plus one frame's step (under 10 cm
    // here); frame L ends nearer the target than the steered frame L.
    let mut sl = method::create(&pw(2, "steer+land"), Some(&dir)).unwrap();
    let e = sl.infill(&q);
    let miss = |p: &Pose| (p.root - q.target.root).norm();
    assert!(miss(&e[l - 1]) < miss(&b[l - 1]), "landing did not bring the steered frame L nearer the target");
    let bound = phasewise::api::landing::landing_weight(1, l + 1) * (miss(&b[l - 1]) + 10.0);
    let moved = (e[0].root - b[0].root).norm();
    assert!(
        moved > 0.0 && moved <= bound,
        "frame 1 of the steered, landed transition moved {moved} cm (bound {bound})"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `phasewise 2-part + track` (`api::steering::Tracking`): the same bundle as `phasewise 2-part`, its root pulled
/// onto interpolation's straight line while it generates: on the ground plane every frame is nearer the line
/// than the network's own, by at least the default gain's share of the network's distance at frame 1 (the
/// first correction, before the network has reacted to any), and the tracked, landed method ends nearer the
/// target than the tracked one.
#[test]
fn the_tracked_method_keeps_the_root_on_the_straight_line() {
    let (walk, dir) = walk_and_tiny_bundle("tracked");
    let mut plain = method::create(&pw(2, "none"), Some(&dir)).unwrap();
    let mut tracked = method::create(&pw(2, "track"), Some(&dir)).unwrap();
    let mut line = method::create(&MethodSpec::baseline(Kind::Interpolation), None).unwrap();
    let (body, poses, parts) = eval_view(&walk);
    let style = walk_style(&walk, &body, &poses);
    // 120 frames: the default tracking at its full gain (`Tracking::ramp_frames`; shorter transitions get less).
    let l = 120;
    let q = walk_query(&body, &parts, &poses, &style, l);
    let (a, b, straight) = (plain.infill(&q), tracked.infill(&q), line.infill(&q));
    let off = |p: &Pose, k: usize| (p.root.x - straight[k].root.x).hypot(p.root.z - straight[k].root.z);
    let d = phasewise::api::Tracking::default();
    let first = (off(&a[0], 0) * d.gain as f64).min(d.max_cm_per_frame as f64);
    assert!(off(&a[0], 0) > 1.0, "the tiny bundle was expected to leave the line at once ({})", off(&a[0], 0));
    assert!((off(&a[0], 0) - off(&b[0], 0) - first).abs() < 1e-3, "frame 1: {} -> {}", off(&a[0], 0), off(&b[0], 0));
    let mean = |x: &[Pose]| (0..l).map(|k| off(&x[k], k)).sum::<f64>() / l as f64;
    assert!(mean(&b) < 0.5 * mean(&a), "tracked {} cm from the line on average, the network {}", mean(&b), mean(&a));
    let mut tl = method::create(&pw(2, "pelvis+track+land"), Some(&dir)).unwrap();
    let c = tl.infill(&q);
    let miss = |p: &Pose| (p.root - q.target.root).norm();
    assert!(miss(&c[l - 1]) < miss(&b[l - 1]), "landing did not bring the tracked frame L nearer the target");
    let _ = std::fs::remove_dir_all(&dir);
}

/// With lead frames (`ContextPhases::Centered`) the context phases are labelled from the window centred on
/// each context frame: frames up to 30 after the last context frame change the transition, frames beyond
/// them do not, and without lead frames (online) the result is another one.
#[test]
fn the_lead_frames_feed_the_context_phases_through_the_centred_window_only() {
    let (walk, dir) = walk_and_tiny_bundle("lead");
    let mut m = method::create(&pw(2, "none"), Some(&dir)).unwrap();
    let (body, poses, parts) = eval_view(&walk);
    assert!(poses.len() >= 100, "the walk is too short for this test");
    let style = walk_style(&walk, &body, &poses);
    let l = 12;
    let online = m.infill(&walk_query(&body, &parts, &poses, &style, l));
    // Context 40..50: the centred windows read frames 10..=79.
    let with = |lead: &[Pose], last: usize, m: &mut Box<dyn Inbetweener + Send>| {
        m.infill(&Query { lead: Some((lead, last)), ..walk_query(&body, &parts, &poses, &style, l) })
    };
    let centred = with(&poses[10..80], 39, &mut m);
    assert_ne!(centred, online, "the lead frames changed nothing");
    let wider = with(&poses[0..100], 49, &mut m);
    let d = centred
        .iter()
        .zip(&wider)
        .map(|(x, y)| x.local.iter().zip(&y.local).map(|(a, c)| a.angle_to(c)).fold((x.root - y.root).norm(), f64::max))
        .fold(0.0, f64::max);
    assert!(d < 1e-9, "frames beyond the centred windows changed the transition by {d}");
    // A frame 25 after the context is inside the windows; changing it changes the phases.
    let mut moved: Vec<Pose> = poses[10..80].to_vec();
    moved[39 + 25] = poses[40].clone();
    assert_ne!(with(&moved, 39, &mut m), centred, "a frame inside the centred windows was not read");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The command line's methods (`--methods`, `--parts`, `--corrections`): phasewise crossed with every part
/// count and corrections list in order, the baselines once, the defaults 2 parts and `none`; an unknown
/// method or correction, a method twice, and --parts or --corrections without a model are refused, each
/// naming what is valid.
#[test]
fn the_command_line_names_methods_by_kind_parts_and_corrections() {
    let strs = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let labels = |v: Vec<MethodSpec>| v.iter().map(MethodSpec::label).collect::<Vec<_>>();
    let got = method::specs(
        &strs(&["interpolation", "phasewise"]),
        Some(&[1, 2]),
        Some(&strs(&["none", "land", "land+track"])),
    )
    .unwrap();
    assert_eq!(
        labels(got),
        vec![
            "interpolation",
            "phasewise 1-part",
            "phasewise 1-part + land",
            "phasewise 1-part + track+land",
            "phasewise 2-part",
            "phasewise 2-part + land",
            "phasewise 2-part + track+land",
        ]
    );
    let d = method::specs(&strs(&["zero_velocity", "phasewise"]), None, None).unwrap();
    assert_eq!(d[1], MethodSpec::phasewise(method::DEFAULT_PARTS, Corrections::none()));
    assert_eq!(d[0].correction_names(), Vec::<&str>::new());
    let err = |m: &[&str], p: Option<&[usize]>, c: Option<&[&str]>| {
        method::specs(&strs(m), p, c.map(strs).as_deref()).unwrap_err().to_string()
    };
    let e = err(&["phasewise_2part"], None, None);
    assert!(e.contains("unknown method `phasewise_2part`") && e.contains(&method::KINDS.join(", ")), "{e}");
    let e = err(&["phasewise"], None, Some(&["lnad"]));
    assert!(e.contains("--corrections") && e.contains("`lnad` is not a correction") && e.contains("foot-lock"), "{e}");
    let e = err(&["phasewise"], None, Some(&["track+land", "land+track"]));
    assert!(e.contains("`phasewise 2-part + track+land` is asked for twice"), "{e}");
    assert!(err(&["interpolation"], Some(&[2]), None).contains("--parts"));
    assert!(err(&["interpolation"], None, Some(&["land"])).contains("baselines take no corrections"));
    assert!(err(&["phasewise"], Some(&[0]), None).contains("at least 1 part"));
}
