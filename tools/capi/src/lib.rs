//! The C ABI of phasewise: load a model bundle, in-between one or many characters, edit body
//! parts, and read poses back as rows of BVH channel values, from C, C++ or any language with a C FFI.
//!
//! The header `include/phasewise.h` is generated from this crate by cbindgen (`header/`, run by
//! `tests/header.rs`, which fails when the committed header is stale). README.md in this folder documents
//! building, linking, ownership and threads; the comments here are the reference of each function.
//!
//! Every entry point:
//! - runs inside `catch_unwind` (`status::guarded`), so no panic ever crosses into C;
//! - checks every pointer, length, string and number it is given before using it (`ffi`), and answers a bad
//!   one with a status, never undefined behaviour that can be avoided (a dangling pointer or a length longer
//!   than the real buffer cannot be detected from here);
//! - returns a [`PwStatus`] and leaves a one-line message that says what to do: in the handle it was called on
//!   (`pw_inbetweener_last_error`), or in the caller's buffer for calls that create a handle. No global or
//!   thread-local state is kept, so two models or in-betweeners in one process never interfere.

pub mod channels;
pub mod ffi;
pub mod inbetweener;
pub mod model;
pub mod status;

use std::ffi::{c_char, c_int};

pub use inbetweener::{PwInbetweener, PW_LAST_FRAME, PW_MAX_CHARACTERS};
pub use model::{PwBundleBytes, PwModel};
pub use status::PwStatus;

use status::{run_with_buffer, Failure};

/// The version of this library, e.g. `"0.1.0"` (a static string; do not free it).
#[no_mangle]
pub extern "C" fn pw_version() -> *const c_char {
    const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");
    VERSION.as_ptr().cast()
}

/// A short static description of a status code (never NULL; do not free it). Unknown codes get
/// `"unknown status code"`.
#[no_mangle]
pub extern "C" fn pw_status_describe(status: c_int) -> *const c_char {
    match PwStatus::from_code(status) {
        Some(s) => s.describe().as_ptr(),
        None => c"unknown status code".as_ptr(),
    }
}

/// The number of channel values in one pose (one BVH motion line) of the skeleton in the BVH bytes `bvh`
/// (`bvh_len` bytes, a whole BVH file: hierarchy and motion), into `*out_channels`. The same number
/// `pw_inbetweener_pose_len` gives for an in-betweener made with these bytes.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT`, `PW_STATUS_BVH`. The message goes to `err`
/// (`err_cap` bytes, NUL-terminated, cut to fit; may be NULL), and is empty on success.
///
/// # Safety
/// `bvh` must point to `bvh_len` readable bytes; `out_channels` to a writable `size_t`; `err`, when not NULL,
/// to `err_cap` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn pw_bvh_channel_count(
    bvh: *const u8, bvh_len: usize, out_channels: *mut usize, err: *mut c_char, err_cap: usize,
) -> PwStatus {
    // SAFETY: the pointers are the caller's, as documented; each is checked before use.
    unsafe {
        run_with_buffer(err, err_cap, || {
            if out_channels.is_null() {
                return Err(Failure::null("out_channels"));
            }
            let bytes = ffi::bytes(bvh, bvh_len, "bvh")?;
            let clip = phasewise::motion::bvh::parse(bytes, "bvh")?;
            ffi::put(out_channels, clip.skeleton.channel_count(), "out_channels")?;
            Ok(PwStatus::Ok)
        })
    }
}
