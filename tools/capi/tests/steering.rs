//! `pw_inbetweener_set_steering`, `pw_inbetweener_set_tracking`, `pw_inbetweener_set_pelvis_from_spine` and
//! `pw_inbetweener_set_corrections` through the C entry points (the tracking and pelvis options' frames equal
//! the Rust API's too): a steered character's frames equal the Rust API's with `Corrections::steering` on the
//! same request, 0 turns steering off again (the network's frames), the list form `track` gives what the
//! tracking switch gives, and a negative or non-finite clamp is refused with `PW_STATUS_INVALID_ARGUMENT` and
//! a message.

use std::ffi::{c_char, CStr};
use std::ptr;

use phasewise::api::{testing, Corrections, Model, Request, Steering, Tracking, Transition};
use phasewise::motion::bvh;
use phasewise_capi::channels::rows_to_clip;
use phasewise_capi::inbetweener::*;
use phasewise_capi::model::*;
use phasewise_capi::PwStatus;

mod handles;
use handles::{clips, cpath, last_error, ok};

#[test]
fn steering_and_tracking_through_c_match_the_rust_api_and_bad_clamps_are_refused() {
    let walk_path = clips().join("dataset-2_walk_normal_013.bvh");
    let walk = bvh::load(&walk_path).unwrap();
    let dir = std::env::temp_dir().join(format!("phasewise-capi-steering-{}", std::process::id()));
    testing::tiny_bundle("bandai", &walk, 2, 3).unwrap().save(&dir).unwrap();
    let rust_model = Model::load(&dir).unwrap();
    let mut model = ptr::null_mut();
    let mut err = [0 as c_char; 512];
    let s = unsafe { pw_model_load(cpath(&dir).as_ptr(), &mut model, err.as_mut_ptr(), err.len()) };
    assert_eq!(s, PwStatus::Ok, "{:?}", unsafe { CStr::from_ptr(err.as_ptr()) });
    // 120 frames: the default tracking at its full gain (`Tracking::ramp_frames`; shorter transitions get less).
    let len = 120usize;
    let w = cpath(&walk_path);
    let mut ib = ptr::null_mut();
    assert_eq!(unsafe { pw_inbetweener_new_file(model, w.as_ptr(), 1, &mut ib, ptr::null_mut(), 0) }, PwStatus::Ok);
    unsafe {
        ok(ib, pw_inbetweener_set_context_bvh_file(ib, 0, w.as_ptr(), 60));
        ok(ib, pw_inbetweener_set_target_bvh_file(ib, 0, w.as_ptr(), 180));
        ok(ib, pw_inbetweener_set_style_bvh_file(ib, 0, w.as_ptr(), 0));
        ok(ib, pw_inbetweener_set_length(ib, len));
        // From the network alone, so each single setter below adds one correction (the default,
        // `track+land`, would track every run).
        let none = std::ffi::CString::new("none").unwrap();
        ok(ib, pw_inbetweener_set_corrections(ib, 0, none.as_ptr()));
    }
    for bad in [-1.0f32, f32::NAN, f32::INFINITY] {
        assert_eq!(unsafe { pw_inbetweener_set_steering(ib, 0, bad) }, PwStatus::InvalidArgument);
        assert!(last_error(ib).contains("max_cm_per_frame"), "{}", last_error(ib));
    }
    assert_ne!(unsafe { pw_inbetweener_set_steering(ib, 1, 1.0) }, PwStatus::Ok, "character 1 does not exist");
    let nc = unsafe { pw_inbetweener_pose_len(ib) };
    let run_c = |ib: *mut PwInbetweener| -> Vec<f64> {
        ok(ib, unsafe { pw_inbetweener_start(ib) });
        let mut out = vec![0.0; len * nc];
        for f in 0..len {
            ok(ib, unsafe { pw_inbetweener_step(ib, out[f * nc..].as_mut_ptr(), nc) });
        }
        out
    };
    ok(ib, unsafe { pw_inbetweener_set_steering(ib, 0, 2.0) });
    let steered_c = run_c(ib);
    ok(ib, unsafe { pw_inbetweener_set_steering(ib, 0, 0.0) });
    let plain_c = run_c(ib);
    ok(ib, unsafe { pw_inbetweener_set_pelvis_from_spine(ib, 0, 1) });
    let pelvis_c = run_c(ib);
    ok(ib, unsafe { pw_inbetweener_set_pelvis_from_spine(ib, 0, 0) });
    ok(ib, unsafe { pw_inbetweener_set_tracking(ib, 0, 1) });
    let tracked_c = run_c(ib);
    ok(ib, unsafe { pw_inbetweener_set_tracking(ib, 0, 0) });
    let untracked_c = run_c(ib);
    let track = std::ffi::CString::new("track").unwrap();
    ok(ib, unsafe { pw_inbetweener_set_corrections(ib, 0, track.as_ptr()) });
    let listed_c = run_c(ib);
    assert_ne!(unsafe { pw_inbetweener_set_tracking(ib, 1, 1) }, PwStatus::Ok, "character 1 does not exist");
    unsafe { pw_inbetweener_free(ib) };
    unsafe { pw_model_free(model) };

    let rust_tracked = {
        let mut r = Request::new(walk.clone(), 60, walk.clone(), 180, len, walk.clone());
        r.corrections = Corrections::none();
        r.corrections.tracking = Some(Tracking::default());
        Transition::start(&rust_model, r).unwrap().run()
    };
    let rust = |steering: Option<Steering>, pelvis: bool| {
        let mut r = Request::new(walk.clone(), 60, walk.clone(), 180, len, walk.clone());
        r.corrections = Corrections::none();
        r.corrections.steering = steering;
        r.corrections.pelvis_from_spine = pelvis;
        Transition::start(&rust_model, r).unwrap().run()
    };
    let diff = |c_rows: &[f64], want: &[phasewise::api::Frame]| {
        let got = rows_to_clip(&walk.skeleton, c_rows, walk.frame_time, "c");
        assert_eq!(got.frames(), want.len());
        let mut d = 0.0f64;
        for (k, fr) in want.iter().enumerate() {
            for j in 0..got.joints() {
                d = d.max(got.rotation(k, j).angle_to(&fr.rotations[j]));
                d = d.max((got.translation(k, j) - fr.translations[j]).norm());
            }
        }
        d
    };
    let steered = rust(Some(Steering { max_cm_per_frame: 2.0, ..Steering::default() }), false);
    let plain = rust(None, false);
    let pelvis = rust(None, true);
    assert_ne!(pelvis, plain, "the pelvis option changed nothing on the tiny bundle");
    assert!(diff(&pelvis_c, &pelvis) < 1e-6, "pelvis: C and Rust differ by {}", diff(&pelvis_c, &pelvis));
    assert_ne!(steered, plain, "steering changed nothing on the tiny bundle");
    // BVH rows carry Euler angles in degrees with the file's precision: agreement to 1e-6 is the round trip.
    assert!(diff(&steered_c, &steered) < 1e-6, "steered: C and Rust differ by {}", diff(&steered_c, &steered));
    assert!(diff(&plain_c, &plain) < 1e-6, "steering 0: C and Rust differ by {}", diff(&plain_c, &plain));
    assert_ne!(rust_tracked, plain, "tracking changed nothing on the tiny bundle");
    assert!(
        diff(&tracked_c, &rust_tracked) < 1e-6,
        "tracked: C and Rust differ by {}",
        diff(&tracked_c, &rust_tracked)
    );
    assert!(diff(&listed_c, &rust_tracked) < 1e-6, "`track`: C and Rust differ by {}", diff(&listed_c, &rust_tracked));
    assert!(diff(&untracked_c, &plain) < 1e-6, "tracking 0: C and Rust differ by {}", diff(&untracked_c, &plain));
    let _ = std::fs::remove_dir_all(&dir);
}
