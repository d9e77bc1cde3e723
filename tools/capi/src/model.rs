//! `PwModel`: a loaded, validated model bundle (PAE + BPMoE + sampler + profile), immutable after loading.
//!
//! A model is `Send + Sync`: one `PwModel*` may be used from any number of threads at once (every function
//! here only reads it), and by any number of in-betweeners. Each in-betweener holds its own reference, so
//! `pw_model_free` may come before `pw_inbetweener_free`: the weights go when the last user is gone.

use std::ffi::{c_char, CString};
use std::path::Path;
use std::sync::Arc;

use phasewise::api::{Bundle, Model};

use crate::ffi;
use crate::status::{guarded, run_with_buffer, Failure, PwStatus};

/// "PWMODEL1": the first field of every live `PwModel`, cleared when it is freed.
const MODEL_MAGIC: u64 = 0x5057_4d4f_4445_4c31;

/// A loaded model. Opaque to C: create with `pw_model_load` or `pw_model_load_memory`, free with
/// `pw_model_free`.
#[repr(C)]
pub struct PwModel {
    magic: u64,
    pub(crate) model: Arc<Model>,
    /// NUL-terminated copies of the part names and the bundle name, for `pw_model_part_name`/`pw_model_name`.
    part_names: Vec<CString>,
    name: CString,
}

// The API's promise that a model can be shared between threads; the C documentation repeats it.
const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<Model>();
    shareable::<PwModel>();
};

/// The five files of a model bundle (a folder written by `phasewise bundle`), in memory. Every pointer must
/// be valid for its length during the call; the library copies what it keeps.
#[repr(C)]
pub struct PwBundleBytes {
    /// `model.toml`: the manifest (names, sizes and digests of the other four).
    pub model_toml: *const u8,
    pub model_toml_len: usize,
    /// `profile.toml`: the skeleton profile the model was trained for.
    pub profile_toml: *const u8,
    pub profile_toml_len: usize,
    /// `pae.safetensors`: the body-part phase autoencoder.
    pub pae: *const u8,
    pub pae_len: usize,
    /// `moe.safetensors`: the BPMoE motion decoder.
    pub moe: *const u8,
    pub moe_len: usize,
    /// `sampler.safetensors`: the motion sampler.
    pub sampler: *const u8,
    pub sampler_len: usize,
}

impl PwModel {
    fn new(model: Model) -> PwModel {
        let cstr = |s: &str| CString::new(s.replace('\0', "?")).expect("NULs were replaced");
        let part_names = model.part_names().iter().map(|n| cstr(n)).collect();
        let name = cstr(&model.manifest().name);
        PwModel { magic: MODEL_MAGIC, model: Arc::new(model), part_names, name }
    }
}

/// The live model behind a pointer from C.
///
/// # Safety
/// `p`, when not NULL, must point to memory readable as a `PwModel` (a live handle, or another of this
/// library's handles, whose first field is also a magic number).
pub(crate) unsafe fn model_ref<'a>(p: *const PwModel) -> Result<&'a PwModel, Failure> {
    if p.is_null() {
        return Err(Failure::null("model"));
    }
    if p.align_offset(std::mem::align_of::<PwModel>()) != 0 {
        return Err(Failure::invalid("model is not a PwModel pointer (misaligned)"));
    }
    // SAFETY: the caller promises readable memory; every handle of this library starts with its u64 magic
    // (repr(C)), so the first 8 bytes are read as such before any reference to a `PwModel` is made.
    if unsafe { p.cast::<u64>().read() } != MODEL_MAGIC {
        return Err(Failure::invalid("model is not a live PwModel (freed already, or another kind of handle)"));
    }
    // SAFETY: the magic says this is a live PwModel.
    Ok(unsafe { &*p })
}

/// The shell of the two loaders: clears `*out_model`, runs `load` with its message in `err`, and boxes the
/// model into `*out_model`.
///
/// # Safety
/// `out_model`, when not NULL, must be writable; `err`, when not NULL, `err_cap` writable bytes; `load` as the
/// loader's own pointers require.
unsafe fn load_into(
    out_model: *mut *mut PwModel, err: *mut c_char, err_cap: usize, load: impl FnOnce() -> Result<Model, Failure>,
) -> PwStatus {
    // SAFETY: forwarded; `out_model` is checked for NULL before it is written.
    unsafe {
        ffi::clear_out(out_model);
        run_with_buffer(err, err_cap, || {
            if out_model.is_null() {
                return Err(Failure::null("out_model"));
            }
            ffi::put_boxed(out_model, PwModel::new(load()?), "out_model")?;
            Ok(PwStatus::Ok)
        })
    }
}

/// Loads and validates the model bundle in the folder `dir` (UTF-8 path) into `*out_model`.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (not UTF-8), `PW_STATUS_IO` (a file cannot be
/// read), `PW_STATUS_MODEL` (not a bundle, a damaged or mismatched file). On error `*out_model` is NULL and the
/// message is in `err` (`err_cap` bytes, NUL-terminated, cut to fit; may be NULL); on success `err` holds "".
///
/// # Safety
/// `dir` must be a NUL-terminated string; `out_model` must point to a writable `PwModel*`; `err`, when not NULL,
/// to `err_cap` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn pw_model_load(
    dir: *const c_char, out_model: *mut *mut PwModel, err: *mut c_char, err_cap: usize,
) -> PwStatus {
    // SAFETY: the caller's pointers, as documented; each is checked before use.
    unsafe {
        load_into(out_model, err, err_cap, || {
            let dir = ffi::text(dir, "dir")?;
            Ok(Model::load(Path::new(dir))?)
        })
    }
}

/// Loads and validates a model bundle from the bytes of its five files (`PwBundleBytes`) into `*out_model`:
/// for engines that pack their assets. The bytes are copied; the caller may free them after the call.
///
/// Errors and messages as `pw_model_load` (a damaged or mismatched file is `PW_STATUS_MODEL`).
///
/// # Safety
/// `bytes` must point to a `PwBundleBytes` whose pointers are valid for their lengths; `out_model` and `err`
/// as in `pw_model_load`.
#[no_mangle]
pub unsafe extern "C" fn pw_model_load_memory(
    bytes: *const PwBundleBytes, out_model: *mut *mut PwModel, err: *mut c_char, err_cap: usize,
) -> PwStatus {
    // SAFETY: the caller's pointers, as documented; each is checked before use.
    unsafe {
        load_into(out_model, err, err_cap, || {
            if bytes.is_null() {
                return Err(Failure::null("bytes"));
            }
            let b = &*bytes;
            let model_toml = ffi::bytes(b.model_toml, b.model_toml_len, "bytes->model_toml")?;
            let profile_toml = ffi::bytes(b.profile_toml, b.profile_toml_len, "bytes->profile_toml")?;
            let pae = ffi::bytes(b.pae, b.pae_len, "bytes->pae")?;
            let moe = ffi::bytes(b.moe, b.moe_len, "bytes->moe")?;
            let sampler = ffi::bytes(b.sampler, b.sampler_len, "bytes->sampler")?;
            let bundle = Bundle::from_bytes(model_toml, profile_toml, pae.to_vec(), moe.to_vec(), sampler.to_vec())?;
            Ok(Model::from_bundle(bundle)?)
        })
    }
}

/// Frees a model. NULL is ignored. In-betweeners made from it keep working (they hold their own reference);
/// the memory goes with the last of them. Freeing twice, or using `model` after this, is undefined behaviour.
///
/// # Safety
/// `model` must be NULL or a live handle from `pw_model_load*`.
#[no_mangle]
pub unsafe extern "C" fn pw_model_free(model: *mut PwModel) {
    // SAFETY: checked as a live handle first; it came from Box::into_raw in `ffi::put_boxed` (`load_into`).
    let _ = guarded(|| unsafe {
        if model_ref(model).is_ok() {
            (*model).magic = 0;
            drop(Box::from_raw(model));
        }
        Ok(())
    });
}

/// Runs a read-only query on a model; `fallback` for a NULL or invalid handle (or a caught panic).
///
/// # Safety
/// As [`model_ref`].
unsafe fn query<T>(model: *const PwModel, fallback: T, f: impl FnOnce(&PwModel) -> T) -> T {
    // SAFETY: forwarded.
    guarded(|| unsafe { model_ref(model) }.map(f)).unwrap_or(fallback)
}

/// The bundle's name, e.g. `"phasewise-2part"` (valid while the model lives; NULL for a NULL model).
///
/// # Safety
/// `model` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_model_name(model: *const PwModel) -> *const c_char {
    // SAFETY: forwarded.
    unsafe { query(model, std::ptr::null(), |m| m.name.as_ptr()) }
}

/// The number of body parts edits and style swaps can name (0 for a NULL model).
///
/// # Safety
/// `model` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_model_part_count(model: *const PwModel) -> usize {
    // SAFETY: forwarded.
    unsafe { query(model, 0, |m| m.part_names.len()) }
}

/// The name of body part `index` (0-based, in the model's order), e.g. `"arms"`; NULL when `index` is out of
/// range. Valid while the model lives; do not free it.
///
/// # Safety
/// `model` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_model_part_name(model: *const PwModel, index: usize) -> *const c_char {
    // SAFETY: forwarded.
    unsafe { query(model, std::ptr::null(), |m| m.part_names.get(index).map_or(std::ptr::null(), |n| n.as_ptr())) }
}

/// The frame rate the model runs at (frames per second; 0 for a NULL model). Context, target and style poses
/// are taken to be this far apart, and BVH clips must be at this rate.
///
/// # Safety
/// `model` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_model_fps(model: *const PwModel) -> f64 {
    // SAFETY: forwarded.
    unsafe { query(model, 0.0, |m| m.model.fps()) }
}

/// The fewest context poses a character needs (the last of them is the last context frame; 0 for a NULL
/// model). More are welcome: the phases of the context are read from up to 30 poses before it.
///
/// # Safety
/// `model` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_model_context_frames(model: *const PwModel) -> usize {
    // SAFETY: forwarded.
    unsafe { query(model, 0, |m| m.model.context_frames()) }
}

/// The number of poses of a style clip the style encoder reads from its start frame (0 for a NULL model).
///
/// # Safety
/// `model` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_model_style_frames(model: *const PwModel) -> usize {
    // SAFETY: forwarded.
    unsafe { query(model, 0, |m| m.model.style_frames()) }
}
