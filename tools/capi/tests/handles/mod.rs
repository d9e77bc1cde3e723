//! Helpers the Rust-side C API tests share: the sample clips, C paths, and a handle's last error and status.

#![allow(dead_code)]

use std::ffi::{CStr, CString};
use std::path::{Path, PathBuf};

use phasewise_capi::inbetweener::{pw_inbetweener_last_error, PwInbetweener};
use phasewise_capi::PwStatus;

/// The repository's sample clips.
pub fn clips() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/clips")
}

pub fn cpath(p: &Path) -> CString {
    CString::new(p.to_str().unwrap()).unwrap()
}

pub fn last_error(ib: *const PwInbetweener) -> String {
    unsafe { CStr::from_ptr(pw_inbetweener_last_error(ib)) }.to_string_lossy().into_owned()
}

/// Asserts a call succeeded, showing the handle's message if not.
pub fn ok(ib: *mut PwInbetweener, s: PwStatus) {
    assert_eq!(s, PwStatus::Ok, "{}", last_error(ib));
}
