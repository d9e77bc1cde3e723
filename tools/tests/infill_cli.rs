//! `phasewise infill` and `phasewise parts` end to end, on every class of user mistake, plus the runs that
//! must work. The model is a tiny random-weight bundle (`phasewise::api::testing::tiny_bundle`), written once
//! per run: these tests check the command line, not the quality of a trained model (that is
//! `tests/edit_behaviour.rs`).
//!
//! Each mistake must give exactly one line on stderr, starting `error: `, a non-zero exit code, no panic text,
//! and leave nothing behind: the output is not created (or, when it existed, is unchanged) and no temporary
//! file is left in its folder. Unwritable outputs are paths under a regular FILE or in `/proc`, because CI
//! runs as root and root writes into read-only folders.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

#[path = "support/cli.rs"]
mod cli;
use cli::{mistake, repo, run, temp_dir, text};
use phasewise::motion::{bvh, kinematics};

fn clip(name: &str) -> String {
    repo().join("assets/clips").join(name).display().to_string()
}

fn fixture(name: &str) -> String {
    repo().join("tests/fixtures/bvh/real").join(name).display().to_string()
}

/// A tiny 2-part bandai bundle (parts `arms`, `rest`), written once.
fn tiny() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = temp_dir("tiny-bundle");
        let walk = bvh::load(Path::new(&clip("dataset-2_walk_normal_013.bvh"))).unwrap();
        phasewise::api::testing::tiny_bundle("bandai", &walk, 2, 11).unwrap().save(&d).unwrap();
        d
    })
}

/// `infill` with a good request and the tiny bundle, then `extra` arguments.
fn infill(out: &Path, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = [
        "infill",
        "--from",
        &format!("{}:100", clip("dataset-2_walk_normal_013.bvh")),
        "--to",
        &format!("{}:40", clip("dataset-2_run_normal_001.bvh")),
        "--frames",
        "12",
        "--style",
        &clip("dataset-2_walk_normal_013.bvh"),
        "-o",
        &out.display().to_string(),
        "--model",
        &tiny().display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// `args` with the value after `flag` replaced.
fn with(args: &[String], flag: &str, value: &str) -> Vec<String> {
    let mut a = args.to_vec();
    let i = a.iter().position(|s| s == flag).unwrap_or_else(|| panic!("{flag} is in the arguments"));
    a[i + 1] = value.to_string();
    a
}

#[test]
fn infill_writes_context_then_generated_frames_and_a_summary() {
    let d = temp_dir("ok");
    let (out, png) = (d.join("out.bvh"), d.join("sheet.png"));
    let args = infill(&out, &["--png", &png.display().to_string(), "--part", "arms", "--amp", "2.5", "--json"]);
    let o = run(&strs(&args));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).expect("--json prints one JSON object");
    let got = bvh::load(&out).unwrap();
    assert_eq!(got.frames(), 10 + 12);
    assert_eq!(summary["frames_written"], 22);
    assert_eq!(summary["generated_frames"], 12);
    assert!(summary["target_error_cm"].as_f64().is_some_and(f64::is_finite));
    assert_eq!(summary["edits"][0]["part"], "arms");
    assert_eq!(summary["edits"][0]["amp"], 2.5);
    assert_eq!(summary["edits"][0]["freq"], 1.0);
    assert_eq!(summary["edit_mode"], "isolated");
    // --coupled reaches the request: the summary says so and the frames differ (the single chain lets the
    // rest of the body respond to the arms' phase).
    let coupled_out = d.join("coupled.bvh");
    let coupled = infill(&coupled_out, &["--part", "arms", "--amp", "2.5", "--json", "--coupled"]);
    let oc = run(&strs(&coupled));
    assert!(oc.status.success(), "{}", text(&oc.stderr));
    let sc: serde_json::Value = serde_json::from_slice(&oc.stdout).unwrap();
    assert_eq!(sc["edit_mode"], "coupled");
    assert_ne!(std::fs::read(&coupled_out).unwrap(), std::fs::read(&out).unwrap(), "--coupled changed nothing");
    assert!((got.frame_time - 1.0 / 30.0).abs() < 1e-9);
    // The first frames are the walk's frames 91..=100, as in the source file.
    let walk = bvh::load(Path::new(&clip("dataset-2_walk_normal_013.bvh"))).unwrap();
    for j in 0..got.joints() {
        assert!(got.rotation(0, j).angle_to(&walk.rotation(91, j)) < 1e-4, "joint {j}");
        assert!(got.rotation(9, j).angle_to(&walk.rotation(100, j)) < 1e-4, "joint {j}");
    }
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    // The same request again gives the same bytes (seed 0, no noise; then seed 5 twice).
    let first = std::fs::read(&out).unwrap();
    assert!(run(&strs(&args)).status.success());
    assert_eq!(std::fs::read(&out).unwrap(), first);
    let seeded = infill(&out, &["--seed", "5"]);
    assert!(run(&strs(&seeded)).status.success());
    let s5 = std::fs::read(&out).unwrap();
    assert!(run(&strs(&seeded)).status.success());
    assert_eq!(std::fs::read(&out).unwrap(), s5);
    // Text output names the file and the target error.
    let o =
        run(&strs(&infill(&out, &["--swap", &format!("arms={}", clip("dataset-2_wave-left-hand_normal_001.bvh"))])));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let t = text(&o.stdout);
    assert!(t.contains("wrote") && t.contains("cm from the target") && t.contains("arms from"), "{t}");
    std::fs::remove_dir_all(&d).ok();
}

/// `--corrections land` warps the frames onto the target (`api::landing`): the written BVH's last frame is the
/// run's keyframe, the summary says how far the network's own last frame was, and the context frames are
/// untouched; the hidden alias `--land` does the same.
#[test]
fn infill_land_ends_on_the_target_keyframe() {
    let d = temp_dir("land");
    let (plain_out, landed_out) = (d.join("plain.bvh"), d.join("landed.bvh"));
    let o = run(&strs(&infill(&plain_out, &["--json", "--corrections", "none"])));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let plain: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(plain["corrections"], serde_json::json!([]), "`none` is the network alone: {plain}");
    assert!(plain["network_target_error_cm"].is_null());
    // Without the flag: the default corrections, which land.
    let o = run(&strs(&infill(&landed_out, &["--json"])));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let default: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(default["corrections"], serde_json::json!(["track", "land"]), "the default: {default}");
    assert!(default["target_error_cm"].as_f64().unwrap() < 1e-3, "the default does not land: {default}");
    let o = run(&strs(&infill(&landed_out, &["--json", "--corrections", "land"])));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let landed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(landed["corrections"], serde_json::json!(["land"]));
    let miss = plain["target_error_cm"].as_f64().unwrap();
    // The random-weight bundle misses by far; --land reports that miss and lands.
    assert!(miss > 5.0, "the tiny bundle was expected to miss (by {miss} cm)");
    assert!((landed["network_target_error_cm"].as_f64().unwrap() - miss).abs() < 1e-9);
    assert!(landed["target_error_cm"].as_f64().unwrap() < 1e-3, "{landed}");
    let (p, l) = (bvh::load(&plain_out).unwrap(), bvh::load(&landed_out).unwrap());
    assert_eq!(p.frames(), l.frames());
    for j in 0..p.joints() {
        assert!(p.rotation(9, j).angle_to(&l.rotation(9, j)) < 1e-9, "the landing moved context frame 10");
    }
    // The text form says what happened.
    let t = text(&run(&strs(&infill(&landed_out, &["--land"]))).stdout);
    assert!(t.contains("landed:") && t.contains("network's own last frame"), "{t}");
    std::fs::remove_dir_all(&d).ok();
}

/// `--corrections track` keeps the root on the straight line to the target (`api::steering::Tracking`): the summary says
/// so, and the last frame ends nearer the target than the network's own (the tiny bundle strays by far).
#[test]
fn infill_track_pulls_the_root_onto_the_line_to_the_target() {
    let d = temp_dir("track");
    let (plain_out, tracked_out) = (d.join("plain.bvh"), d.join("tracked.bvh"));
    // 120 frames: the default tracking at its full gain (`Tracking::ramp_frames`; shorter transitions get less).
    let long = |out: &Path, extra: &[&str]| {
        let mut a = infill(out, extra);
        let at = a.iter().position(|x| x == "--frames").unwrap() + 1;
        a[at] = "120".into();
        a
    };
    let o = run(&strs(&long(&plain_out, &["--json", "--corrections", "none"])));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let plain: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(plain["corrections"], serde_json::json!([]));
    let o = run(&strs(&long(&tracked_out, &["--json", "--corrections", "track"])));
    assert!(o.status.success(), "{}", text(&o.stderr));
    let tracked: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(tracked["corrections"], serde_json::json!(["track"]));
    let (miss, near) = (plain["target_error_cm"].as_f64().unwrap(), tracked["target_error_cm"].as_f64().unwrap());
    assert!(miss > 5.0, "the tiny bundle was expected to miss (by {miss} cm)");
    assert!(near < miss, "tracked {near} cm from the target, the network alone {miss}");
    std::fs::remove_dir_all(&d).ok();
}

/// `infill` reads nothing of the context clip after its context frame: a copy of the walk whose frames after
/// frame 100 are another clip's (the root moved 3 m) gives the same output file, byte for byte, with the
/// defaults and with the online corrections on (the style is a third clip, so only the context could differ).
#[test]
fn infill_reads_nothing_after_the_context_frame() {
    let d = temp_dir("online");
    let walk = bvh::load(Path::new(&clip("dataset-2_walk_normal_013.bvh"))).unwrap();
    let other = bvh::load(Path::new(&clip("dataset-2_wave-left-hand_normal_001.bvh"))).unwrap();
    let mut changed = walk.clone();
    let j = walk.joints();
    for f in 101..walk.frames() {
        for k in 0..j {
            changed.rotations[f * j + k] = other.rotations[(f % other.frames()) * j + k];
        }
        changed.translations[f * j].x += 300.0;
    }
    let changed_path = d.join("walk-changed.bvh");
    bvh::write(&changed, &changed_path).unwrap();
    let style = clip("dataset-2_wave-right-hand_normal_001.bvh");
    for extra in [&[][..], &["--corrections", "track+foot-lock+steer"][..]] {
        let (a, b) = (d.join("a.bvh"), d.join("b.bvh"));
        let args = with(&infill(&a, extra), "--style", &style);
        let o = run(&strs(&args));
        assert!(o.status.success(), "{}", text(&o.stderr));
        let args =
            with(&with(&infill(&b, extra), "--style", &style), "--from", &format!("{}:100", changed_path.display()));
        let o = run(&strs(&args));
        assert!(o.status.success(), "{}", text(&o.stderr));
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), "infill {extra:?} read past the context");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn infill_refuses_mistakes_in_one_line_and_writes_nothing() {
    let d = temp_dir("mistakes");
    let out = d.join("out.bvh");
    let w = Some(d.as_path());
    let good = infill(&out, &[]);
    let m = |args: &[String], expect: &str| mistake(&strs(args), expect, w, Some(&out));
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let run_clip = clip("dataset-2_run_normal_001.bvh");

    // Frames out of range, malformed FILE:FRAME.
    m(&with(&good, "--from", &format!("{walk}:5")), "between 9 and 209");
    m(&with(&good, "--from", &format!("{walk}:210")), "between 9 and 209");
    m(&with(&good, "--to", &format!("{run_clip}:68")), "between 0 and 67");
    m(&with(&good, "--from", &walk), "FILE.bvh:FRAME");
    m(&with(&good, "--to", &format!("{run_clip}:-1")), "frame number");
    m(&with(&good, "--to", &format!("{run_clip}:x")), "frame number");
    // Length.
    m(&with(&good, "--frames", "0"), "at least 1 frame");
    m(&with(&good, "--frames", "abc"), "whole number");
    m(&with(&good, "--frames", "-5"), "whole number");
    m(&with(&good, "--frames", "100000"), "at most");
    // Skeletons that differ, files that are not BVH or missing, a style clip that is too short.
    // (another rig at the model's 30 fps, and the same rig at 60 fps)
    let other_rig = d.join("swim30.bvh");
    let swim = bvh::load(Path::new(&fixture("Swimming_FR_first240.bvh"))).unwrap();
    bvh::write(&kinematics::resample(&swim, 30.0), &other_rig).unwrap();
    let other_rig = other_rig.display().to_string();
    m(&with(&good, "--to", &format!("{other_rig}:10")), "does not fit");
    m(&with(&good, "--style", &other_rig), "does not fit");
    m(&with(&good, "--to", &format!("{}:10", fixture("Swimming_FR_first240.bvh"))), "resample");
    m(&with(&good, "--style", &fixture("STRUTTING-2.bvh")), "style");
    m(&with(&good, "--style", &fixture("README.md")), "HIERARCHY");
    m(&with(&good, "--from", &format!("{}:20", d.join("missing.bvh").display())), "cannot read");
    m(&with(&good, "--style", &run_clip), "120");
    m(&with(&good, "--style", "/dev/zero"), "not a regular file");
    // Parts and numbers.
    let part = |p: &str, flag: &str, v: &str| infill(&out, &["--part", p, flag, v]);
    m(&part("legs", "--amp", "2"), "unknown body part `legs`");
    m(&part("arms", "--amp", "nan"), "finite");
    m(&part("arms", "--amp", "inf"), "finite");
    m(&part("arms", "--amp", "-1"), "from 0 to");
    m(&part("arms", "--freq", "1e9"), "from 0 to");
    m(&part("arms", "--freq", "fast"), "not a number");
    m(&infill(&out, &["--amp", "2"]), "before any --part");
    m(&infill(&out, &["--part", "arms"]), "no --amp or --freq");
    m(&infill(&out, &["--part", "arms", "--amp", "2", "--amp", "3"]), "given twice");
    m(&infill(&out, &["--swap", "arms"]), "PART=FILE.bvh");
    m(&infill(&out, &["--swap", &format!("legs={walk}")]), "unknown body part");
    m(&infill(&out, &["--seed", "-1"]), "--seed");
    m(&infill(&out, &["--seed", "x"]), "--seed");
    // The model.
    m(&with(&good, "--model", &d.display().to_string()), "not a model bundle");
    m(&with(&good, "--model", &d.join("nosuch").display().to_string()), "not a model bundle");
    // Outputs: a folder, under a regular file, a missing folder, an input file, in /proc; --png the same.
    let file = d.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let w = Some(d.as_path());
    let o = |p: &Path| with(&good, "-o", &p.display().to_string());
    mistake(&strs(&o(&d)), "folder", w, None);
    mistake(&strs(&o(&file.join("x.bvh"))), "does not exist", w, None);
    mistake(&strs(&o(&d.join("no/such/x.bvh"))), "does not exist", w, None);
    mistake(&strs(&o(Path::new(&walk))), "already used", w, None);
    mistake(&strs(&o(Path::new("/proc/phasewise-infill-test.bvh"))), "cannot write", w, None);
    let png = |p: &str| infill(&out, &["--png", p]);
    m(&png(&file.join("x.png").display().to_string()), "does not exist");
    m(&png(&out.display().to_string()), "already used");
    // The BVH would be fine but the picture cannot be written: neither is left behind.
    m(&png("/proc/phasewise-infill-test.png"), "cannot write");
    // An existing output survives every mistake, and is replaced by a good run.
    std::fs::write(&out, b"keep").unwrap();
    m(&with(&good, "--frames", "0"), "at least 1");
    m(&png("/proc/phasewise-infill-test.png"), "cannot write");
    assert_eq!(std::fs::read(&out).unwrap(), b"keep");
    assert!(run(&strs(&good)).status.success());
    assert!(bvh::load(&out).is_ok());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_missing_shipped_model_is_one_line_saying_what_to_do() {
    // --model pointing at nothing is the explicit form; the default is tested by the lead's shipped bundle.
    let d = temp_dir("nomodel");
    let out = d.join("out.bvh");
    let args = with(&infill(&out, &[]), "--model", &d.join("empty").display().to_string());
    let line = mistake(&strs(&args), "phasewise bundle", Some(&d), None);
    assert!(line.contains("model.toml"), "{line}");
}

#[test]
fn parts_lists_the_names_infill_takes() {
    let o = run(&["parts", "--profile", "bandai", "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let two: Vec<&str> = v["schemes"]["2"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(two, ["arms", "rest"]);
    // The tiny bundle's parts are exactly these: an edit of each is accepted.
    let d = temp_dir("parts");
    let out = d.join("out.bvh");
    for p in two {
        let o = run(&strs(&infill(&out, &["--part", p, "--freq", "2"])));
        assert!(o.status.success(), "--part {p}: {}", text(&o.stderr));
    }
    let text_out = text(&run(&["parts"]).stdout);
    assert!(text_out.contains("left_arm") && text_out.contains("Hand_L"), "{text_out}");
    mistake(&["parts", "--profile", "nosuch"], "unknown profile", None, None);
    mistake(&["parts", "--profile", &fixture("README.md")], "not a valid profile", None, None);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn help_lists_infill_and_parts() {
    for args in [&["infill", "--help"][..], &["parts", "--help"]] {
        let o = run(args);
        assert!(o.status.success() && o.stderr.is_empty(), "{args:?}");
    }
    let h = text(&run(&["infill", "--help"]).stdout);
    for flag in [
        "--from", "--to", "--frames", "--style", "--part", "--amp", "--freq", "--swap", "--seed", "--png", "--json",
        "--model",
    ] {
        assert!(h.contains(flag), "infill --help lists {flag}");
    }
}
