//! `PwInbetweener`: one or many characters of one skeleton, each with its context, target, style, seed,
//! style swaps and per-part edits, generated together one frame per `pw_inbetweener_step`.
//!
//! Life cycle: `pw_inbetweener_new` (the skeleton and the number of characters) -> setters (any order) ->
//! `pw_inbetweener_start` (reads every setting, validates each character, runs the sampler's per-transition
//! work) -> `pw_inbetweener_step` until it returns `PW_STATUS_DONE` -> `pw_inbetweener_free`. Setters may be
//! called again at any time; they take effect at the next `pw_inbetweener_start` (which replaces a running
//! transition), except edits (`pw_inbetweener_set_edit` / `pw_inbetweener_clear_edits`), which also apply to
//! a running transition from its next step on.
//!
//! An in-betweener is not thread-safe: call it from one thread at a time (it may move between threads).
//! Different in-betweeners, even of one model, may run on different threads at once.

use std::ffi::{c_char, CString};
use std::path::Path;
use std::sync::Arc;

use phasewise::api::{
    bridge, BatchTransition, Corrections, Edits, Model, Request, Steering, StyleSwap, Tracking, MAX_LENGTH,
};
use phasewise::motion::{bvh, Clip, Skeleton};

use crate::channels::{rows_to_clip, RowWriter};
use crate::ffi;
use crate::model::{model_ref, PwModel};
use crate::status::{guarded, run_with_buffer, Failure, PwStatus};

/// "PWINBTW1": the first field of every live `PwInbetweener`, cleared when it is freed.
const IB_MAGIC: u64 = 0x5057_494e_4254_5731;

/// Most characters one in-betweener takes (a larger count is almost surely a garbage argument; engines with
/// more characters use several in-betweeners).
pub const PW_MAX_CHARACTERS: usize = 1 << 16;

/// A frame argument meaning "the clip's last frame" (`SIZE_MAX`).
pub const PW_LAST_FRAME: usize = usize::MAX;

/// An in-betweener. Opaque to C: create with `pw_inbetweener_new*`, free with `pw_inbetweener_free`.
#[repr(C)]
pub struct PwInbetweener {
    magic: u64,
    /// The message of the last call on this handle ("" after a success).
    last_error: CString,
    state: Inbetweener,
}

/// One character's settings, read by `start`.
#[derive(Default)]
struct Setup {
    /// The context clip, its last context frame, and a row writer that continues after that frame.
    context: Option<(Clip, usize, RowWriter)>,
    target: Option<(Clip, usize)>,
    style: Option<(Clip, usize)>,
    swaps: Vec<StyleSwap>,
    edits: Edits,
    seed: u64,
    /// `Corrections::default()` until set (`pw_inbetweener_set_corrections` or one of the single setters).
    corrections: Corrections,
}

/// A started transition. It borrows the model in `Inbetweener::model` (see there).
struct Running {
    batch: BatchTransition<'static>,
    writers: Vec<RowWriter>,
}

struct Inbetweener {
    // Declared before `model`, so it is dropped first: `running.batch` borrows `*model`, which lives on the
    // heap behind the Arc (its address never changes) and is never replaced while this struct exists.
    running: Option<Running>,
    model: Arc<Model>,
    skeleton: Skeleton,
    channels: usize,
    chars: Vec<Setup>,
    length: Option<usize>,
    /// Set when a call panicked: the state may be half-updated, so every later call is refused.
    poisoned: Option<String>,
}

// An in-betweener may move to another thread between calls (the documented contract).
const _: () = {
    const fn movable<T: Send>() {}
    movable::<Inbetweener>();
};

impl Inbetweener {
    fn setup(&mut self, character: usize) -> Result<&mut Setup, Failure> {
        let n = self.chars.len();
        self.chars.get_mut(character).ok_or_else(|| {
            Failure::invalid(format!(
                "character {character} does not exist: this in-betweener has {n} (0 to {})",
                n - 1
            ))
        })
    }

    /// Checks rows of poses from C and makes them a clip of the in-betweener's skeleton at the model's rate.
    fn rows(&self, character: usize, what: &str, poses: &[f64], frames: usize) -> Result<Clip, Failure> {
        let nc = self.channels;
        for (i, v) in poses.iter().enumerate() {
            if !v.is_finite() {
                return Err(Failure::invalid(format!(
                    "character {character}: {what}: frame {}, channel {} ({}) is {v}; pass finite numbers",
                    i / nc,
                    i % nc,
                    self.channel_name(i % nc)
                )));
            }
        }
        debug_assert_eq!(poses.len(), frames * nc);
        Ok(rows_to_clip(&self.skeleton, poses, 1.0 / self.model.fps(), what))
    }

    /// "Hips Yrotation" for channel `k` of a pose.
    fn channel_name(&self, k: usize) -> String {
        let mut at = 0;
        for j in &self.skeleton.joints {
            if k < at + j.channels.len() {
                return format!("{} {}", j.name, j.channels[k - at].name());
            }
            at += j.channels.len();
        }
        "?".into()
    }

    /// A BVH clip of this in-betweener's skeleton, or the first difference.
    fn same_skeleton(&self, character: usize, what: &str, clip: Clip) -> Result<Clip, Failure> {
        let (a, b) = (&self.skeleton.joints, &clip.skeleton.joints);
        if a == b {
            return Ok(clip);
        }
        let detail = match a.iter().zip(b).find(|(x, y)| x != y) {
            Some((x, y)) => format!("joint `{}` of the in-betweener's skeleton is `{}` there", x.name, y.name),
            None => format!("it has {} joints, the in-betweener's skeleton {}", b.len(), a.len()),
        };
        Err(Failure::new(
            PwStatus::Skeleton,
            format!(
                "character {character}: the {what} BVH is not of the in-betweener's skeleton ({detail}); pass clips of \
                 the skeleton the in-betweener was made with"
            ),
        ))
    }

    fn frame_index(character: usize, what: &str, frame: usize, clip: &Clip) -> Result<usize, Failure> {
        let n = clip.frames();
        let f = if frame == PW_LAST_FRAME { n - 1 } else { frame };
        if f >= n {
            return Err(Failure::invalid(format!(
                "character {character}: {what} frame {frame} is past the clip's end: it has {n} frames (0 to {}); \
                 pass PW_LAST_FRAME for the last",
                n - 1
            )));
        }
        Ok(f)
    }

    fn part_known(&self, character: usize, part: &str) -> Result<(), Failure> {
        let names = self.model.part_names();
        if names.iter().any(|n| n == part) {
            return Ok(());
        }
        Err(Failure::new(
            PwStatus::UnknownPart,
            format!("character {character}: unknown body part `{part}`; the model's parts are {}", names.join(", ")),
        ))
    }

    fn set_context(
        &mut self, character: usize, clip: Clip, last: usize, writer: RowWriter,
    ) -> Result<PwStatus, Failure> {
        let need = self.model.context_frames();
        if last + 1 < need {
            return Err(Failure::invalid(format!(
                "character {character}: the context needs at least {need} poses up to its last frame, got {}; pass \
                 more context",
                last + 1
            )));
        }
        self.setup(character)?.context = Some((clip, last, writer));
        Ok(PwStatus::Ok)
    }

    fn set_context_rows(&mut self, character: usize, poses: &[f64], frames: usize) -> Result<PwStatus, Failure> {
        self.setup(character)?;
        if frames == 0 {
            return Err(Failure::invalid(format!("character {character}: no context poses (frames is 0)")));
        }
        let clip = self.rows(character, "context poses", poses, frames)?;
        let mut writer = RowWriter::new(&self.skeleton);
        let nc = self.channels;
        writer.seed(&self.skeleton, &poses[(frames - 1) * nc..]);
        self.set_context(character, clip, frames - 1, writer)
    }

    fn set_context_clip(&mut self, character: usize, clip: Clip, last_frame: usize) -> Result<PwStatus, Failure> {
        self.setup(character)?;
        let clip = self.same_skeleton(character, "context", clip)?;
        let last = Self::frame_index(character, "the last context", last_frame, &clip)?;
        // Continue the numbers the BVH writer would write for the context (each curve kept continuous).
        let mut writer = RowWriter::new(&self.skeleton);
        let (nj, mut row) = (self.skeleton.len(), vec![0.0; self.channels]);
        for f in 0..=last {
            let r = f * nj..(f + 1) * nj;
            writer.write(&self.skeleton, &clip.rotations[r.clone()], &clip.translations[r], &mut row);
        }
        self.set_context(character, clip, last, writer)
    }

    fn set_target(&mut self, character: usize, clip: Clip, frame: usize) -> Result<PwStatus, Failure> {
        self.setup(character)?.target = Some((clip, frame));
        Ok(PwStatus::Ok)
    }

    /// The target from frame `frame` (`PW_LAST_FRAME`: the last) of the BVH clip `read` gives (bytes or a
    /// file), read once the character is known to exist.
    fn set_target_bvh(
        &mut self, character: usize, read: impl FnOnce() -> Result<Clip, Failure>, frame: usize,
    ) -> Result<PwStatus, Failure> {
        self.setup(character)?;
        let clip = self.same_skeleton(character, "target", read()?)?;
        let f = Self::frame_index(character, "the target", frame, &clip)?;
        self.set_target(character, clip, f)
    }

    fn set_style(&mut self, character: usize, clip: Clip, start: usize) -> Result<PwStatus, Failure> {
        let need = self.model.style_frames();
        let n = clip.frames();
        if start >= n || n - start < need {
            return Err(Failure::invalid(format!(
                "character {character}: the style encoder reads {need} poses from the start frame, but the style clip \
                 has {} from frame {start}; pass a longer clip or an earlier start",
                n.saturating_sub(start)
            )));
        }
        self.setup(character)?.style = Some((clip, start));
        Ok(PwStatus::Ok)
    }

    /// The style from the BVH clip `read` gives (bytes or a file), read once the character is known to exist.
    fn set_style_bvh(
        &mut self, character: usize, read: impl FnOnce() -> Result<Clip, Failure>, start: usize,
    ) -> Result<PwStatus, Failure> {
        self.setup(character)?;
        let clip = self.same_skeleton(character, "style", read()?)?;
        self.set_style(character, clip, start)
    }

    /// A style swap of `part` from the BVH clip `read` gives (bytes or a file), read once the part is known.
    fn set_swap(
        &mut self, character: usize, part: &str, read: impl FnOnce() -> Result<Clip, Failure>, start: usize,
    ) -> Result<PwStatus, Failure> {
        self.part_known(character, part)?;
        let clip = self.same_skeleton(character, "style swap", read()?)?;
        let setup = self.setup(character)?;
        setup.swaps.retain(|s| s.part != part);
        setup.swaps.push(StyleSwap { part: part.to_string(), clip, start });
        Ok(PwStatus::Ok)
    }

    fn set_edit(&mut self, character: usize, part: &str, amplitude: f64, frequency: f64) -> Result<PwStatus, Failure> {
        self.setup(character)?;
        self.part_known(character, part)?;
        for (what, v) in [("amplitude", amplitude), ("frequency", frequency)] {
            if !(v.is_finite() && (0.0..=f64::from(phasewise::api::MAX_EDIT_SCALE)).contains(&v)) {
                return Err(Failure::invalid(format!(
                    "character {character}: the {what} scale of part `{part}` is {v}; pass a finite number from 0 \
                     to {} (1 leaves the part unchanged)",
                    phasewise::api::MAX_EDIT_SCALE
                )));
            }
        }
        let setup = self.setup(character)?;
        let edits =
            std::mem::take(&mut setup.edits).amplitude(part, amplitude as f32).frequency(part, frequency as f32);
        setup.edits = edits;
        self.apply_edits(character)
    }

    fn clear_edits(&mut self, character: usize) -> Result<PwStatus, Failure> {
        let setup = self.setup(character)?;
        setup.edits = Edits::none().isolated(setup.edits.isolate);
        self.apply_edits(character)
    }

    /// Hands a character's edits to the running transition, if there is one.
    fn apply_edits(&mut self, character: usize) -> Result<PwStatus, Failure> {
        if let Some(r) = &mut self.running {
            r.batch.set_edits(character, &self.chars[character].edits)?;
        }
        Ok(PwStatus::Ok)
    }

    fn start(&mut self) -> Result<PwStatus, Failure> {
        self.running = None;
        let Some(length) = self.length else {
            return Err(Failure::state("no transition length: call pw_inbetweener_set_length first"));
        };
        let mut requests = Vec::with_capacity(self.chars.len());
        let mut writers = Vec::with_capacity(self.chars.len());
        for (i, s) in self.chars.iter().enumerate() {
            let missing =
                |what: &str, call: &str| Failure::state(format!("character {i} has no {what}: call {call} first"));
            let (ctx, last, writer) =
                s.context.as_ref().ok_or_else(|| missing("context", "pw_inbetweener_set_context*"))?;
            let (target, tf) = s.target.as_ref().ok_or_else(|| missing("target", "pw_inbetweener_set_target*"))?;
            let (style, ss) = s.style.as_ref().ok_or_else(|| missing("style", "pw_inbetweener_set_style*"))?;
            let mut r = Request::new(ctx.clone(), *last, target.clone(), *tf, length, style.clone());
            r.style_start = *ss;
            r.seed = s.seed;
            r.corrections = s.corrections;
            r.swaps = s.swaps.clone();
            r.edits = s.edits.clone();
            requests.push(r);
            writers.push(writer.clone());
        }
        // SAFETY: `self.model` keeps the model alive at a fixed heap address for as long as `self` exists, and
        // `running` (which holds this reference) is declared before `model`, so it is dropped first; it is also
        // reset at the top of every `start`, before a new borrow is made. The 'static never escapes `Running`.
        let model: &'static Model = unsafe { &*Arc::as_ptr(&self.model) };
        let batch = BatchTransition::start(model, requests)?;
        self.running = Some(Running { batch, writers });
        Ok(PwStatus::Ok)
    }

    fn step(&mut self, out: &mut [f64]) -> Result<PwStatus, Failure> {
        let nc = self.channels;
        let need = nc * self.chars.len();
        let Some(r) = &mut self.running else {
            return Err(Failure::state("no transition is running: call pw_inbetweener_start first"));
        };
        if r.batch.done() {
            return Ok(PwStatus::Done);
        }
        if out.len() < need {
            return Err(Failure::new(
                PwStatus::BufferTooSmall,
                format!(
                    "the pose buffer holds {} values, a step writes {need} ({} characters x {nc} channels, \
                     pw_inbetweener_pose_len); nothing was written",
                    out.len(),
                    self.chars.len()
                ),
            ));
        }
        let frame_no = r.batch.generated();
        let frames = r.batch.step().expect("not done, so a step has a frame");
        for (c, (frame, writer)) in frames.iter().zip(&mut r.writers).enumerate() {
            let row = &mut out[c * nc..(c + 1) * nc];
            writer.write(&self.skeleton, &frame.rotations, &frame.translations, row);
            if let Some(k) = row.iter().position(|v| !v.is_finite()) {
                return Err(Failure::new(
                    PwStatus::Model,
                    format!(
                        "the model generated a non-finite value for character {c}, frame {frame_no}, channel {k}; the \
                         bundle's weights are broken: use another bundle"
                    ),
                ));
            }
        }
        Ok(PwStatus::Ok)
    }

    /// Every remaining frame of every character with its corrections ([`BatchTransition::run`]; with
    /// `land_all`, every character warped onto its target whatever its corrections say), frame-major: frame
    /// 0's poses of characters 0, 1, ..., then frame 1's.
    fn run(&mut self, out: &mut [f64], land_all: bool) -> Result<PwStatus, Failure> {
        let nc = self.channels;
        let chars = self.chars.len();
        let Some(r) = &mut self.running else {
            return Err(Failure::state("no transition is running: call pw_inbetweener_start first"));
        };
        if r.batch.done() {
            return Ok(PwStatus::Done);
        }
        let left = r.batch.length() - r.batch.generated();
        let need = left * chars * nc;
        if out.len() < need {
            return Err(Failure::new(
                PwStatus::BufferTooSmall,
                format!(
                    "the pose buffer holds {} values, the {left} frames left write {need} ({left} frames x {chars} \
                     characters x {nc} channels, pw_inbetweener_frames_left x pw_inbetweener_characters x \
                     pw_inbetweener_pose_len); nothing was written and the transition did not advance",
                    out.len()
                ),
            ));
        }
        let first = r.batch.generated();
        if land_all {
            for c in 0..chars {
                r.batch.set_land(c, true)?;
            }
        }
        let frames = r.batch.run();
        for (c, (seq, writer)) in frames.iter().zip(&mut r.writers).enumerate() {
            for (f, frame) in seq.iter().enumerate() {
                let at = (f * chars + c) * nc;
                let row = &mut out[at..at + nc];
                writer.write(&self.skeleton, &frame.rotations, &frame.translations, row);
                if let Some(k) = row.iter().position(|v| !v.is_finite()) {
                    return Err(Failure::new(
                        PwStatus::Model,
                        format!(
                            "the model generated a non-finite value for character {c}, frame {}, channel {k}; the \
                             bundle's weights are broken: use another bundle",
                            first + f
                        ),
                    ));
                }
            }
        }
        Ok(PwStatus::Ok)
    }
}

/// The live in-betweener behind a pointer from C.
///
/// # Safety
/// `p`, when not NULL, must point to memory readable as a `PwInbetweener` (a live handle, or another of this
/// library's handles, whose first field is also a magic number).
unsafe fn ib_mut<'a>(p: *mut PwInbetweener) -> Result<&'a mut PwInbetweener, Failure> {
    if p.is_null() {
        return Err(Failure::null("inbetweener"));
    }
    if p.align_offset(std::mem::align_of::<PwInbetweener>()) != 0 {
        return Err(Failure::invalid("inbetweener is not a PwInbetweener pointer (misaligned)"));
    }
    // SAFETY: the caller promises readable memory; every handle of this library starts with its u64 magic
    // (repr(C)), so the first 8 bytes are read as such before any reference to a `PwInbetweener` is made.
    if unsafe { p.cast::<u64>().read() } != IB_MAGIC {
        return Err(Failure::invalid(
            "inbetweener is not a live PwInbetweener (freed already, or another kind of handle)",
        ));
    }
    // SAFETY: the magic says this is a live PwInbetweener; the caller promises no other call uses it now.
    Ok(unsafe { &mut *p })
}

/// Runs a call on an in-betweener: the guard, the poisoned check, and the handle's last error.
///
/// # Safety
/// As [`ib_mut`].
unsafe fn call(ib: *mut PwInbetweener, f: impl FnOnce(&mut Inbetweener) -> Result<PwStatus, Failure>) -> PwStatus {
    // SAFETY: forwarded.
    let h = match guarded(|| unsafe { ib_mut(ib) }) {
        Ok(h) => h,
        // No handle to keep the message in: the status says it (NULL, or not an in-betweener).
        Err(fail) => return fail.status,
    };
    let result = match &h.state.poisoned {
        Some(why) => Err(Failure::new(
            PwStatus::Panic,
            format!("this in-betweener stopped at an internal error earlier ({why}); free it and make a new one"),
        )),
        None => guarded(|| f(&mut h.state)),
    };
    let (status, message) = match result {
        Ok(s) => (s, String::new()),
        Err(fail) => {
            if fail.status == PwStatus::Panic && h.state.poisoned.is_none() {
                h.state.poisoned = Some(fail.message.clone());
            }
            (fail.status, fail.message)
        }
    };
    h.last_error = CString::new(message.replace('\0', "?")).expect("NULs were replaced");
    status
}

/// Reads a BVH file or bytes for a setter.
///
/// # Safety
/// `bytes` valid for `len` bytes.
unsafe fn bvh_bytes(bytes: *const u8, len: usize, what: &str) -> Result<Clip, Failure> {
    // SAFETY: forwarded.
    let b = unsafe { ffi::bytes(bytes, len, what) }?;
    Ok(bvh::parse(b, what)?)
}

/// # Safety
/// `path` a NUL-terminated string.
unsafe fn bvh_file(path: *const c_char, what: &str) -> Result<Clip, Failure> {
    // SAFETY: forwarded.
    let p = unsafe { ffi::text(path, what) }?;
    Ok(bvh::load(Path::new(p))?)
}

/// Rows of poses from C: `frames` x the pose length.
///
/// # Safety
/// `poses` valid for `frames * channels` values.
unsafe fn rows<'a>(poses: *const f64, frames: usize, channels: usize) -> Result<&'a [f64], Failure> {
    let len = frames
        .checked_mul(channels)
        .ok_or_else(|| Failure::invalid(format!("frames {frames} is not a plausible count")))?;
    // SAFETY: forwarded.
    unsafe { ffi::slice(poses, len, "poses") }
}

/// The skeleton of a BVH clip, checked against the model, into a new in-betweener.
///
/// # Safety
/// As the `pw_inbetweener_new*` functions.
unsafe fn create(
    model: *const PwModel, characters: usize, out: *mut *mut PwInbetweener,
    clip: impl FnOnce() -> Result<Clip, Failure>,
) -> Result<PwStatus, Failure> {
    if out.is_null() {
        return Err(Failure::null("out_inbetweener"));
    }
    // SAFETY: forwarded.
    let m = unsafe { model_ref(model) }?;
    if characters == 0 || characters > PW_MAX_CHARACTERS {
        return Err(Failure::invalid(format!("characters is {characters}; pass 1 to {PW_MAX_CHARACTERS}")));
    }
    let clip = clip()?;
    let model = Arc::clone(&m.model);
    // The skeleton must fit the model now, so a wrong rig is reported here rather than at the first start.
    let mut probe = clip.slice(0, 1);
    probe.frame_time = 1.0 / model.fps();
    bridge::bind(&model, probe, "skeleton")?;
    let skeleton = clip.skeleton;
    let channels = skeleton.channel_count();
    let state = Inbetweener {
        running: None,
        model,
        skeleton,
        channels,
        chars: (0..characters).map(|_| Setup::default()).collect(),
        length: None,
        poisoned: None,
    };
    let handle = PwInbetweener { magic: IB_MAGIC, last_error: CString::default(), state };
    // SAFETY: checked non-NULL above; the caller promises it is writable.
    unsafe { ffi::put_boxed(out, handle, "out_inbetweener") }?;
    Ok(PwStatus::Ok)
}

/// Creates an in-betweener of `characters` characters (1 to `PW_MAX_CHARACTERS`) of the skeleton in the BVH
/// bytes `skeleton_bvh` (a whole BVH file of the rig: its hierarchy is used, its motion ignored, one frame is
/// enough), into `*out_inbetweener`. It holds its own reference to `model`.
///
/// Every pose the in-betweener reads or writes is one row of this skeleton's channels in file order, exactly
/// the numbers of one BVH motion line: rotations in degrees, positions in the file's unit
/// (`pw_inbetweener_pose_len` values).
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT`, `PW_STATUS_BVH`, `PW_STATUS_SKELETON` (the
/// rig does not fit the model's profile). On error `*out_inbetweener` is NULL and the message is in `err`
/// (`err_cap` bytes, NUL-terminated, cut to fit; may be NULL); on success `err` holds "".
///
/// # Safety
/// `model` must be a live model; `skeleton_bvh` valid for `skeleton_bvh_len` bytes; `out_inbetweener` a
/// writable `PwInbetweener*`; `err`, when not NULL, `err_cap` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_new(
    model: *const PwModel, skeleton_bvh: *const u8, skeleton_bvh_len: usize, characters: usize,
    out_inbetweener: *mut *mut PwInbetweener, err: *mut c_char, err_cap: usize,
) -> PwStatus {
    // SAFETY: the caller's pointers, as documented; each is checked before use.
    unsafe {
        ffi::clear_out(out_inbetweener);
        run_with_buffer(err, err_cap, || {
            create(model, characters, out_inbetweener, || bvh_bytes(skeleton_bvh, skeleton_bvh_len, "skeleton_bvh"))
        })
    }
}

/// `pw_inbetweener_new` with the skeleton read from the BVH file at `skeleton_bvh_path` (UTF-8); a missing or
/// unreadable file is `PW_STATUS_IO`.
///
/// # Safety
/// As `pw_inbetweener_new`, with `skeleton_bvh_path` a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_new_file(
    model: *const PwModel, skeleton_bvh_path: *const c_char, characters: usize,
    out_inbetweener: *mut *mut PwInbetweener, err: *mut c_char, err_cap: usize,
) -> PwStatus {
    // SAFETY: the caller's pointers, as documented; each is checked before use.
    unsafe {
        ffi::clear_out(out_inbetweener);
        run_with_buffer(err, err_cap, || {
            create(model, characters, out_inbetweener, || bvh_file(skeleton_bvh_path, "skeleton_bvh_path"))
        })
    }
}

/// Frees an in-betweener (and its reference to the model). NULL is ignored. Freeing twice, or using it
/// after this, is undefined behaviour.
///
/// # Safety
/// `inbetweener` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_free(inbetweener: *mut PwInbetweener) {
    // SAFETY: checked as a live handle first; it came from Box::into_raw in `ffi::put_boxed` (`create`).
    let _ = guarded(|| unsafe {
        if let Ok(h) = ib_mut(inbetweener) {
            h.magic = 0;
            drop(Box::from_raw(inbetweener));
        }
        Ok(())
    });
}

/// The message of the last call on this in-betweener: "" if it succeeded, else one line saying what went
/// wrong and what to do. Valid until the next call on the same handle; do not free it. For a NULL or invalid
/// handle, a static message saying so.
///
/// # Safety
/// `inbetweener` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_last_error(inbetweener: *const PwInbetweener) -> *const c_char {
    // SAFETY: forwarded; only read.
    match guarded(|| unsafe { ib_mut(inbetweener as *mut PwInbetweener) }.map(|h| h.last_error.as_ptr())) {
        Ok(p) => p,
        Err(_) => c"not a live in-betweener (NULL, freed, or another kind of handle)".as_ptr(),
    }
}

/// The number of values in one pose of this in-betweener's skeleton (its channel count: the numbers of one BVH
/// motion line); 0 for a NULL handle. `pw_inbetweener_step` writes this many per character.
///
/// # Safety
/// `inbetweener` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_pose_len(inbetweener: *const PwInbetweener) -> usize {
    // SAFETY: forwarded; only read.
    guarded(|| unsafe { ib_mut(inbetweener as *mut PwInbetweener) }.map(|h| h.state.channels)).unwrap_or(0)
}

/// The number of characters (0 for a NULL handle).
///
/// # Safety
/// `inbetweener` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_characters(inbetweener: *const PwInbetweener) -> usize {
    // SAFETY: forwarded; only read.
    guarded(|| unsafe { ib_mut(inbetweener as *mut PwInbetweener) }.map(|h| h.state.chars.len())).unwrap_or(0)
}

/// Frames the running transition has still to generate (0 when none is running, or for a NULL handle).
///
/// # Safety
/// `inbetweener` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_frames_left(inbetweener: *const PwInbetweener) -> usize {
    // SAFETY: forwarded; only read.
    guarded(|| {
        let h = unsafe { ib_mut(inbetweener as *mut PwInbetweener) }?;
        Ok(h.state.running.as_ref().map_or(0, |r| r.batch.length() - r.batch.generated()))
    })
    .unwrap_or(0)
}

/// The context of `character`: `frames` poses (rows of `pw_inbetweener_pose_len` values, oldest first) at the
/// model's frame rate; the last row is the last context frame, which the first generated frame follows. At
/// least `pw_model_context_frames` rows (a row before those gives the first one its velocity). Nothing after
/// the last row is ever needed: the phases come from the context frames alone.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (a non-finite value, too few frames, no such
/// character). The message: `pw_inbetweener_last_error`.
///
/// # Safety
/// `inbetweener` a live handle; `poses` valid for `frames * pw_inbetweener_pose_len` doubles.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_context(
    inbetweener: *mut PwInbetweener, character: usize, poses: *const f64, frames: usize,
) -> PwStatus {
    // SAFETY: forwarded; `poses` is checked for NULL and length before it is read.
    unsafe {
        call(inbetweener, |ib| {
            let p = rows(poses, frames, ib.channels)?;
            ib.set_context_rows(character, p, frames)
        })
    }
}

/// The context of `character` from a BVH clip in memory (`bvh`, `bvh_len` bytes) of the in-betweener's
/// skeleton at the model's frame rate: frames up to `last_frame` (`PW_LAST_FRAME` for the clip's last).
/// Generated channel values continue those the BVH writer writes for this clip (each curve unwrapped).
///
/// Errors: as `pw_inbetweener_set_context`, plus `PW_STATUS_BVH` and `PW_STATUS_SKELETON` (another skeleton).
///
/// # Safety
/// `inbetweener` a live handle; `bvh` valid for `bvh_len` bytes.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_context_bvh(
    inbetweener: *mut PwInbetweener, character: usize, bvh: *const u8, bvh_len: usize, last_frame: usize,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| ib.set_context_clip(character, bvh_bytes(bvh, bvh_len, "context bvh")?, last_frame))
    }
}

/// `pw_inbetweener_set_context_bvh` from the BVH file at `path` (UTF-8); an unreadable file is `PW_STATUS_IO`.
///
/// # Safety
/// `inbetweener` a live handle; `path` a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_context_bvh_file(
    inbetweener: *mut PwInbetweener, character: usize, path: *const c_char, last_frame: usize,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe { call(inbetweener, |ib| ib.set_context_clip(character, bvh_file(path, "context path")?, last_frame)) }
}

/// The target keyframe of `character`: the last of `frames` poses (rows as in `pw_inbetweener_set_context`),
/// where the character stands in the same world coordinates as its context; the last generated frame lands
/// on it. Rows before the last (optional) give the target's velocity; with one row it is taken at rest.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (a non-finite value, no rows, no such
/// character).
///
/// # Safety
/// `inbetweener` a live handle; `poses` valid for `frames * pw_inbetweener_pose_len` doubles.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_target(
    inbetweener: *mut PwInbetweener, character: usize, poses: *const f64, frames: usize,
) -> PwStatus {
    // SAFETY: forwarded; `poses` is checked for NULL and length before it is read.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?;
            if frames == 0 {
                return Err(Failure::invalid(format!("character {character}: no target pose (frames is 0)")));
            }
            let p = rows(poses, frames, ib.channels)?;
            let clip = ib.rows(character, "target poses", p, frames)?;
            ib.set_target(character, clip, frames - 1)
        })
    }
}

/// The target keyframe of `character`: frame `frame` (`PW_LAST_FRAME`: the last) of a BVH clip in memory of
/// the in-betweener's skeleton, in that clip's world coordinates.
///
/// Errors: as `pw_inbetweener_set_target`, plus `PW_STATUS_BVH` and `PW_STATUS_SKELETON`.
///
/// # Safety
/// `inbetweener` a live handle; `bvh` valid for `bvh_len` bytes.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_target_bvh(
    inbetweener: *mut PwInbetweener, character: usize, bvh: *const u8, bvh_len: usize, frame: usize,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe { call(inbetweener, |ib| ib.set_target_bvh(character, || bvh_bytes(bvh, bvh_len, "target bvh"), frame)) }
}

/// `pw_inbetweener_set_target_bvh` from the BVH file at `path` (UTF-8).
///
/// # Safety
/// `inbetweener` a live handle; `path` a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_target_bvh_file(
    inbetweener: *mut PwInbetweener, character: usize, path: *const c_char, frame: usize,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe { call(inbetweener, |ib| ib.set_target_bvh(character, || bvh_file(path, "target path"), frame)) }
}

/// The style of `character`: `pw_model_style_frames` poses from row `start` of `frames` rows (as in
/// `pw_inbetweener_set_context`) of a clip in the style to imitate.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (a non-finite value, too few rows from
/// `start`, no such character).
///
/// # Safety
/// `inbetweener` a live handle; `poses` valid for `frames * pw_inbetweener_pose_len` doubles.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_style(
    inbetweener: *mut PwInbetweener, character: usize, poses: *const f64, frames: usize, start: usize,
) -> PwStatus {
    // SAFETY: forwarded; `poses` is checked for NULL and length before it is read.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?;
            let p = rows(poses, frames, ib.channels)?;
            let clip = ib.rows(character, "style poses", p, frames)?;
            ib.set_style(character, clip, start)
        })
    }
}

/// The style of `character` from a BVH clip in memory of the in-betweener's skeleton: `pw_model_style_frames`
/// frames from `start`.
///
/// Errors: as `pw_inbetweener_set_style`, plus `PW_STATUS_BVH` and `PW_STATUS_SKELETON`.
///
/// # Safety
/// `inbetweener` a live handle; `bvh` valid for `bvh_len` bytes.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_style_bvh(
    inbetweener: *mut PwInbetweener, character: usize, bvh: *const u8, bvh_len: usize, start: usize,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe { call(inbetweener, |ib| ib.set_style_bvh(character, || bvh_bytes(bvh, bvh_len, "style bvh"), start)) }
}

/// `pw_inbetweener_set_style_bvh` from the BVH file at `path` (UTF-8).
///
/// # Safety
/// `inbetweener` a live handle; `path` a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_style_bvh_file(
    inbetweener: *mut PwInbetweener, character: usize, path: *const c_char, start: usize,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe { call(inbetweener, |ib| ib.set_style_bvh(character, || bvh_file(path, "style path"), start)) }
}

/// Style swap of `character`: body part `part` (a name from `pw_model_part_name`) takes its style from
/// `pw_model_style_frames` frames from `start` of this BVH clip (in memory) instead of the style clip. A
/// second swap of the same part replaces the first.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT`, `PW_STATUS_UNKNOWN_PART`, `PW_STATUS_BVH`,
/// `PW_STATUS_SKELETON`. Too short a clip is reported by `pw_inbetweener_start`.
///
/// # Safety
/// `inbetweener` a live handle; `part` a NUL-terminated string; `bvh` valid for `bvh_len` bytes.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_style_swap_bvh(
    inbetweener: *mut PwInbetweener, character: usize, part: *const c_char, bvh: *const u8, bvh_len: usize,
    start: usize,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?;
            let part = ffi::text(part, "part")?;
            ib.set_swap(character, part, || bvh_bytes(bvh, bvh_len, "style swap bvh"), start)
        })
    }
}

/// `pw_inbetweener_set_style_swap_bvh` from the BVH file at `path` (UTF-8).
///
/// # Safety
/// `inbetweener` a live handle; `part` and `path` NUL-terminated strings.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_style_swap_bvh_file(
    inbetweener: *mut PwInbetweener, character: usize, part: *const c_char, path: *const c_char, start: usize,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?;
            let part = ffi::text(part, "part")?;
            ib.set_swap(character, part, || bvh_file(path, "style swap path"), start)
        })
    }
}

/// Removes every style swap of `character`.
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_clear_style_swaps(
    inbetweener: *mut PwInbetweener, character: usize,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?.swaps.clear();
            Ok(PwStatus::Ok)
        })
    }
}

/// Edit of body part `part` of `character`: its phase amplitude (the size of its motion) is scaled by
/// `amplitude` and its phase frequency (the speed of its cycles) by `frequency`; 1 and 1 leave it as the model
/// generates it (e.g. 2.5 and 1 for the paper's exaggerated arms). Applies from the next step of a running
/// transition, and to every later `pw_inbetweener_start`.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (a scale that is not a finite number from
/// 0 to 10, no such character), `PW_STATUS_UNKNOWN_PART`.
///
/// # Safety
/// `inbetweener` a live handle; `part` a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_edit(
    inbetweener: *mut PwInbetweener, character: usize, part: *const c_char, amplitude: f64, frequency: f64,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?;
            let part = ffi::text(part, "part")?;
            ib.set_edit(character, part, amplitude, frequency)
        })
    }
}

/// Removes every edit of `character` (from the next step of a running transition on).
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_clear_edits(inbetweener: *mut PwInbetweener, character: usize) -> PwStatus {
    // SAFETY: forwarded.
    unsafe { call(inbetweener, |ib| ib.clear_edits(character)) }
}

/// The seed of `character`'s latent noise: 0 (the default) is the model's mean behaviour; any other value
/// draws the noise from that seed, so one seed always gives the same frames, bit for bit.
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_seed(
    inbetweener: *mut PwInbetweener, character: usize, seed: u64,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?.seed = seed;
            Ok(PwStatus::Ok)
        })
    }
}

/// What runs on `character`'s frames, in the library's list form (`phasewise::api::Corrections::parse`):
/// `"none"` (the network alone) or names joined by `+`, from `no-ik`, `pelvis`, `steer`, `track`, `land`,
/// `foot-lock` (e.g. `"track+land"`; steering and tracking at their default settings). It replaces every
/// correction of the character, including what the single setters below set, and takes effect at the next
/// `pw_inbetweener_start`. Until it is called a character has the library's default corrections. `land`
/// applies in `pw_inbetweener_run` (the warp needs the whole transition); `pw_inbetweener_step` returns the
/// frames unwarped.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (an unknown or repeated name; the message
/// lists the valid ones; nothing is changed).
///
/// # Safety
/// `inbetweener` a live handle; `list` NULL or a NUL-terminated UTF-8 string.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_corrections(
    inbetweener: *mut PwInbetweener, character: usize, list: *const c_char,
) -> PwStatus {
    // SAFETY: forwarded; `list` is checked for NULL and UTF-8 before it is read.
    unsafe {
        call(inbetweener, |ib| {
            let list = ffi::text(list, "list")?;
            let corrections = Corrections::parse(list)?;
            ib.setup(character)?.corrections = corrections;
            Ok(PwStatus::Ok)
        })
    }
}

/// Whether `character`'s feet are pinned where they touch the ground (`enabled` non-zero; 0, the default,
/// gives the network's frames): the `foot-lock` correction alone (`pw_inbetweener_set_corrections`). A
/// post-process by two-bone leg IK, faded out over the last 5 frames so the last frame still lands on the
/// target; it takes effect at the next `pw_inbetweener_start`.
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_foot_lock(
    inbetweener: *mut PwInbetweener, character: usize, enabled: i32,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?.corrections.foot_lock = enabled != 0;
            Ok(PwStatus::Ok)
        })
    }
}

/// Steer `character`'s root toward its target while the transition runs (the `steer` correction with its
/// clamp set; `phasewise::api::steering`): after
/// each frame the root's predicted miss at the last frame is spread over the frames left, at most
/// `max_cm_per_frame` cm per frame (1 is the evaluated setting). 0, the default, turns steering off: the
/// root's path is the network's. A negative or non-finite value is an invalid argument. It takes effect at
/// the next `pw_inbetweener_start`.
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_steering(
    inbetweener: *mut PwInbetweener, character: usize, max_cm_per_frame: f32,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            let steering = if max_cm_per_frame == 0.0 {
                None
            } else {
                let st = Steering { max_cm_per_frame, ..Steering::default() };
                if !st.is_valid() {
                    return Err(Failure::invalid(format!(
                        "max_cm_per_frame is {max_cm_per_frame}; pass a positive finite number of cm (1 is the evaluated setting), or 0 to turn steering off"
                    )));
                }
                Some(st)
            };
            ib.setup(character)?.corrections.steering = steering;
            Ok(PwStatus::Ok)
        })
    }
}

/// Whether `character`'s root is kept on the straight line from its last context frame to its target
/// (`enabled` non-zero: the `track` correction, `phasewise::api::steering::Tracking` at its default
/// setting): each frame the root is
/// pulled a quarter of the way onto the line, at most 3 cm, and its mean height over the last 30 frames
/// follows the line's, while the body stays the network's. Both scale with the transition's length: nothing
/// up to 40 frames, fully from 120, where the network's own path strays (`docs/EVALUATION.md`). On by
/// default (the default corrections, `track+land`); 0 turns it off. It takes effect at the next
/// `pw_inbetweener_start`.
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_tracking(
    inbetweener: *mut PwInbetweener, character: usize, enabled: i32,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?.corrections.tracking = (enabled != 0).then(Tracking::default);
            Ok(PwStatus::Ok)
        })
    }
}

/// Whether `character`'s pelvis rotation is rebuilt from the spine's (`enabled` non-zero: the `pelvis`
/// correction; 0, the default,
/// gives the network's hip rotation, which is about 30 degrees off at the first frame on the shipped model).
/// It damps a leg frequency edit's effect on the knees, so it is off by default (`docs/API.md`, The pelvis).
/// It takes effect at the next `pw_inbetweener_start`.
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_pelvis_from_spine(
    inbetweener: *mut PwInbetweener, character: usize, enabled: i32,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?.corrections.pelvis_from_spine = enabled != 0;
            Ok(PwStatus::Ok)
        })
    }
}

/// Whether `character`'s edits are isolated (`isolated` non-zero, the default): the parts not edited keep
/// exactly the motion they would have without the edits, at the cost of a second sampler step per frame
/// while an edit is on. 0 gives the paper's single chain, where an edited part's phases drive the whole body
/// and other parts may respond too. Like the edits, it applies from the next step of a running transition.
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_edit_isolation(
    inbetweener: *mut PwInbetweener, character: usize, isolated: i32,
) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            ib.setup(character)?.edits.isolate = isolated != 0;
            ib.apply_edits(character)
        })
    }
}

/// The number of frames every character's transition generates (1 to 10000; the model was trained on 20 to
/// 40 at 30 fps). The last generated frame lands on the target.
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_set_length(inbetweener: *mut PwInbetweener, frames: usize) -> PwStatus {
    // SAFETY: forwarded.
    unsafe {
        call(inbetweener, |ib| {
            if frames == 0 || frames > MAX_LENGTH {
                return Err(Failure::invalid(format!("the length is {frames} frames; pass 1 to {MAX_LENGTH}")));
            }
            ib.length = Some(frames);
            Ok(PwStatus::Ok)
        })
    }
}

/// Starts a transition for every character from the current settings (replacing a running one). Every
/// character needs a context, a target and a style, and the in-betweener a length.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_STATE` (a setting is missing), and what the settings
/// together can get wrong, naming the character: `PW_STATUS_SKELETON`, `PW_STATUS_INVALID_ARGUMENT` (a clip at
/// another frame rate, a style swap clip too short, ...). After an error no transition is running.
///
/// # Safety
/// `inbetweener` a live handle.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_start(inbetweener: *mut PwInbetweener) -> PwStatus {
    // SAFETY: forwarded.
    unsafe { call(inbetweener, |ib| ib.start()) }
}

/// Generates the next frame of every character into `out`: character 0's pose, then character 1's, ...
/// (`pw_inbetweener_characters` x `pw_inbetweener_pose_len` doubles, each pose one BVH motion line of the
/// skeleton). Returns `PW_STATUS_OK` for a frame, and `PW_STATUS_DONE` (writing nothing) once the transition
/// has generated all its frames; the last frame lands on the target.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_STATE` (no transition started), `PW_STATUS_BUFFER_TOO_SMALL`
/// (`out_len` is less than a step writes; nothing is written and the transition does not advance).
///
/// # Safety
/// `inbetweener` a live handle; `out` valid for `out_len` writable doubles.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_step(
    inbetweener: *mut PwInbetweener, out: *mut f64, out_len: usize,
) -> PwStatus {
    // SAFETY: forwarded; `out` is checked for NULL and length before it is written.
    unsafe {
        call(inbetweener, |ib| {
            let out = ffi::slice_mut(out, out_len, "out")?;
            ib.step(out)
        })
    }
}

/// Generates every remaining frame of every character at once, each with its corrections: a character whose
/// corrections include `land` is warped so that its last frame is its target keyframe exactly (the network's
/// miss at the last frame spread over the frames by a smoothstep, none at the context), the others are as
/// `pw_inbetweener_step` would give them. Writes `pw_inbetweener_frames_left` x `pw_inbetweener_characters` x
/// `pw_inbetweener_pose_len` doubles into `out`, frame-major (frame 0 of characters 0, 1, ..., then frame
/// 1, ...); the transition is then done. Frames already taken with `pw_inbetweener_step` are not changed: the
/// warp spreads over the remaining ones. Returns `PW_STATUS_OK`, or `PW_STATUS_DONE` (writing nothing) when no
/// frame is left.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_STATE` (no transition started), `PW_STATUS_BUFFER_TOO_SMALL`
/// (`out_len` is less than the frames left need; nothing is written and the transition does not advance).
///
/// # Safety
/// `inbetweener` a live handle; `out` valid for `out_len` writable doubles.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_run(
    inbetweener: *mut PwInbetweener, out: *mut f64, out_len: usize,
) -> PwStatus {
    // SAFETY: forwarded; `out` is checked for NULL and length before it is written.
    unsafe {
        call(inbetweener, |ib| {
            let out = ffi::slice_mut(out, out_len, "out")?;
            ib.run(out, false)
        })
    }
}

/// `pw_inbetweener_run` with every character landed, whatever its corrections say (kept for callers written
/// before `pw_inbetweener_set_corrections`; the one way is the `land` correction and `pw_inbetweener_run`).
/// Generates every remaining frame of every character at once, warped so that each character's last frame is
/// its target keyframe exactly (the network's miss at the last frame, root and every joint, spread over the
/// frames by a smoothstep, none at the context: a post-process that needs the whole transition). Writes
/// `pw_inbetweener_frames_left` x `pw_inbetweener_characters` x `pw_inbetweener_pose_len` doubles into `out`,
/// frame-major (frame 0 of characters 0, 1, ..., then frame 1, ...); the transition is then done. Frames
/// already taken with `pw_inbetweener_step` are not changed: the warp spreads over the remaining ones.
/// Returns `PW_STATUS_OK`, or `PW_STATUS_DONE` (writing nothing) when no frame is left.
///
/// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_STATE` (no transition started), `PW_STATUS_BUFFER_TOO_SMALL`
/// (`out_len` is less than the frames left need; nothing is written and the transition does not advance).
///
/// # Safety
/// `inbetweener` a live handle; `out` valid for `out_len` writable doubles.
#[no_mangle]
pub unsafe extern "C" fn pw_inbetweener_run_landed(
    inbetweener: *mut PwInbetweener, out: *mut f64, out_len: usize,
) -> PwStatus {
    // SAFETY: forwarded; `out` is checked for NULL and length before it is written.
    unsafe {
        call(inbetweener, |ib| {
            let out = ffi::slice_mut(out, out_len, "out")?;
            ib.run(out, true)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A panic inside a call comes back as PW_STATUS_PANIC with its message, and the handle refuses every
    /// later call (its state may be half-updated) until it is freed.
    #[test]
    fn a_panic_in_a_call_is_caught_and_poisons_the_handle() {
        let walk = phasewise::motion::bvh::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/clips/dataset-1_walk_normal_001.bvh"
        )))
        .unwrap();
        let bundle = phasewise::api::testing::tiny_bundle("bandai", &walk, 2, 1).unwrap();
        let model = Model::from_bundle(bundle).unwrap();
        let channels = walk.skeleton.channel_count();
        let state = Inbetweener {
            running: None,
            model: Arc::new(model),
            skeleton: walk.skeleton.clone(),
            channels,
            chars: vec![Setup::default()],
            length: None,
            poisoned: None,
        };
        let raw = Box::into_raw(Box::new(PwInbetweener { magic: IB_MAGIC, last_error: CString::default(), state }));
        let last_error =
            || unsafe { std::ffi::CStr::from_ptr(pw_inbetweener_last_error(raw)) }.to_str().unwrap().to_owned();
        let s = unsafe { call(raw, |_| panic!("injected failure {}", 42)) };
        assert_eq!(s, PwStatus::Panic);
        assert!(last_error().contains("injected failure 42"), "{}", last_error());
        // Any later call, even a harmless one, is refused with the original cause.
        let s = unsafe { pw_inbetweener_set_seed(raw, 0, 7) };
        assert_eq!(s, PwStatus::Panic);
        assert!(last_error().contains("stopped at an internal error earlier") && last_error().contains("injected"));
        unsafe { pw_inbetweener_free(raw) };
    }
}
