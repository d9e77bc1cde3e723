//! Status codes, error messages, and the guard every entry point runs its body in.
//!
//! Every `extern "C"` function of this crate is a thin shell around a Rust closure that returns
//! `Result<T, Failure>`. The shell ([`guarded`]) runs the closure inside `catch_unwind`, so a panic (always a
//! bug: user input never panics the library) becomes [`PwStatus::Panic`] with the panic's message instead of
//! unwinding into C, which would be undefined behaviour. A [`Failure`] carries the status and a one-line
//! message that says what to do; the shell stores the message where the caller can read it: in the handle the
//! call was made on (`pw_inbetweener_last_error`), or in the caller's buffer for calls that create a handle.
//! There is no global or thread-local error slot, so two models or in-betweeners never see each other's errors.

use std::any::Any;
use std::ffi::{c_char, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

use phasewise::api::ApiError;
use phasewise::motion::BvhError;

/// What a call did. `PW_STATUS_OK` (0) and `PW_STATUS_DONE` (1) are successes; every error is negative.
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PwStatus {
    /// The call did what it says.
    Ok = 0,
    /// `pw_inbetweener_step`: the transition has already produced all its frames; nothing was written.
    Done = 1,
    /// A required pointer argument was NULL.
    NullArgument = -1,
    /// An argument is out of range: a non-finite number, a negative or absurd length, a character index past
    /// the in-betweener's count, text that is not UTF-8, a buffer whose length does not match.
    InvalidArgument = -2,
    /// A file or folder could not be read.
    Io = -3,
    /// The model bundle is malformed, corrupt, incomplete or built from parts that do not fit together.
    Model = -4,
    /// BVH bytes or a BVH file are malformed.
    Bvh = -5,
    /// A skeleton or clip does not fit the model, or two clips of one character have different skeletons.
    Skeleton = -6,
    /// A body-part name the model does not have (`pw_model_part_name` lists them).
    UnknownPart = -7,
    /// The caller's output buffer is shorter than the result; nothing was written.
    BufferTooSmall = -8,
    /// The call is out of order: `step` before `start`, or `start` before every character has a context, a
    /// target and a style and the in-betweener a length.
    State = -9,
    /// A bug inside phasewise (a panic was caught). The handle is unusable from now on: free it. Please report
    /// the message.
    Panic = -10,
}

impl PwStatus {
    /// The status of a raw code, if it is one.
    pub fn from_code(code: i32) -> Option<PwStatus> {
        use PwStatus::*;
        [Ok, Done, NullArgument, InvalidArgument, Io, Model, Bvh, Skeleton, UnknownPart, BufferTooSmall, State, Panic]
            .into_iter()
            .find(|s| *s as i32 == code)
    }

    /// A short, static, NUL-terminated description.
    pub fn describe(self) -> &'static CStr {
        match self {
            PwStatus::Ok => c"ok",
            PwStatus::Done => c"done: the transition has produced all its frames",
            PwStatus::NullArgument => c"a required pointer argument is NULL",
            PwStatus::InvalidArgument => c"an argument is out of range or malformed",
            PwStatus::Io => c"a file or folder could not be read",
            PwStatus::Model => c"the model bundle is malformed, corrupt or inconsistent",
            PwStatus::Bvh => c"the BVH data is malformed",
            PwStatus::Skeleton => c"a skeleton does not fit the model or the other clips",
            PwStatus::UnknownPart => c"the model has no body part of that name",
            PwStatus::BufferTooSmall => c"the output buffer is too small; nothing was written",
            PwStatus::State => c"the call is out of order for this in-betweener",
            PwStatus::Panic => c"internal error (a bug in phasewise); free the handle and report the message",
        }
    }
}

/// An error on its way to C: a status and a one-line message.
#[derive(Debug)]
pub struct Failure {
    pub status: PwStatus,
    pub message: String,
}

impl Failure {
    pub fn new(status: PwStatus, message: impl Into<String>) -> Failure {
        Failure { status, message: message.into() }
    }

    pub fn null(what: &str) -> Failure {
        Failure::new(PwStatus::NullArgument, format!("{what} is NULL; pass a valid pointer"))
    }

    pub fn invalid(message: impl Into<String>) -> Failure {
        Failure::new(PwStatus::InvalidArgument, message)
    }

    pub fn state(message: impl Into<String>) -> Failure {
        Failure::new(PwStatus::State, message)
    }
}

impl From<ApiError> for Failure {
    fn from(e: ApiError) -> Failure {
        let status = match e.root() {
            // A folder that is not there (or holds no bundle) is a path problem, like an unreadable file.
            ApiError::Read { .. } | ApiError::Write { .. } | ApiError::NotABundle { .. } => PwStatus::Io,
            ApiError::Manifest { .. }
            | ApiError::Version { .. }
            | ApiError::Digest { .. }
            | ApiError::Checkpoint { .. }
            | ApiError::Component { .. }
            | ApiError::Mismatch { .. }
            | ApiError::Unsupported { .. } => PwStatus::Model,
            ApiError::Skeleton { .. } | ApiError::SkeletonsDiffer { .. } => PwStatus::Skeleton,
            ApiError::UnknownPart { .. } => PwStatus::UnknownPart,
            _ => PwStatus::InvalidArgument,
        };
        Failure::new(status, one_line(&e.to_string()))
    }
}

impl From<BvhError> for Failure {
    fn from(e: BvhError) -> Failure {
        let status = match e {
            BvhError::Read { .. } | BvhError::Write { .. } => PwStatus::Io,
            BvhError::TooLarge { .. } | BvhError::Invalid { .. } => PwStatus::Bvh,
        };
        Failure::new(status, one_line(&e.to_string()))
    }
}

/// Messages are one line: a C caller logs them as they are.
pub fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The message of a caught panic's payload.
pub fn panic_message(payload: &(dyn Any + Send)) -> String {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into());
    format!(
        "internal error in phasewise (a bug, not your input): {}; free this handle and report the message",
        one_line(&what)
    )
}

/// Runs `f` so that nothing unwinds out of it: a panic becomes a [`Failure`] with [`PwStatus::Panic`].
pub fn guarded<T>(f: impl FnOnce() -> Result<T, Failure>) -> Result<T, Failure> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => Err(Failure::new(PwStatus::Panic, panic_message(&*payload))),
    }
}

/// Copies `message` into the caller's buffer `buf` of `cap` bytes as NUL-terminated UTF-8, cut at a character
/// boundary when it does not fit. Does nothing when `buf` is NULL or `cap` is 0.
///
/// # Safety
/// `buf`, when not NULL, must point to `cap` writable bytes.
pub unsafe fn write_message(buf: *mut c_char, cap: usize, message: &str) {
    if buf.is_null() || cap == 0 {
        return;
    }
    let mut n = message.len().min(cap - 1);
    while !message.is_char_boundary(n) {
        n -= 1;
    }
    // SAFETY: the caller promises `cap` writable bytes at `buf`; we write n + 1 <= cap of them.
    unsafe {
        std::ptr::copy_nonoverlapping(message.as_ptr(), buf.cast::<u8>(), n);
        *buf.add(n) = 0;
    }
}

/// Runs a call that has no handle to keep its error in (loading a model, creating an in-betweener, the
/// helpers): the message goes to the caller's buffer (`err`, `err_cap`; may be NULL / 0), and is the empty
/// string on success.
///
/// # Safety
/// `err`, when not NULL, must point to `err_cap` writable bytes.
pub unsafe fn run_with_buffer(
    err: *mut c_char, err_cap: usize, f: impl FnOnce() -> Result<PwStatus, Failure>,
) -> PwStatus {
    match guarded(f) {
        Ok(status) => {
            // SAFETY: forwarded from the caller.
            unsafe { write_message(err, err_cap, "") };
            status
        }
        Err(fail) => {
            // SAFETY: forwarded from the caller.
            unsafe { write_message(err, err_cap, &fail.message) };
            fail.status
        }
    }
}
