//! The protocol, the baselines and the scoring on a small Bandai-like folder made from the real fixtures
//! (always runs): FK of the poses, windows and style clips, part-modified clips, baseline behaviour, the
//! ground truth scoring 0, and the report.

use phasewise::api::Corrections;
use phasewise::data::window::{WindowKind, EVAL_CONTEXT};
use phasewise::data::{Dataset, Split};
use phasewise::eval::method::{self, Inbetweener, Kind, MethodError, MethodSpec, Query};
use phasewise::eval::pose::slerp;
use phasewise::eval::protocol::{self, ContextPhases, L2pNorm, StylePool, TestSet};
use phasewise::eval::report::{self, ReportMeta};
use phasewise::eval::run::{self, GROUND_TRUTH};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

mod fixture_support;

use fixture_support::write_three_styles;

/// Three styles: normal (two walks, ~124 and ~155 frames), sad (a run, ~127), happy (a walk, ~140).
fn folder() -> PathBuf {
    let d = std::env::temp_dir().join(format!("phasewise-eval-protocol-{}", std::process::id())).join("dataset-1");
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    write_three_styles(&d);
    d
}

fn data() -> &'static Dataset {
    static DS: OnceLock<Dataset> = OnceLock::new();
    DS.get_or_init(|| {
        let dir = folder();
        let (ds, from_folder) = protocol::load_data(&dir, "bandai", &|_, _| {}).unwrap_or_else(|e| panic!("{e}"));
        assert!(from_folder);
        let _ = std::fs::remove_dir_all(dir.parent().unwrap());
        ds
    })
}

fn seen(lengths: &[usize]) -> TestSet {
    let ds = data();
    let mut pool = StylePool::new(ds, Some(Split::Test));
    protocol::build_set("seen", "test", ds, Split::Test, lengths, &mut pool, 7, None)
}

fn norm() -> L2pNorm {
    L2pNorm::fit(data(), WindowKind::Manifold, Split::Test, "fixtures").expect("manifold windows")
}

#[test]
fn a_folder_is_all_test_data_and_fk_of_the_poses_reproduces_the_stored_joints() {
    let ds = data();
    assert_eq!(ds.clips.len(), 4);
    assert!(ds.clips.iter().all(|c| c.split == Split::Test));
    assert!(ds.sequences.iter().all(|s| !s.augmented()), "a folder is evaluated without augmentation");
    let mut worst: f64 = 0.0;
    for seq in 0..ds.sequences.len() {
        let body = protocol::sequence_body(ds, seq);
        let frames = ds.frames(seq);
        for t in 0..frames.frames {
            let g = body.fk(&body.pose_at(&frames, t));
            for j in 0..ds.joints() {
                worst = worst.max((g.pos[j] - frames.pos(t, j)).norm());
            }
        }
    }
    // f32 storage of ~100 cm coordinates rounds at ~1e-5 cm; FK over 7 bones accumulates a few of those.
    assert!(worst < 1e-3, "FK of the poses misses the stored positions by {worst} cm");
}

#[test]
fn windows_and_style_clips_follow_the_protocol() {
    let ds = data();
    let set = seen(&[10, 40, 120]);
    for (&l, samples) in &set.samples {
        // Windows of 10 + L + 10 frames at step 40 in each of the four clips.
        let expect: usize =
            ds.sequences.iter().map(|s| if s.frames >= 20 + l { (s.frames - 20 - l) / 40 + 1 } else { 0 }).sum();
        assert_eq!(samples.len() + set.dropped[&l], expect, "L = {l}");
        for s in samples {
            assert_eq!(s.poses.len(), EVAL_CONTEXT + l + 1);
            assert_eq!(s.style_clip.poses.len(), 120);
            assert_eq!(s.style_clip.style, s.style, "the style clip has the sample's style");
            if s.style == "normal" {
                assert_ne!(s.style_clip.clip, s.clip, "normal has two clips: the style clip comes from the other");
            }
        }
    }
    assert!(set.samples[&10].len() >= 4, "every clip has an L = 10 window");
    // Same seed, same pairing.
    let again = seen(&[10, 40, 120]);
    for (a, b) in set.samples[&10].iter().zip(&again.samples[&10]) {
        assert_eq!((&a.style_clip.clip, a.style_clip.start), (&b.style_clip.clip, b.style_clip.start));
    }
}

#[test]
fn part_modified_style_clips_take_exactly_those_joints_from_another_style() {
    let ds = data();
    let base = seen(&[10]);
    let mut pool = StylePool::new(ds, Some(Split::Test));
    let mods = protocol::modified_sets(&base, &mut pool, &ds.parts["5"], 7);
    assert_eq!(mods.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), ["mod_arms", "mod_left_arm", "mod_right_leg"]);
    let part = |name: &str| ds.parts["5"].iter().find(|p| p.name == name).unwrap().joints.clone();
    let expect_joints = [[part("left_arm"), part("right_arm")].concat(), part("left_arm"), part("right_leg")];
    for (set, joints) in mods.iter().zip(&expect_joints) {
        for (m, s) in set.samples[&10].iter().zip(&base.samples[&10]) {
            let info = m.style_clip.modified.as_ref().expect("modified");
            assert_eq!(&info.joints, joints);
            assert_ne!(info.donor_style, s.style_clip.style);
            for (pm, ps) in m.style_clip.poses.iter().zip(&s.style_clip.poses) {
                for j in 0..ds.joints() {
                    if !joints.contains(&j) {
                        assert_eq!(pm.local[j], ps.local[j], "joint {j} is not in the part and must be untouched");
                    }
                }
            }
            // The replaced joints moved (the donor is another clip's motion).
            let differs = m
                .style_clip
                .poses
                .iter()
                .zip(&s.style_clip.poses)
                .any(|(a, b)| joints.iter().any(|&j| a.local[j] != b.local[j]));
            assert!(differs);
            assert!(std::sync::Arc::ptr_eq(&m.poses, &s.poses), "the windows themselves are shared, not copied");
        }
    }
}

/// The landing metrics on hand-made landings: the keyframe itself scores 0; the keyframe moved by (3, 0, 4) cm
/// misses by 5 cm with every joint and with the root; the keyframe's root turned 90 degrees about the vertical
/// in place leaves the root on the keyframe's and moves the other joints.
#[test]
fn landing_sums_split_the_miss_into_the_root_and_the_rest() {
    let set = seen(&[10]);
    let s = &set.samples[&10][0];
    let on = run::landing_sums(s, s.target());
    assert_eq!((on.0 .1, on.1 .1), (1, 1));
    assert!(on.0 .0 < 1e-9 && on.1 .0 < 1e-9, "{on:?}");
    let mut moved = s.target().clone();
    moved.root += nalgebra::Vector3::new(3.0, 0.0, 4.0);
    let m = run::landing_sums(s, &moved);
    assert!((m.0 .0 - 5.0).abs() < 1e-9 && (m.1 .0 - 5.0).abs() < 1e-9, "{m:?}");
    let mut turned = s.target().clone();
    let r = s.body.rig.root;
    let quarter = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
    turned.local[r] = quarter * turned.local[r];
    let t = run::landing_sums(s, &turned);
    assert!(t.1 .0 < 1e-9 && t.0 .0 > 1.0, "{t:?}");
}

#[test]
fn baselines_hold_or_interpolate() {
    let set = seen(&[10]);
    let s = &set.samples[&10][0];
    let q = Query {
        body: &s.body,
        parts: &data().parts,
        context: s.context(),
        target: s.target(),
        length: 10,
        style: &s.style_clip,
        seed: 0,
        lead: None,
    };
    let zv = method::ZeroVelocity.infill(&q);
    assert_eq!(zv.len(), 10);
    assert!(zv.iter().all(|p| p == &s.context()[9]));
    let ip = method::Interpolation.infill(&q);
    assert_eq!(ip.len(), 10);
    // Frame i at a = (i + 1) / 11: the root on the straight line, rotations slerped.
    let (a, b) = (&s.context()[9], s.target());
    for (i, p) in ip.iter().enumerate() {
        let t = (i + 1) as f64 / 11.0;
        assert!((p.root - (a.root * (1.0 - t) + b.root * t)).norm() < 1e-9);
        for j in 0..p.local.len() {
            assert!(p.local[j].angle_to(&slerp(&a.local[j], &b.local[j], t)) < 1e-9);
        }
    }
    // slerp ends and midpoint: a = 0 and 1 give the ends; halfway between 0 and 90 degrees about Y is 45.
    let r0 = nalgebra::UnitQuaternion::identity();
    let r90 = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
    assert!(slerp(&r0, &r90, 0.0).angle_to(&r0) < 1e-12 && slerp(&r0, &r90, 1.0).angle_to(&r90) < 1e-12);
    assert!((slerp(&r0, &r90, 0.5).angle() - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
    // The sign of a quaternion does not change the path (shorter arc).
    let neg = nalgebra::Unit::new_unchecked(-r90.into_inner());
    assert!(slerp(&r0, &neg, 0.5).angle_to(&slerp(&r0, &r90, 0.5)) < 1e-12);
}

#[test]
fn ground_truth_scores_zero_and_interpolation_beats_holding_on_short_transitions() {
    let sets = vec![seen(&[10, 20])];
    let n = norm();
    let parts = &data().parts;
    let gt = run::evaluate(None, &sets, parts, &n, 1, &|| {});
    for r in &gt {
        assert_eq!(r.method, GROUND_TRUTH);
        assert_eq!((r.metrics.l2p, r.metrics.mpjpe_cm, r.metrics.npss), (Some(0.0), Some(0.0), Some(0.0)), "{r:?}");
        assert_eq!(r.metrics.first_frame_cm, Some(0.0), "{r:?}");
        // The angle of a rotation to itself: 0 up to acos's rounding near 1.
        assert!(r.metrics.first_root_deg.unwrap() < 1e-6, "{r:?}");
        // Only a method that generates the keyframe's frame has a landing.
        assert_eq!((r.metrics.land_cm, r.metrics.land_root_cm), (None, None), "{r:?}");
        assert!(r.metrics.windows > 0);
    }
    let mut zv = method::create(&MethodSpec::baseline(Kind::ZeroVelocity), None).unwrap();
    let mut ip = method::create(&MethodSpec::baseline(Kind::Interpolation), None).unwrap();
    let zv = run::evaluate(Some(zv.as_mut()), &sets, parts, &n, 1, &|| {});
    let ip = run::evaluate(Some(ip.as_mut()), &sets, parts, &n, 1, &|| {});
    for (z, i) in zv.iter().zip(&ip) {
        let (zl, il) = (z.metrics.l2p.unwrap(), i.metrics.l2p.unwrap());
        assert!(zl > 0.0 && il > 0.0);
        assert!(il < zl, "L = {}: interpolation L2P {il} should beat zero-velocity {zl} on walking data", z.length);
        assert!(i.metrics.mpjpe_cm.unwrap() < z.metrics.mpjpe_cm.unwrap());
        // A held pose never moves its feet: no skating at all.
        assert_eq!(z.metrics.skating.unwrap_or(0.0), 0.0);
        // Holding the last context frame is one frame's motion off at the first generated frame; interpolation's
        // first step is a 1 / (L + 1) share of the way to the target, nearer the ground truth on walks.
        let (zf, ifr) = (z.metrics.first_frame_cm.unwrap(), i.metrics.first_frame_cm.unwrap());
        assert!(zf > 0.0 && ifr > 0.0 && ifr < zf, "L = {}: first frame {ifr} cm vs held {zf} cm", z.length);
    }
    // The report puts them in one table with the GT row showing only skating.
    let meta = ReportMeta {
        title: "t".into(),
        sets: vec![("seen".into(), "test".into(), vec![(10, 4, 0), (20, 4, 0)])],
        ..ReportMeta::default()
    };
    let rows: Vec<_> = gt.iter().chain(&zv).chain(&ip).cloned().collect();
    let names = vec![GROUND_TRUTH.to_string(), "zero_velocity".into(), "interpolation".into()];
    let md = report::markdown(&meta, &rows, &names, &[10, 20]);
    assert!(
        md.contains(
            "| Method | NPSS 10 | NPSS 20 | L2P 10 | L2P 20 | MPJPE-cm 10 | MPJPE-cm 20 | skating 10 | skating 20 |"
        ),
        "{md}"
    );
    assert!(md.contains(&format!("**{:.3}**", ip[0].metrics.l2p.unwrap())), "the best L2P is bold");
    assert!(md.lines().any(|l| l.starts_with("| GT | – | – | – | – | – | – |")), "{md}");
    // The ratio section: zero-velocity against interpolation, every length in one cell, skating against the
    // ground truth's (zero-velocity's is 0); no row for the baseline or the ground truth themselves.
    let ratio = |f: fn(&run::Row) -> Option<f64>| {
        zv.iter().zip(&ip).map(|(z, i)| format!("{:.2}", f(z).unwrap() / f(i).unwrap())).collect::<Vec<_>>().join(" / ")
    };
    let want = format!(
        "| seen | zero_velocity | {} | {} | {} | {} | 0.00 / 0.00 | – / – | – / – |",
        ratio(|r| r.metrics.l2p),
        ratio(|r| r.metrics.mpjpe_cm),
        ratio(|r| r.metrics.npss),
        ratio(|r| r.metrics.root_cm)
    );
    assert!(md.lines().any(|l| l.starts_with(&want)), "want {want} in:\n{md}");
    assert!(!md.lines().any(|l| l.starts_with("| seen | interpolation |")), "{md}");
    // One PNG per set: a real PNG file (magic bytes) of a 2 x 2 figure.
    let png = std::env::temp_dir().join(format!("phasewise-eval-plot-{}.png", std::process::id()));
    report::plot_set(&rows, &names, "seen", &png).unwrap_or_else(|e| panic!("{e}"));
    let bytes = std::fs::read(&png).unwrap();
    let _ = std::fs::remove_file(&png);
    assert!(bytes.len() > 1000 && bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{} bytes", bytes.len());
    let json = report::json_lines(&rows);
    let first: serde_json::Value = serde_json::from_str(json.lines().next().unwrap()).unwrap();
    for key in [
        "method",
        "parts",
        "corrections",
        "context_phases",
        "length",
        "set",
        "windows",
        "l2p",
        "mpjpe_cm",
        "npss",
        "skating",
        "first_frame_cm",
        "first_root_deg",
        "land_cm",
        "land_root_cm",
    ] {
        assert!(first.get(key).is_some(), "JSON has `{key}`: {first}");
    }
    // Each row says which context phases its set gave the methods (the default: a user's, online).
    assert_eq!(first["context_phases"], "online", "{first}");
}

#[test]
fn unknown_and_unbuilt_methods_are_refused_with_the_list() {
    // A --model folder without bundles: only the baselines are available (without --model the shipped
    // bundles would count).
    let no_models = Some(Path::new("/nonexistent/models"));
    match method::specs(&["nope".to_string()], None, None) {
        Err(e @ MethodError::Unknown { .. }) => {
            assert!(e.to_string().contains("the methods are zero_velocity, interpolation, phasewise"), "{e}")
        }
        _ => panic!("`nope` must be unknown"),
    }
    match method::create(&MethodSpec::phasewise(2, Corrections::none()), no_models) {
        Err(e @ MethodError::NotAvailable { .. }) => {
            assert!(
                e.to_string().contains("phasewise-2part")
                    && e.to_string().contains("available: zero_velocity, interpolation"),
                "{e}"
            )
        }
        _ => panic!("phasewise 2-part has no bundle there"),
    }
    assert!(protocol::load_data(Path::new("/nonexistent/eval-data"), "bandai", &|_, _| {}).is_err());
}

/// Each sample keeps the sequence's frames from 30 before its first context frame to 30 after its last
/// (clipped to the sequence) for the centred context phases, and only `Centered` hands them to a method.
#[test]
fn samples_keep_the_frames_around_their_context_for_the_centred_phases() {
    let ds = data();
    let set = seen(&[10, 40]);
    assert_eq!(set.context_phases, ContextPhases::Online, "a user's phases, from the context alone, are the default");
    let mut clipped = 0;
    for s in set.samples.values().flatten() {
        let body = protocol::sequence_body(ds, s.seq);
        let frames = ds.frames(s.seq);
        let first = s.start;
        let lo = first.saturating_sub(protocol::LEAD_FRAMES);
        let hi = (first + EVAL_CONTEXT + protocol::LEAD_FRAMES).min(frames.frames);
        clipped += usize::from(lo == 0 || hi == frames.frames);
        assert_eq!(s.lead.len(), hi - lo);
        assert_eq!(s.lead_last, first + EVAL_CONTEXT - 1 - lo);
        for (k, p) in s.lead.iter().enumerate() {
            assert_eq!(p, &body.pose_at(&frames, lo + k), "lead frame {k} is not sequence frame {}", lo + k);
        }
        // The context ends at lead_last.
        assert_eq!(&s.lead[s.lead_last + 1 - EVAL_CONTEXT..=s.lead_last], s.context());
        let (lead, last) = s.lead_for(ContextPhases::Centered).expect("centered hands the lead over");
        assert_eq!((lead.len(), last), (s.lead.len(), s.lead_last));
        assert!(s.lead_for(ContextPhases::Online).is_none(), "online must not see anything after the context");
    }
    assert!(clipped > 0, "no window starts near a sequence's start: the clipping went untested");
}
