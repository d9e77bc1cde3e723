//! The in-betweening library API: load a trained model bundle, start a transition from a user's
//! clips, and get world poses of the source skeleton back, one frame at a time, with per-body-part edits.
//!
//! ```text
//! Model::load(dir)                                   the bundle: PAE + BPMoE + sampler + profile + model.toml
//! Transition::start(&model, Request { context clip + last context frame, target clip + frame, length N,
//!                                      style clip, seed, style swaps, edits, context phase window,
//!                                      corrections })
//!   .step() -> Option<Frame>                         one generated frame (online); edits may change between steps
//!   .run()  -> Vec<Frame>                            the rest of the N frames; the last one lands on the target
//! BatchTransition::start(&model, Vec<Request>)       B characters advanced together, one `step` for all
//! ```
//!
//! Data in is plain owned data (`motion::Clip`s, frame indices, numbers, part names); data out is [`Frame`]s,
//! rows of a `motion::Clip` of the context clip's own skeleton (every joint of the file, static and end joints
//! as in the source), so [`Transition::to_clip`] plus `motion::bvh::write` gives a BVH file.
//!
//! Every mistake a caller can make (a clip of another skeleton, a frame out of range, a length of 0, an unknown
//! part name, a non-finite value, a style clip that is too short) is an [`ApiError`] whose message says what to
//! do; nothing here panics on user input.
//!
//! Modules: [`bundle`] (the model directory and its validation), [`bridge`] (world poses <-> the model's
//! state space, in exactly the trainers' conventions), [`transition`] (the online API), `engine` (the internal
//! seam around the state-space sampler), [`testing`] (a tiny random-weight bundle for tests).

pub mod bridge;
pub mod bundle;
pub mod corrections;
mod engine;
pub mod footlock;
pub mod landing;
pub mod steering;
pub mod testing;
pub mod transition;

pub use bridge::{Frame, PhaseWindow};
pub use bundle::{Bundle, Manifest, Model};
pub use corrections::Corrections;
pub use steering::{Steering, Tracking};
pub use transition::{BatchTransition, Edits, PartEdit, Request, StyleSwap, Transition};

/// The longest transition a request may ask for (frames). The sampler's time-to-arrival embedding saturates at
/// 45 frames and it was trained on 20-40; this cap only keeps a typo (or a wrapped negative number) from
/// running for hours.
pub const MAX_LENGTH: usize = 10_000;

/// The largest amplitude or frequency scale an edit may ask for. The paper shows 0.5 to 2.5; at 10 the shipped
/// model's frames are still finite (if far from anything it has seen: the last frame 70 cm off the target),
/// while a scale of 1e30 turns every frame into NaN, so larger scales are refused rather than passed on.
pub const MAX_EDIT_SCALE: f32 = 10.0;

/// Everything that can go wrong between a caller and a generated frame.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("{dir} is not a model bundle (no model.toml in it); pass a bundle directory, or build one with `phasewise bundle --pae DIR --moe DIR --sampler DIR -o DIR`")]
    NotABundle { dir: String },
    #[error("cannot read {path}: {source}; check that the bundle is complete and readable")]
    Read { path: String, source: std::io::Error },
    #[error("cannot write {path}: {source}; check that the directory is writable and has free space")]
    Write { path: String, source: std::io::Error },
    #[error("model.toml is malformed ({what}); rebuild the bundle with `phasewise bundle`")]
    Manifest { what: String },
    #[error("model.toml has bundle format version {found}, but this build reads version {expected}; use the phasewise version that wrote the bundle, or rebuild it with `phasewise bundle`")]
    Version { found: String, expected: u32 },
    #[error("{file} does not match model.toml ({what}); the bundle was modified or its files mixed with another bundle's: rebuild it with `phasewise bundle`")]
    Digest { file: String, what: String },
    #[error("{file}: {source}")]
    Checkpoint { file: String, source: crate::io::checkpoint::CheckpointError },
    #[error("{file}: {what}")]
    Component { file: String, what: String },
    #[error("the bundle's pieces do not fit together: {what}; build the bundle from the PAE, BPMoE and sampler of one training pipeline")]
    Mismatch { what: String },
    #[error("{what}")]
    Unsupported { what: String },
    #[error("the {which} clip does not fit the model's skeleton (profile `{profile}`): {detail}")]
    Skeleton { which: String, profile: String, detail: String },
    #[error("the {which} clip has other joints than the context clip ({detail}); use clips of one skeleton")]
    SkeletonsDiffer { which: String, detail: String },
    #[error("the {which} clip runs at {fps:.3} fps but the model at {model_fps}; resample it first (`phasewise convert IN.bvh -o OUT.bvh --fps {model_fps}`)")]
    Fps { which: String, fps: f64, model_fps: f64 },
    #[error("the {which} clip is malformed: {what}")]
    MalformedClip { which: String, what: String },
    #[error("the {which} clip has a non-finite or non-unit value at frame {frame}, joint {joint} ({what}); fix the file or the code that built the clip")]
    NonFinite { which: String, frame: usize, joint: String, what: String },
    #[error("{what} frame {frame} is out of range: the {which} clip has {frames} frames, so it must be {range}")]
    FrameOutOfRange { which: String, what: String, frame: usize, frames: usize, range: String },
    #[error("the {which} clip has {available} frames from frame {start}, but the style encoder reads {need} ({seconds:.1} s at {fps} fps); pass a longer clip or an earlier start frame")]
    TooShort { which: String, start: usize, available: usize, need: usize, seconds: f64, fps: f64 },
    #[error("the transition length must be between 1 and {max} frames (got {length})")]
    Length { length: usize, max: usize },
    #[error("unknown body part `{name}`; the model's parts are {known} (`phasewise parts` lists them)")]
    UnknownPart { name: String, known: String },
    #[error("bad edit of part `{part}`: {what}")]
    BadEdit { part: String, what: String },
    #[error("bad steering (gain {gain}, max {max_cm_per_frame} cm per frame): the gain must be from 0 to 1 and the largest correction per frame a positive finite number of cm")]
    BadSteering { gain: f32, max_cm_per_frame: f32 },
    #[error("bad line tracking (gain {gain}, max {max_cm_per_frame} cm per frame, ramp from {ramp_from} to {ramp_full} frames): the gain must be from 0 to 1, the largest correction per frame a positive finite number of cm, and the ramp's start no later than its end")]
    BadTracking { gain: f32, max_cm_per_frame: f32, ramp_from: usize, ramp_full: usize },
    #[error("bad corrections `{list}`: {what}; the corrections are none, no-ik, pelvis, steer, track, land, foot-lock, joined with + (e.g. track+land)")]
    BadCorrections { list: String, what: String },
    #[error("{what}")]
    Batch { what: String },
    #[error("character {index}: {source}")]
    Character { index: usize, source: Box<ApiError> },
}

impl ApiError {
    /// The error of one character of a batch.
    pub fn of_character(self, index: usize) -> ApiError {
        ApiError::Character { index, source: Box::new(self) }
    }

    /// The error itself, without the "character i" wrapper of a batch.
    pub fn root(&self) -> &ApiError {
        match self {
            ApiError::Character { source, .. } => source.root(),
            e => e,
        }
    }
}
