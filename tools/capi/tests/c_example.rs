//! `examples/infill.c`, compiled with the system C compiler against the library this build produced, run with
//! no arguments from a repository-shaped folder, and its poses checked against the Rust API's for the same
//! inputs.
//!
//! Tolerance. The C program hands the library the same f64 numbers the Rust loader reads (C's `strtod` and
//! Rust's parser both round decimal text correctly; rows become a clip exactly as the loader's motion lines
//! do, bit for bit, `src/channels.rs`), in the same batch, so the library computes bit-identical frames on
//! both sides. What differs is only the way back to numbers: the C side gets each rotation as Euler angles in
//! f64 (round trip ~1e-13 rad) and writes them with 10 decimals (<= 5e-11 degrees, ~1e-12 rad; positions
//! <= 5e-11 cm). 1e-9 rad and 1e-8 cm leave two orders of magnitude for that, while a wrong channel, frame,
//! character, edit, seed or style is off by far more (the test checks that undoing the edit alone moves the
//! poses by more than that).

mod support;

use std::path::{Path, PathBuf};

use phasewise::api::{BatchTransition, Edits, Frame, Model, Request, StyleSwap};
use phasewise::motion::rotation::angle_between;
use phasewise::motion::{bvh, Clip};

use support::*;

const LENGTH: usize = 30;
const CONTEXT_LAST: usize = 100;
const CONTEXT_ROWS: usize = 40;
const TARGET_FRAME: usize = 40;
const EDIT_CHANGE_AT: usize = 15;
const CLIPS: [&str; 4] = [
    "dataset-2_walk_normal_013.bvh",
    "dataset-2_run_normal_001.bvh",
    "dataset-2_wave-left-hand_normal_001.bvh",
    "dataset-2_wave-right-hand_normal_001.bvh",
];

/// The example compiled into its own scratch folder `name` (tests run in parallel).
fn example(name: &str) -> PathBuf {
    let exe = scratch(name).join("infill");
    compile(&[crate_dir().join("examples/infill.c")], &exe, Link::Shared);
    exe
}

fn load(clips: &Path, name: &str) -> Clip {
    bvh::load(&clips.join(name)).unwrap_or_else(|e| panic!("{e}"))
}

/// The example's two characters through the Rust API: `[character][frame]`. `online_edit` repeats the
/// example's edit change at frame 15; `arms_edit` its initial edit of character 0.
fn rust_frames(model: &Model, clips: &Path, arms_edit: bool, online_edit: bool) -> Vec<Vec<Frame>> {
    let walk = load(clips, CLIPS[0]);
    let run = load(clips, CLIPS[1]);
    let (wave_left, wave_right) = (load(clips, CLIPS[2]), load(clips, CLIPS[3]));
    // Character 0: the 40 rows up to frame 100 of the walk, the run's frames 39 and 40, the left-hand wave.
    let first = CONTEXT_LAST + 1 - CONTEXT_ROWS;
    let mut r0 = Request::new(
        walk.slice(first, CONTEXT_LAST + 1),
        CONTEXT_ROWS - 1,
        run.slice(TARGET_FRAME - 1, TARGET_FRAME + 1),
        1,
        LENGTH,
        wave_left,
    );
    if arms_edit {
        r0.edits = Edits::none().amplitude("arms", 2.0).frequency("arms", 1.0);
    }
    // Character 1: the whole clips, the walk as its style, the arms' style from the right-hand wave, seed 7.
    let mut r1 = Request::new(walk.clone(), CONTEXT_LAST, run, TARGET_FRAME, LENGTH, walk);
    r1.swaps = vec![StyleSwap { part: "arms".into(), clip: wave_right, start: 0 }];
    r1.seed = 7;
    let mut batch = BatchTransition::start(model, vec![r0, r1]).expect("the example's requests are valid");
    let mut out = vec![Vec::new(), Vec::new()];
    for f in 0.. {
        if f == EDIT_CHANGE_AT && online_edit {
            batch.set_edits(0, &Edits::none().amplitude("arms", 1.0).frequency("arms", 1.5)).unwrap();
        }
        let Some(frames) = batch.step() else { break };
        for (o, fr) in out.iter_mut().zip(frames) {
            o.push(fr);
        }
    }
    assert_eq!(out[0].len(), LENGTH);
    out
}

/// The largest rotation (rad) and translation (file units) difference between rows of `got` from `from` on
/// and `want`.
fn difference(got: &Clip, from: usize, want: &[Frame]) -> (f64, f64) {
    let nj = got.joints();
    let (mut rot, mut pos) = (0.0f64, 0.0f64);
    for (k, w) in want.iter().enumerate() {
        for j in 0..nj {
            rot = rot.max(angle_between(&got.rotation(from + k, j), &w.rotations[j]));
            pos = pos.max((got.translation(from + k, j) - w.translations[j]).norm());
        }
    }
    (rot, pos)
}

/// Rows of numbers of a BVH file's motion section.
fn motion_rows(path: &Path, channels: usize) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let motion = text.split("Frame Time:").nth(1).expect("a motion section");
    let values: Vec<f64> = motion.split_whitespace().skip(1).map(|t| t.parse().unwrap()).collect();
    values.chunks(channels).map(|r| r.to_vec()).collect()
}

/// Checks the example's output files in `out_dir` against the Rust API on the bundle in `bundle`.
fn check_against_rust(bundle: &Path, clips: &Path, out_dir: &Path) {
    let model = Model::load(bundle).unwrap_or_else(|e| panic!("{e}"));
    let want = rust_frames(&model, clips, true, true);
    let walk = load(clips, CLIPS[0]);
    let ctx = model.context_frames();
    for (c, want_c) in want.iter().enumerate() {
        let path = out_dir.join(format!("infill_{c}.bvh"));
        let got = bvh::load(&path).unwrap_or_else(|e| panic!("the example's output {}: {e}", path.display()));
        assert_eq!(got.skeleton, walk.skeleton, "character {c}: written on the walk's skeleton");
        assert_eq!(got.frames(), ctx + LENGTH, "character {c}: context + generated frames");
        // The context rows are the walk's own.
        let walk_ctx: Vec<Frame> = (CONTEXT_LAST + 1 - ctx..=CONTEXT_LAST).map(|f| Frame::of_clip(&walk, f)).collect();
        let (r, p) = difference(&got, 0, &walk_ctx);
        assert!(r < 1e-9 && p < 1e-8, "character {c}: the context rows differ from the walk's by {r} rad, {p} cm");
        let (r, p) = difference(&got, ctx, want_c);
        println!("character {c}: C vs Rust API over {LENGTH} frames: max {r:.2e} rad, {p:.2e} cm");
        assert!(r < 1e-9 && p < 1e-8, "character {c}: the C poses differ from the Rust API's by {r} rad, {p} cm");
        // The numbers continue the caller's: no rotation channel jumps by half a turn between rows.
        let rows = motion_rows(&path, walk.skeleton.channel_count());
        let rot: Vec<bool> =
            walk.skeleton.joints.iter().flat_map(|j| j.channels.iter().map(|ch| ch.is_rotation())).collect();
        for f in ctx..rows.len() {
            for (k, _) in rot.iter().enumerate().filter(|(_, r)| **r) {
                let d = (rows[f][k] - rows[f - 1][k]).abs();
                assert!(d < 180.0, "character {c} row {f} channel {k}: jumps by {d} degrees");
            }
        }
    }
    // The comparison can see the edits: without them character 0 moves by far more than the tolerance.
    let unedited = rust_frames(&model, clips, false, false);
    let got = bvh::load(&out_dir.join("infill_0.bvh")).unwrap();
    let (r, _) = difference(&got, ctx, &unedited[0]);
    assert!(r > 1e-6, "undoing character 0's arm edits changes its poses by only {r} rad");
}

#[test]
fn the_example_run_with_no_arguments_matches_the_rust_api() {
    let exe = example("c-example-build");
    // A folder shaped like the repository: a model bundle where the shipped one goes (a tiny random-weight
    // bundle for the sample clips' skeleton: this test is about the C path, not the model's quality), the
    // sample clips, and out/capi for the results.
    let root = scratch("c-example-root");
    let clips = root.join("assets/clips");
    std::fs::create_dir_all(&clips).unwrap();
    for name in CLIPS {
        std::fs::copy(repo().join("assets/clips").join(name), clips.join(name)).unwrap();
    }
    let walk = load(&clips, CLIPS[0]);
    let bundle = root.join("assets/models/phasewise-2part");
    phasewise::api::testing::tiny_bundle("bandai", &walk, 2, 11).unwrap().save(&bundle).unwrap();
    let out = root.join("out/capi");
    std::fs::create_dir_all(&out).unwrap();
    let stdout = run_ok(&exe, &[], &root);
    assert!(stdout.contains("model tiny-2part: 2 parts (arms, rest)"), "{stdout}");
    assert!(stdout.contains("character 1: 30 frames"), "{stdout}");
    check_against_rust(&bundle, &clips, &out);
    // Linked statically instead (the archive plus the C runtime's libraries), it writes the same bytes.
    let shared: Vec<Vec<u8>> = (0..2).map(|c| std::fs::read(out.join(format!("infill_{c}.bvh"))).unwrap()).collect();
    let static_exe = scratch("c-example-static-build").join("infill");
    compile(&[crate_dir().join("examples/infill.c")], &static_exe, Link::Static);
    std::fs::remove_dir_all(&out).unwrap();
    std::fs::create_dir_all(&out).unwrap();
    run_ok(&static_exe, &[], &root);
    for (c, bytes) in shared.iter().enumerate() {
        assert!(
            std::fs::read(out.join(format!("infill_{c}.bvh"))).unwrap() == *bytes,
            "character {c}: static != shared"
        );
    }
}

#[test]
fn the_example_on_the_shipped_model_matches_the_rust_api() {
    let bundle = repo().join("assets/models/phasewise-2part");
    if !bundle.join("model.toml").is_file() {
        // The trained bundle is shipped separately; the C path itself is covered above.
        println!("note: {} is not in this checkout; the shipped-model run is not possible here", bundle.display());
        return;
    }
    let exe = example("c-example-shipped-build");
    let out = repo().join("out/capi");
    std::fs::create_dir_all(&out).unwrap();
    let stdout = run_ok(&exe, &[], &repo());
    println!("{stdout}");
    check_against_rust(&bundle, &repo().join("assets/clips"), &out);
}
