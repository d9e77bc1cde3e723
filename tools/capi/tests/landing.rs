//! Landing through the C entry points: `pw_inbetweener_set_corrections` with `land` then
//! `pw_inbetweener_run`, and the older `pw_inbetweener_run_landed` (every character landed). The remaining
//! frames of two characters at once, frame-major, equal the Rust API's `BatchTransition::run` on the same
//! requests and corrections (after three frames taken with `pw_inbetweener_step`, which it leaves alone); a
//! too-small buffer is refused without advancing, `PW_STATUS_DONE` comes once nothing is left, and a wrong
//! corrections list is refused with the valid names.

use std::ffi::{c_char, CStr, CString};
use std::path::Path;
use std::ptr;

use nalgebra::UnitQuaternion;
use phasewise::api::{testing, BatchTransition, Corrections, Model, Request};
use phasewise::motion::bvh;
use phasewise_capi::channels::rows_to_clip;
use phasewise_capi::inbetweener::*;
use phasewise_capi::model::*;
use phasewise_capi::PwStatus;

mod handles;
use handles::{clips, cpath, last_error, ok};

fn angle(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

/// How the C side runs the frames left after the steps.
#[derive(Clone, Copy, Debug)]
enum Finish {
    /// `pw_inbetweener_run_landed`: both characters landed.
    RunLanded,
    /// `pw_inbetweener_set_corrections` per character, then `pw_inbetweener_run`.
    Run([&'static str; 2]),
}

#[test]
fn run_writes_the_remaining_frames_of_every_character_as_the_rust_api_does() {
    for finish in [Finish::RunLanded, Finish::Run(["land", "none"]), Finish::Run(["none", "land"])] {
        check(finish);
    }
}

fn check(finish: Finish) {
    let walk_path = clips().join("dataset-2_walk_normal_013.bvh");
    let run_path = clips().join("dataset-2_run_normal_001.bvh");
    let walk = bvh::load(&walk_path).unwrap();
    let run = bvh::load(&run_path).unwrap();
    let bundle = testing::tiny_bundle("bandai", &walk, 2, 3).unwrap();
    let dir = std::env::temp_dir().join(format!("phasewise-capi-landing-{}-{finish:?}", std::process::id()));
    bundle.save(&dir).unwrap();
    let rust_model = Model::load(&dir).unwrap();
    let mut model = ptr::null_mut();
    let mut err = [0 as c_char; 512];
    let s = unsafe { pw_model_load(cpath(&dir).as_ptr(), &mut model, err.as_mut_ptr(), err.len()) };
    assert_eq!(s, PwStatus::Ok, "{:?}", unsafe { CStr::from_ptr(err.as_ptr()) });

    // Two characters: walk to a later walk frame, and walk to a run frame; 12 frames.
    let (len, taken) = (12usize, 3usize);
    let (w, r) = (cpath(&walk_path), cpath(&run_path));
    let mut ib = ptr::null_mut();
    let s = unsafe { pw_inbetweener_new_file(model, w.as_ptr(), 2, &mut ib, ptr::null_mut(), 0) };
    assert_eq!(s, PwStatus::Ok);
    unsafe {
        ok(ib, pw_inbetweener_set_context_bvh_file(ib, 0, w.as_ptr(), 60));
        ok(ib, pw_inbetweener_set_target_bvh_file(ib, 0, w.as_ptr(), 90));
        ok(ib, pw_inbetweener_set_style_bvh_file(ib, 0, w.as_ptr(), 0));
        ok(ib, pw_inbetweener_set_context_bvh_file(ib, 1, w.as_ptr(), 60));
        ok(ib, pw_inbetweener_set_target_bvh_file(ib, 1, r.as_ptr(), 30));
        ok(ib, pw_inbetweener_set_style_bvh_file(ib, 1, w.as_ptr(), 0));
        ok(ib, pw_inbetweener_set_length(ib, len));
    }
    let lists = match finish {
        // `pw_inbetweener_run_landed` lands whatever the corrections; untouched, they are the default
        // (`Corrections::default`, which is `track+land`).
        Finish::RunLanded => ["track+land", "track+land"],
        Finish::Run(lists) => {
            for bad in ["lnad", "track+track", ""] {
                let c = CString::new(bad).unwrap();
                assert_eq!(unsafe { pw_inbetweener_set_corrections(ib, 0, c.as_ptr()) }, PwStatus::InvalidArgument);
                assert!(last_error(ib).contains("foot-lock"), "{bad:?}: {}", last_error(ib));
            }
            let none = CString::new("none").unwrap();
            assert_ne!(unsafe { pw_inbetweener_set_corrections(ib, 2, none.as_ptr()) }, PwStatus::Ok, "no character 2");
            assert_eq!(unsafe { pw_inbetweener_set_corrections(ib, 0, ptr::null()) }, PwStatus::NullArgument);
            for (c, list) in lists.iter().enumerate() {
                let l = CString::new(*list).unwrap();
                ok(ib, unsafe { pw_inbetweener_set_corrections(ib, c, l.as_ptr()) });
            }
            lists
        }
    };
    let finish_c = |ib: *mut PwInbetweener, out: &mut [f64], n: usize| match finish {
        Finish::RunLanded => unsafe { pw_inbetweener_run_landed(ib, out.as_mut_ptr(), n) },
        Finish::Run(_) => unsafe { pw_inbetweener_run(ib, out.as_mut_ptr(), n) },
    };
    ok(ib, unsafe { pw_inbetweener_start(ib) });
    let nc = unsafe { pw_inbetweener_pose_len(ib) };
    let mut stepped = vec![0.0; taken * 2 * nc];
    for f in 0..taken {
        ok(ib, unsafe { pw_inbetweener_step(ib, stepped[f * 2 * nc..].as_mut_ptr(), 2 * nc) });
    }
    let left = unsafe { pw_inbetweener_frames_left(ib) };
    assert_eq!(left, len - taken);
    // One value short: refused, nothing written, the transition where it was.
    let mut out = vec![7.0; left * 2 * nc];
    let n = out.len();
    assert_eq!(finish_c(ib, &mut out, n - 1), PwStatus::BufferTooSmall);
    assert!(last_error(ib).contains("frames left"), "{}", last_error(ib));
    assert!(out.iter().all(|&v| v == 7.0));
    assert_eq!(unsafe { pw_inbetweener_frames_left(ib) }, left);
    ok(ib, finish_c(ib, &mut out, n));
    assert_eq!(unsafe { pw_inbetweener_frames_left(ib) }, 0);
    assert_eq!(finish_c(ib, &mut out, n), PwStatus::Done);
    assert_eq!(unsafe { pw_inbetweener_step(ib, out.as_mut_ptr(), 2 * nc) }, PwStatus::Done);
    unsafe { pw_inbetweener_free(ib) };
    unsafe { pw_model_free(model) };

    // The Rust API on the same requests and corrections: three steps, then run.
    let req = |target: &phasewise::motion::Clip, tf: usize, list: &str| {
        let mut q = Request::new(walk.clone(), 60, target.clone(), tf, len, walk.clone());
        q.corrections = Corrections::parse(list).unwrap();
        q
    };
    let mut bt = BatchTransition::start(&rust_model, vec![req(&walk, 90, lists[0]), req(&run, 30, lists[1])]).unwrap();
    let first: Vec<_> = (0..taken).map(|_| bt.step().unwrap()).collect();
    let rest = bt.run();
    let (mut rot, mut pos) = (0.0f64, 0.0f64);
    for c in 0..2 {
        // Character c's rows, frame-major in both buffers.
        let rows = |buf: &[f64], frames: usize| -> Vec<f64> {
            (0..frames).flat_map(|f| buf[(f * 2 + c) * nc..(f * 2 + c + 1) * nc].to_vec()).collect()
        };
        let got_first = rows_to_clip(&walk.skeleton, &rows(&stepped, taken), walk.frame_time, "c");
        let got_rest = rows_to_clip(&walk.skeleton, &rows(&out, left), walk.frame_time, "c");
        for (got, want) in
            [(&got_first, first.iter().map(|v| v[c].clone()).collect::<Vec<_>>()), (&got_rest, rest[c].clone())]
        {
            assert_eq!(got.frames(), want.len());
            for (k, fr) in want.iter().enumerate() {
                for j in 0..got.joints() {
                    rot = rot.max(angle(&got.rotation(k, j), &fr.rotations[j]));
                    pos = pos.max((got.translation(k, j) - fr.translations[j]).norm());
                }
            }
        }
        // A landed last frame is on the target (character 0: same clip, same bones, so exactly); an unlanded
        // one is not (the tiny bundle misses by metres).
        let miss = bt.target_error_cm(c, rest[c].last().unwrap()).unwrap();
        if Corrections::parse(lists[c]).unwrap().land && c == 0 {
            // 1e-4 cm: the frame's conversion from world rotations to the file's local ones rounds (3.7e-6
            // measured).
            assert!(miss < 1e-4, "{finish:?}: character 0 landed {miss} cm from its target");
        } else if lists[c] == "none" {
            assert!(miss > 1.0, "{finish:?}: character {c} was not to land, but is {miss} cm from its target");
        }
    }
    // BVH rows carry Euler angles in degrees with the file's precision: agreement to 1e-6 is the round trip.
    assert!(rot < 1e-6 && pos < 1e-6, "{finish:?}: C and Rust differ: {rot} rad, {pos} units");
    let _ = std::fs::remove_dir_all(Path::new(&dir));
}
