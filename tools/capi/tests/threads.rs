//! The documented thread-safety, through the C entry points themselves: one model shared by in-betweeners on
//! several threads at once, and two models in one process, give exactly the poses each gives alone (no global
//! state couples them), and one handle's errors never show on another.

use std::ffi::{c_char, CStr};
use std::ptr;

use phasewise_capi::inbetweener::*;
use phasewise_capi::model::*;
use phasewise_capi::PwStatus;

mod handles;
use handles::{clips, cpath, last_error, ok};

/// A tiny bundle (random weights from `seed`) for the sample clips' skeleton, saved and loaded through C.
fn load_model(name: &str, seed: u64) -> *mut PwModel {
    let walk = phasewise::motion::bvh::load(&clips().join("dataset-2_walk_normal_013.bvh")).unwrap();
    let dir = std::env::temp_dir().join(format!("phasewise-capi-threads-{}-{name}", std::process::id()));
    phasewise::api::testing::tiny_bundle("bandai", &walk, 2, seed).unwrap().save(&dir).unwrap();
    let mut m = ptr::null_mut();
    let mut err = [0 as c_char; 512];
    let s = unsafe { pw_model_load(cpath(&dir).as_ptr(), &mut m, err.as_mut_ptr(), err.len()) };
    assert_eq!(s, PwStatus::Ok, "{:?}", unsafe { CStr::from_ptr(err.as_ptr()) });
    let _ = std::fs::remove_dir_all(&dir);
    m
}

/// All generated poses of one character, walk -> run, with `seed` and an arm edit of `amplitude`.
fn transition(model: *const PwModel, seed: u64, amplitude: f64) -> Vec<f64> {
    transition_with(model, seed, amplitude, false)
}

/// [`transition`], with the feet locked or not.
fn transition_with(model: *const PwModel, seed: u64, amplitude: f64, foot_lock: bool) -> Vec<f64> {
    transition_full(model, seed, amplitude, foot_lock, true)
}

/// [`transition_with`], with isolated or coupled edits.
fn transition_full(model: *const PwModel, seed: u64, amplitude: f64, foot_lock: bool, isolated: bool) -> Vec<f64> {
    let walk = cpath(&clips().join("dataset-2_walk_normal_013.bvh"));
    let run = cpath(&clips().join("dataset-2_run_normal_001.bvh"));
    let mut ib = ptr::null_mut();
    let s = unsafe { pw_inbetweener_new_file(model, walk.as_ptr(), 1, &mut ib, ptr::null_mut(), 0) };
    assert_eq!(s, PwStatus::Ok);
    unsafe {
        ok(ib, pw_inbetweener_set_context_bvh_file(ib, 0, walk.as_ptr(), 60));
        ok(ib, pw_inbetweener_set_target_bvh_file(ib, 0, run.as_ptr(), 30));
        ok(ib, pw_inbetweener_set_style_bvh_file(ib, 0, walk.as_ptr(), 0));
        ok(ib, pw_inbetweener_set_seed(ib, 0, seed));
        ok(ib, pw_inbetweener_set_foot_lock(ib, 0, i32::from(foot_lock)));
        ok(ib, pw_inbetweener_set_edit_isolation(ib, 0, i32::from(isolated)));
        ok(ib, pw_inbetweener_set_edit(ib, 0, c"arms".as_ptr(), amplitude, 1.0));
        ok(ib, pw_inbetweener_set_length(ib, 12));
        ok(ib, pw_inbetweener_start(ib));
    }
    let nc = unsafe { pw_inbetweener_pose_len(ib) };
    let mut all = Vec::new();
    let mut row = vec![0.0; nc];
    loop {
        let s = unsafe { pw_inbetweener_step(ib, row.as_mut_ptr(), row.len()) };
        if s == PwStatus::Done {
            break;
        }
        ok(ib, s);
        all.extend_from_slice(&row);
    }
    unsafe { pw_inbetweener_free(ib) };
    assert_eq!(all.len(), 12 * nc);
    all
}

/// A raw pointer that the test moves to another thread (the model's documented contract: Send + Sync).
#[derive(Clone, Copy)]
struct Shared(*mut PwModel);
unsafe impl Send for Shared {}

#[test]
fn in_betweeners_on_several_threads_and_two_models_do_not_interfere() {
    let (a, b) = (load_model("a", 3), load_model("b", 4));
    // Alone, one after the other.
    let jobs = [(Shared(a), 0u64, 1.0f64), (Shared(a), 9, 2.0), (Shared(b), 0, 1.0), (Shared(b), 9, 0.5)];
    let alone: Vec<Vec<f64>> = jobs.iter().map(|&(m, seed, amp)| transition(m.0, seed, amp)).collect();
    // The two models differ, and so do the seeds and edits: the comparison below can tell them apart.
    assert_ne!(alone[0], alone[2]);
    assert_ne!(alone[0], alone[1]);
    // All four at once, twice over, on eight threads sharing the two models.
    let handles: Vec<_> = (0..8)
        .map(|i| {
            let (m, seed, amp) = jobs[i % 4];
            std::thread::spawn(move || {
                let m = m;
                transition(m.0, seed, amp)
            })
        })
        .collect();
    for (i, h) in handles.into_iter().enumerate() {
        let got = h.join().expect("no thread panicked");
        assert!(got == alone[i % 4], "job {} on a thread differs from the same job alone", i % 4);
    }
    unsafe {
        pw_model_free(a);
        pw_model_free(b);
    }
}

#[test]
fn errors_stay_with_their_handle() {
    let m = load_model("errors", 6);
    let walk = cpath(&clips().join("dataset-2_walk_normal_013.bvh"));
    let (mut x, mut y) = (ptr::null_mut(), ptr::null_mut());
    unsafe {
        assert_eq!(pw_inbetweener_new_file(m, walk.as_ptr(), 1, &mut x, ptr::null_mut(), 0), PwStatus::Ok);
        assert_eq!(pw_inbetweener_new_file(m, walk.as_ptr(), 1, &mut y, ptr::null_mut(), 0), PwStatus::Ok);
        assert_eq!(pw_inbetweener_set_edit(x, 0, c"tail".as_ptr(), 1.0, 1.0), PwStatus::UnknownPart);
        assert_eq!(pw_inbetweener_set_seed(y, 0, 1), PwStatus::Ok);
        assert!(last_error(x).contains("unknown body part `tail`"), "{}", last_error(x));
        assert_eq!(last_error(y), "");
        // The failed call left x usable.
        assert_eq!(pw_inbetweener_set_edit(x, 0, c"arms".as_ptr(), 1.5, 1.0), PwStatus::Ok);
        assert_eq!(last_error(x), "");
        pw_inbetweener_free(x);
        pw_inbetweener_free(y);
        pw_model_free(m);
    }
}

/// The isolation switch reaches the transition: with the same arm edit, isolated and coupled runs differ
/// (in the coupled chain the rest of the body responds to the arms' phase), and an unedited run is the same
/// either way (no second chain is started without an edit).
#[test]
fn the_edit_isolation_switch_changes_an_edited_run_and_not_an_unedited_one() {
    let m = load_model("isolation", 8);
    let (iso, coupled) = (transition_full(m, 2, 2.5, false, true), transition_full(m, 2, 2.5, false, false));
    assert_eq!(iso.len(), coupled.len());
    assert!(iso.iter().all(|v| v.is_finite()));
    assert_ne!(iso, coupled, "isolated and coupled edits gave the same frames");
    assert_eq!(transition_full(m, 2, 1.0, false, true), transition_full(m, 2, 1.0, false, false));
    let walk = cpath(&clips().join("dataset-2_walk_normal_013.bvh"));
    let mut ib = ptr::null_mut();
    assert_eq!(unsafe { pw_inbetweener_new_file(m, walk.as_ptr(), 1, &mut ib, ptr::null_mut(), 0) }, PwStatus::Ok);
    assert_ne!(unsafe { pw_inbetweener_set_edit_isolation(ib, 3, 0) }, PwStatus::Ok);
    assert!(last_error(ib).contains("character"), "{}", last_error(ib));
    unsafe {
        pw_inbetweener_free(ib);
        pw_model_free(m);
    }
}

#[test]
fn the_foot_lock_switch_keeps_the_last_frame_and_refuses_a_missing_character() {
    let m = load_model("footlock", 8);
    let (plain, locked) = (transition_with(m, 2, 1.0, false), transition_with(m, 2, 1.0, true));
    assert_eq!(plain.len(), locked.len());
    assert!(locked.iter().all(|v| v.is_finite()));
    let nc = plain.len() / 12;
    assert_eq!(plain[11 * nc..], locked[11 * nc..], "the foot lock moved the last frame");
    // Character 1 of a one-character in-betweener: an error on the handle, not a crash.
    let walk = cpath(&clips().join("dataset-2_walk_normal_013.bvh"));
    let mut ib = ptr::null_mut();
    assert_eq!(unsafe { pw_inbetweener_new_file(m, walk.as_ptr(), 1, &mut ib, ptr::null_mut(), 0) }, PwStatus::Ok);
    assert_ne!(unsafe { pw_inbetweener_set_foot_lock(ib, 1, 1) }, PwStatus::Ok);
    assert!(last_error(ib).contains("character"), "{}", last_error(ib));
    unsafe {
        pw_inbetweener_free(ib);
        pw_model_free(m);
    }
}
