//! Checked views of the raw arguments C passes: pointers that may be NULL, lengths that may be garbage, text
//! that may not be UTF-8, numbers that may be NaN. Each check returns a [`Failure`] that names the argument.

use std::ffi::{c_char, CStr};

use crate::status::Failure;

/// The longest buffer any call accepts (bytes or values). Real inputs are megabytes; a larger length is almost
/// surely an uninitialised or negative (wrapped) size, which would otherwise make `from_raw_parts` claim memory
/// that is not there.
pub(crate) const MAX_INPUT_LEN: usize = 1 << 31;

/// `len` bytes at `ptr` as a slice. A NULL `ptr` is allowed only with `len == 0`.
///
/// # Safety
/// When `ptr` is not NULL it must point to `len` readable bytes that stay unchanged during the call.
pub unsafe fn bytes<'a>(ptr: *const u8, len: usize, what: &str) -> Result<&'a [u8], Failure> {
    slice(ptr, len, what)
}

/// `len` values at `ptr` as a slice. A NULL `ptr` is allowed only with `len == 0`.
///
/// # Safety
/// When `ptr` is not NULL it must point to `len` readable, initialised values that stay unchanged during the
/// call.
pub unsafe fn slice<'a, T>(ptr: *const T, len: usize, what: &str) -> Result<&'a [T], Failure> {
    if len == 0 {
        return Ok(&[]);
    }
    check_buffer(ptr, len, what)?;
    // SAFETY: non-NULL, aligned, and the caller promises `len` readable values; the length is bounded above so
    // the byte size fits in isize.
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) })
}

/// `len` writable values at `ptr`. A NULL `ptr` is allowed only with `len == 0`.
///
/// # Safety
/// When `ptr` is not NULL it must point to `len` writable values not aliased by anything else during the call.
pub unsafe fn slice_mut<'a, T>(ptr: *mut T, len: usize, what: &str) -> Result<&'a mut [T], Failure> {
    if len == 0 {
        return Ok(&mut []);
    }
    check_buffer(ptr.cast_const(), len, what)?;
    // SAFETY: as in `slice`, for writable memory.
    Ok(unsafe { std::slice::from_raw_parts_mut(ptr, len) })
}

/// The checks of a non-empty buffer of `len` values at `ptr` that `slice` and `slice_mut` share: not NULL,
/// a plausible length (its byte size fits in isize), aligned for `T`.
fn check_buffer<T>(ptr: *const T, len: usize, what: &str) -> Result<(), Failure> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    if len > MAX_INPUT_LEN / std::mem::size_of::<T>().max(1) {
        return Err(Failure::invalid(format!(
            "{what}: a length of {len} is not a plausible size (uninitialised or negative?); pass the real length"
        )));
    }
    if ptr.align_offset(std::mem::align_of::<T>()) != 0 {
        return Err(Failure::invalid(format!("{what} is not aligned for its type; pass a properly aligned array")));
    }
    Ok(())
}

/// A NUL-terminated UTF-8 string.
///
/// # Safety
/// When `ptr` is not NULL it must point to a NUL-terminated string.
pub unsafe fn text<'a>(ptr: *const c_char, what: &str) -> Result<&'a str, Failure> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    // SAFETY: the caller promises a NUL-terminated string.
    let c = unsafe { CStr::from_ptr(ptr) };
    c.to_str().map_err(|_| Failure::invalid(format!("{what} is not UTF-8 text; pass UTF-8")))
}

/// Every value finite, or the index of the first that is not.
pub fn finite(values: &[f64], what: &str) -> Result<(), Failure> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => {
            Err(Failure::invalid(format!("{what}: value {i} is {} (not finite); pass finite numbers", values[i])))
        }
    }
}

/// Writes `value` through an out-pointer.
///
/// # Safety
/// When `ptr` is not NULL it must point to a writable `T`.
pub unsafe fn put<T>(ptr: *mut T, value: T, what: &str) -> Result<(), Failure> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    if ptr.align_offset(std::mem::align_of::<T>()) != 0 {
        return Err(Failure::invalid(format!("{what} is not aligned for its type")));
    }
    // SAFETY: non-NULL and aligned; the caller promises it is writable.
    unsafe { ptr.write(value) };
    Ok(())
}

/// Clears `*out` (when `out` is usable) so a failed call never leaves a stale handle behind.
///
/// # Safety
/// `out`, when not NULL, must be writable.
pub(crate) unsafe fn clear_out<T>(out: *mut *mut T) {
    if !out.is_null() && out.align_offset(std::mem::align_of::<*mut T>()) == 0 {
        // SAFETY: non-NULL, aligned, writable by the caller's promise.
        unsafe { out.write(std::ptr::null_mut()) };
    }
}

/// Boxes `value` and writes the box's pointer through `out` (the handle a creating call hands to C); on
/// failure the box is freed again, so nothing leaks and nothing was handed out.
///
/// # Safety
/// When `out` is not NULL it must point to a writable `*mut T`.
pub(crate) unsafe fn put_boxed<T>(out: *mut *mut T, value: T, what: &str) -> Result<(), Failure> {
    let raw = Box::into_raw(Box::new(value));
    // SAFETY: forwarded.
    if let Err(e) = unsafe { put(out, raw, what) } {
        // SAFETY: `raw` came from Box::into_raw just above and was not handed out.
        drop(unsafe { Box::from_raw(raw) });
        return Err(e);
    }
    Ok(())
}
