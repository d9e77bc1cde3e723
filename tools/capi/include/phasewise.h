/*
 * phasewise.h: the C API of phasewise, stylized and editable motion in-betweening with part-wise phase.
 *
 * GENERATED from tools/capi/src by cbindgen (tools/capi/header); do not edit by hand. Regenerate with
 *   cargo run --manifest-path tools/capi/header/Cargo.toml -- tools/capi tools/capi/include/phasewise.h
 * Build, link, ownership and thread-safety: tools/capi/README.md.
 */

#ifndef PHASEWISE_H
#define PHASEWISE_H

#include <stddef.h>
#include <stdint.h>
// A loaded model bundle: immutable, shareable between threads (pw_model_load, pw_model_free).
typedef struct PwModel PwModel;
// One or many characters being in-betweened: one thread at a time (pw_inbetweener_new, pw_inbetweener_free).
typedef struct PwInbetweener PwInbetweener;

// A frame argument meaning "the clip's last frame".
#define PW_LAST_FRAME SIZE_MAX

// Most characters one in-betweener takes (a larger count is almost surely a garbage argument; engines with
// more characters use several in-betweeners).
#define PW_MAX_CHARACTERS (1 << 16)

// What a call did. `PW_STATUS_OK` (0) and `PW_STATUS_DONE` (1) are successes; every error is negative.
enum PwStatus
#if defined(__cplusplus) || __STDC_VERSION__ >= 202311L
  : int32_t
#endif // defined(__cplusplus) || __STDC_VERSION__ >= 202311L
 {
    // The call did what it says.
    PW_STATUS_OK = 0,
    // `pw_inbetweener_step`: the transition has already produced all its frames; nothing was written.
    PW_STATUS_DONE = 1,
    // A required pointer argument was NULL.
    PW_STATUS_NULL_ARGUMENT = -1,
    // An argument is out of range: a non-finite number, a negative or absurd length, a character index past
    // the in-betweener's count, text that is not UTF-8, a buffer whose length does not match.
    PW_STATUS_INVALID_ARGUMENT = -2,
    // A file or folder could not be read.
    PW_STATUS_IO = -3,
    // The model bundle is malformed, corrupt, incomplete or built from parts that do not fit together.
    PW_STATUS_MODEL = -4,
    // BVH bytes or a BVH file are malformed.
    PW_STATUS_BVH = -5,
    // A skeleton or clip does not fit the model, or two clips of one character have different skeletons.
    PW_STATUS_SKELETON = -6,
    // A body-part name the model does not have (`pw_model_part_name` lists them).
    PW_STATUS_UNKNOWN_PART = -7,
    // The caller's output buffer is shorter than the result; nothing was written.
    PW_STATUS_BUFFER_TOO_SMALL = -8,
    // The call is out of order: `step` before `start`, or `start` before every character has a context, a
    // target and a style and the in-betweener a length.
    PW_STATUS_STATE = -9,
    // A bug inside phasewise (a panic was caught). The handle is unusable from now on: free it. Please report
    // the message.
    PW_STATUS_PANIC = -10,
};
#ifndef __cplusplus
#if __STDC_VERSION__ >= 202311L
typedef enum PwStatus PwStatus;
#else
typedef int32_t PwStatus;
#endif // __STDC_VERSION__ >= 202311L
#endif // __cplusplus

// The five files of a model bundle (a folder written by `phasewise bundle`), in memory. Every pointer must
// be valid for its length during the call; the library copies what it keeps.
typedef struct PwBundleBytes {
    // `model.toml`: the manifest (names, sizes and digests of the other four).
    const uint8_t *model_toml;
    size_t model_toml_len;
    // `profile.toml`: the skeleton profile the model was trained for.
    const uint8_t *profile_toml;
    size_t profile_toml_len;
    // `pae.safetensors`: the body-part phase autoencoder.
    const uint8_t *pae;
    size_t pae_len;
    // `moe.safetensors`: the BPMoE motion decoder.
    const uint8_t *moe;
    size_t moe_len;
    // `sampler.safetensors`: the motion sampler.
    const uint8_t *sampler;
    size_t sampler_len;
} PwBundleBytes;

#ifdef __cplusplus
extern "C" {
#endif // __cplusplus

// The version of this library, e.g. `"0.1.0"` (a static string; do not free it).
const char *pw_version(void);

// A short static description of a status code (never NULL; do not free it). Unknown codes get
// `"unknown status code"`.
const char *pw_status_describe(int status);

// The number of channel values in one pose (one BVH motion line) of the skeleton in the BVH bytes `bvh`
// (`bvh_len` bytes, a whole BVH file: hierarchy and motion), into `*out_channels`. The same number
// `pw_inbetweener_pose_len` gives for an in-betweener made with these bytes.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT`, `PW_STATUS_BVH`. The message goes to `err`
// (`err_cap` bytes, NUL-terminated, cut to fit; may be NULL), and is empty on success.
//
// # Safety
// `bvh` must point to `bvh_len` readable bytes; `out_channels` to a writable `size_t`; `err`, when not NULL,
// to `err_cap` writable bytes.
PwStatus pw_bvh_channel_count(const uint8_t *bvh, size_t bvh_len, size_t *out_channels, char *err, size_t err_cap);

// Creates an in-betweener of `characters` characters (1 to `PW_MAX_CHARACTERS`) of the skeleton in the BVH
// bytes `skeleton_bvh` (a whole BVH file of the rig: its hierarchy is used, its motion ignored, one frame is
// enough), into `*out_inbetweener`. It holds its own reference to `model`.
//
// Every pose the in-betweener reads or writes is one row of this skeleton's channels in file order, exactly
// the numbers of one BVH motion line: rotations in degrees, positions in the file's unit
// (`pw_inbetweener_pose_len` values).
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT`, `PW_STATUS_BVH`, `PW_STATUS_SKELETON` (the
// rig does not fit the model's profile). On error `*out_inbetweener` is NULL and the message is in `err`
// (`err_cap` bytes, NUL-terminated, cut to fit; may be NULL); on success `err` holds "".
//
// # Safety
// `model` must be a live model; `skeleton_bvh` valid for `skeleton_bvh_len` bytes; `out_inbetweener` a
// writable `PwInbetweener*`; `err`, when not NULL, `err_cap` writable bytes.
PwStatus pw_inbetweener_new(const PwModel *model, const uint8_t *skeleton_bvh, size_t skeleton_bvh_len, size_t characters, PwInbetweener **out_inbetweener, char *err, size_t err_cap);

// `pw_inbetweener_new` with the skeleton read from the BVH file at `skeleton_bvh_path` (UTF-8); a missing or
// unreadable file is `PW_STATUS_IO`.
//
// # Safety
// As `pw_inbetweener_new`, with `skeleton_bvh_path` a NUL-terminated string.
PwStatus pw_inbetweener_new_file(const PwModel *model, const char *skeleton_bvh_path, size_t characters, PwInbetweener **out_inbetweener, char *err, size_t err_cap);

// Frees an in-betweener (and its reference to the model). NULL is ignored. Freeing twice, or using it
// after this, is undefined behaviour.
//
// # Safety
// `inbetweener` must be NULL or a live handle.
void pw_inbetweener_free(PwInbetweener *inbetweener);

// The message of the last call on this in-betweener: "" if it succeeded, else one line saying what went
// wrong and what to do. Valid until the next call on the same handle; do not free it. For a NULL or invalid
// handle, a static message saying so.
//
// # Safety
// `inbetweener` must be NULL or a live handle.
const char *pw_inbetweener_last_error(const PwInbetweener *inbetweener);

// The number of values in one pose of this in-betweener's skeleton (its channel count: the numbers of one BVH
// motion line); 0 for a NULL handle. `pw_inbetweener_step` writes this many per character.
//
// # Safety
// `inbetweener` must be NULL or a live handle.
size_t pw_inbetweener_pose_len(const PwInbetweener *inbetweener);

// The number of characters (0 for a NULL handle).
//
// # Safety
// `inbetweener` must be NULL or a live handle.
size_t pw_inbetweener_characters(const PwInbetweener *inbetweener);

// Frames the running transition has still to generate (0 when none is running, or for a NULL handle).
//
// # Safety
// `inbetweener` must be NULL or a live handle.
size_t pw_inbetweener_frames_left(const PwInbetweener *inbetweener);

// The context of `character`: `frames` poses (rows of `pw_inbetweener_pose_len` values, oldest first) at the
// model's frame rate; the last row is the last context frame, which the first generated frame follows. At
// least `pw_model_context_frames` rows (a row before those gives the first one its velocity). Nothing after
// the last row is ever needed: the phases come from the context frames alone.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (a non-finite value, too few frames, no such
// character). The message: `pw_inbetweener_last_error`.
//
// # Safety
// `inbetweener` a live handle; `poses` valid for `frames * pw_inbetweener_pose_len` doubles.
PwStatus pw_inbetweener_set_context(PwInbetweener *inbetweener, size_t character, const double *poses, size_t frames);

// The context of `character` from a BVH clip in memory (`bvh`, `bvh_len` bytes) of the in-betweener's
// skeleton at the model's frame rate: frames up to `last_frame` (`PW_LAST_FRAME` for the clip's last).
// Generated channel values continue those the BVH writer writes for this clip (each curve unwrapped).
//
// Errors: as `pw_inbetweener_set_context`, plus `PW_STATUS_BVH` and `PW_STATUS_SKELETON` (another skeleton).
//
// # Safety
// `inbetweener` a live handle; `bvh` valid for `bvh_len` bytes.
PwStatus pw_inbetweener_set_context_bvh(PwInbetweener *inbetweener, size_t character, const uint8_t *bvh, size_t bvh_len, size_t last_frame);

// `pw_inbetweener_set_context_bvh` from the BVH file at `path` (UTF-8); an unreadable file is `PW_STATUS_IO`.
//
// # Safety
// `inbetweener` a live handle; `path` a NUL-terminated string.
PwStatus pw_inbetweener_set_context_bvh_file(PwInbetweener *inbetweener, size_t character, const char *path, size_t last_frame);

// The target keyframe of `character`: the last of `frames` poses (rows as in `pw_inbetweener_set_context`),
// where the character stands in the same world coordinates as its context; the last generated frame lands
// on it. Rows before the last (optional) give the target's velocity; with one row it is taken at rest.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (a non-finite value, no rows, no such
// character).
//
// # Safety
// `inbetweener` a live handle; `poses` valid for `frames * pw_inbetweener_pose_len` doubles.
PwStatus pw_inbetweener_set_target(PwInbetweener *inbetweener, size_t character, const double *poses, size_t frames);

// The target keyframe of `character`: frame `frame` (`PW_LAST_FRAME`: the last) of a BVH clip in memory of
// the in-betweener's skeleton, in that clip's world coordinates.
//
// Errors: as `pw_inbetweener_set_target`, plus `PW_STATUS_BVH` and `PW_STATUS_SKELETON`.
//
// # Safety
// `inbetweener` a live handle; `bvh` valid for `bvh_len` bytes.
PwStatus pw_inbetweener_set_target_bvh(PwInbetweener *inbetweener, size_t character, const uint8_t *bvh, size_t bvh_len, size_t frame);

// `pw_inbetweener_set_target_bvh` from the BVH file at `path` (UTF-8).
//
// # Safety
// `inbetweener` a live handle; `path` a NUL-terminated string.
PwStatus pw_inbetweener_set_target_bvh_file(PwInbetweener *inbetweener, size_t character, const char *path, size_t frame);

// The style of `character`: `pw_model_style_frames` poses from row `start` of `frames` rows (as in
// `pw_inbetweener_set_context`) of a clip in the style to imitate.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (a non-finite value, too few rows from
// `start`, no such character).
//
// # Safety
// `inbetweener` a live handle; `poses` valid for `frames * pw_inbetweener_pose_len` doubles.
PwStatus pw_inbetweener_set_style(PwInbetweener *inbetweener, size_t character, const double *poses, size_t frames, size_t start);

// The style of `character` from a BVH clip in memory of the in-betweener's skeleton: `pw_model_style_frames`
// frames from `start`.
//
// Errors: as `pw_inbetweener_set_style`, plus `PW_STATUS_BVH` and `PW_STATUS_SKELETON`.
//
// # Safety
// `inbetweener` a live handle; `bvh` valid for `bvh_len` bytes.
PwStatus pw_inbetweener_set_style_bvh(PwInbetweener *inbetweener, size_t character, const uint8_t *bvh, size_t bvh_len, size_t start);

// `pw_inbetweener_set_style_bvh` from the BVH file at `path` (UTF-8).
//
// # Safety
// `inbetweener` a live handle; `path` a NUL-terminated string.
PwStatus pw_inbetweener_set_style_bvh_file(PwInbetweener *inbetweener, size_t character, const char *path, size_t start);

// Style swap of `character`: body part `part` (a name from `pw_model_part_name`) takes its style from
// `pw_model_style_frames` frames from `start` of this BVH clip (in memory) instead of the style clip. A
// second swap of the same part replaces the first.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT`, `PW_STATUS_UNKNOWN_PART`, `PW_STATUS_BVH`,
// `PW_STATUS_SKELETON`. Too short a clip is reported by `pw_inbetweener_start`.
//
// # Safety
// `inbetweener` a live handle; `part` a NUL-terminated string; `bvh` valid for `bvh_len` bytes.
PwStatus pw_inbetweener_set_style_swap_bvh(PwInbetweener *inbetweener, size_t character, const char *part, const uint8_t *bvh, size_t bvh_len, size_t start);

// `pw_inbetweener_set_style_swap_bvh` from the BVH file at `path` (UTF-8).
//
// # Safety
// `inbetweener` a live handle; `part` and `path` NUL-terminated strings.
PwStatus pw_inbetweener_set_style_swap_bvh_file(PwInbetweener *inbetweener, size_t character, const char *part, const char *path, size_t start);

// Removes every style swap of `character`.
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_clear_style_swaps(PwInbetweener *inbetweener, size_t character);

// Edit of body part `part` of `character`: its phase amplitude (the size of its motion) is scaled by
// `amplitude` and its phase frequency (the speed of its cycles) by `frequency`; 1 and 1 leave it as the model
// generates it (e.g. 2.5 and 1 for the paper's exaggerated arms). Applies from the next step of a running
// transition, and to every later `pw_inbetweener_start`.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (a scale that is not a finite number from
// 0 to 10, no such character), `PW_STATUS_UNKNOWN_PART`.
//
// # Safety
// `inbetweener` a live handle; `part` a NUL-terminated string.
PwStatus pw_inbetweener_set_edit(PwInbetweener *inbetweener, size_t character, const char *part, double amplitude, double frequency);

// Removes every edit of `character` (from the next step of a running transition on).
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_clear_edits(PwInbetweener *inbetweener, size_t character);

// The seed of `character`'s latent noise: 0 (the default) is the model's mean behaviour; any other value
// draws the noise from that seed, so one seed always gives the same frames, bit for bit.
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_set_seed(PwInbetweener *inbetweener, size_t character, uint64_t seed);

// What runs on `character`'s frames, in the library's list form (`phasewise::api::Corrections::parse`):
// `"none"` (the network alone) or names joined by `+`, from `no-ik`, `pelvis`, `steer`, `track`, `land`,
// `foot-lock` (e.g. `"track+land"`; steering and tracking at their default settings). It replaces every
// correction of the character, including what the single setters below set, and takes effect at the next
// `pw_inbetweener_start`. Until it is called a character has the library's default corrections. `land`
// applies in `pw_inbetweener_run` (the warp needs the whole transition); `pw_inbetweener_step` returns the
// frames unwarped.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (an unknown or repeated name; the message
// lists the valid ones; nothing is changed).
//
// # Safety
// `inbetweener` a live handle; `list` NULL or a NUL-terminated UTF-8 string.
PwStatus pw_inbetweener_set_corrections(PwInbetweener *inbetweener, size_t character, const char *list);

// Whether `character`'s feet are pinned where they touch the ground (`enabled` non-zero; 0, the default,
// gives the network's frames): the `foot-lock` correction alone (`pw_inbetweener_set_corrections`). A
// post-process by two-bone leg IK, faded out over the last 5 frames so the last frame still lands on the
// target; it takes effect at the next `pw_inbetweener_start`.
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_set_foot_lock(PwInbetweener *inbetweener, size_t character, int32_t enabled);

// Steer `character`'s root toward its target while the transition runs (the `steer` correction with its
// clamp set; `phasewise::api::steering`): after
// each frame the root's predicted miss at the last frame is spread over the frames left, at most
// `max_cm_per_frame` cm per frame (1 is the evaluated setting). 0, the default, turns steering off: the
// root's path is the network's. A negative or non-finite value is an invalid argument. It takes effect at
// the next `pw_inbetweener_start`.
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_set_steering(PwInbetweener *inbetweener, size_t character, float max_cm_per_frame);

// Whether `character`'s root is kept on the straight line from its last context frame to its target
// (`enabled` non-zero: the `track` correction, `phasewise::api::steering::Tracking` at its default
// setting): each frame the root is
// pulled a quarter of the way onto the line, at most 3 cm, and its mean height over the last 30 frames
// follows the line's, while the body stays the network's. Both scale with the transition's length: nothing
// up to 40 frames, fully from 120, where the network's own path strays (`docs/EVALUATION.md`). On by
// default (the default corrections, `track+land`); 0 turns it off. It takes effect at the next
// `pw_inbetweener_start`.
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_set_tracking(PwInbetweener *inbetweener, size_t character, int32_t enabled);

// Whether `character`'s pelvis rotation is rebuilt from the spine's (`enabled` non-zero: the `pelvis`
// correction; 0, the default,
// gives the network's hip rotation, which is about 30 degrees off at the first frame on the shipped model).
// It damps a leg frequency edit's effect on the knees, so it is off by default (`docs/API.md`, The pelvis).
// It takes effect at the next `pw_inbetweener_start`.
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_set_pelvis_from_spine(PwInbetweener *inbetweener, size_t character, int32_t enabled);

// Whether `character`'s edits are isolated (`isolated` non-zero, the default): the parts not edited keep
// exactly the motion they would have without the edits, at the cost of a second sampler step per frame
// while an edit is on. 0 gives the paper's single chain, where an edited part's phases drive the whole body
// and other parts may respond too. Like the edits, it applies from the next step of a running transition.
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_set_edit_isolation(PwInbetweener *inbetweener, size_t character, int32_t isolated);

// The number of frames every character's transition generates (1 to 10000; the model was trained on 20 to
// 40 at 30 fps). The last generated frame lands on the target.
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_set_length(PwInbetweener *inbetweener, size_t frames);

// Starts a transition for every character from the current settings (replacing a running one). Every
// character needs a context, a target and a style, and the in-betweener a length.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_STATE` (a setting is missing), and what the settings
// together can get wrong, naming the character: `PW_STATUS_SKELETON`, `PW_STATUS_INVALID_ARGUMENT` (a clip at
// another frame rate, a style swap clip too short, ...). After an error no transition is running.
//
// # Safety
// `inbetweener` a live handle.
PwStatus pw_inbetweener_start(PwInbetweener *inbetweener);

// Generates the next frame of every character into `out`: character 0's pose, then character 1's, ...
// (`pw_inbetweener_characters` x `pw_inbetweener_pose_len` doubles, each pose one BVH motion line of the
// skeleton). Returns `PW_STATUS_OK` for a frame, and `PW_STATUS_DONE` (writing nothing) once the transition
// has generated all its frames; the last frame lands on the target.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_STATE` (no transition started), `PW_STATUS_BUFFER_TOO_SMALL`
// (`out_len` is less than a step writes; nothing is written and the transition does not advance).
//
// # Safety
// `inbetweener` a live handle; `out` valid for `out_len` writable doubles.
PwStatus pw_inbetweener_step(PwInbetweener *inbetweener, double *out, size_t out_len);

// Generates every remaining frame of every character at once, each with its corrections: a character whose
// corrections include `land` is warped so that its last frame is its target keyframe exactly (the network's
// miss at the last frame spread over the frames by a smoothstep, none at the context), the others are as
// `pw_inbetweener_step` would give them. Writes `pw_inbetweener_frames_left` x `pw_inbetweener_characters` x
// `pw_inbetweener_pose_len` doubles into `out`, frame-major (frame 0 of characters 0, 1, ..., then frame
// 1, ...); the transition is then done. Frames already taken with `pw_inbetweener_step` are not changed: the
// warp spreads over the remaining ones. Returns `PW_STATUS_OK`, or `PW_STATUS_DONE` (writing nothing) when no
// frame is left.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_STATE` (no transition started), `PW_STATUS_BUFFER_TOO_SMALL`
// (`out_len` is less than the frames left need; nothing is written and the transition does not advance).
//
// # Safety
// `inbetweener` a live handle; `out` valid for `out_len` writable doubles.
PwStatus pw_inbetweener_run(PwInbetweener *inbetweener, double *out, size_t out_len);

// `pw_inbetweener_run` with every character landed, whatever its corrections say (kept for callers written
// before `pw_inbetweener_set_corrections`; the one way is the `land` correction and `pw_inbetweener_run`).
// Generates every remaining frame of every character at once, warped so that each character's last frame is
// its target keyframe exactly (the network's miss at the last frame, root and every joint, spread over the
// frames by a smoothstep, none at the context: a post-process that needs the whole transition). Writes
// `pw_inbetweener_frames_left` x `pw_inbetweener_characters` x `pw_inbetweener_pose_len` doubles into `out`,
// frame-major (frame 0 of characters 0, 1, ..., then frame 1, ...); the transition is then done. Frames
// already taken with `pw_inbetweener_step` are not changed: the warp spreads over the remaining ones.
// Returns `PW_STATUS_OK`, or `PW_STATUS_DONE` (writing nothing) when no frame is left.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_STATE` (no transition started), `PW_STATUS_BUFFER_TOO_SMALL`
// (`out_len` is less than the frames left need; nothing is written and the transition does not advance).
//
// # Safety
// `inbetweener` a live handle; `out` valid for `out_len` writable doubles.
PwStatus pw_inbetweener_run_landed(PwInbetweener *inbetweener, double *out, size_t out_len);

// Loads and validates the model bundle in the folder `dir` (UTF-8 path) into `*out_model`.
//
// Errors: `PW_STATUS_NULL_ARGUMENT`, `PW_STATUS_INVALID_ARGUMENT` (not UTF-8), `PW_STATUS_IO` (a file cannot be
// read), `PW_STATUS_MODEL` (not a bundle, a damaged or mismatched file). On error `*out_model` is NULL and the
// message is in `err` (`err_cap` bytes, NUL-terminated, cut to fit; may be NULL); on success `err` holds "".
//
// # Safety
// `dir` must be a NUL-terminated string; `out_model` must point to a writable `PwModel*`; `err`, when not NULL,
// to `err_cap` writable bytes.
PwStatus pw_model_load(const char *dir, PwModel **out_model, char *err, size_t err_cap);

// Loads and validates a model bundle from the bytes of its five files (`PwBundleBytes`) into `*out_model`:
// for engines that pack their assets. The bytes are copied; the caller may free them after the call.
//
// Errors and messages as `pw_model_load` (a damaged or mismatched file is `PW_STATUS_MODEL`).
//
// # Safety
// `bytes` must point to a `PwBundleBytes` whose pointers are valid for their lengths; `out_model` and `err`
// as in `pw_model_load`.
PwStatus pw_model_load_memory(const struct PwBundleBytes *bytes, PwModel **out_model, char *err, size_t err_cap);

// Frees a model. NULL is ignored. In-betweeners made from it keep working (they hold their own reference);
// the memory goes with the last of them. Freeing twice, or using `model` after this, is undefined behaviour.
//
// # Safety
// `model` must be NULL or a live handle from `pw_model_load*`.
void pw_model_free(PwModel *model);

// The bundle's name, e.g. `"phasewise-2part"` (valid while the model lives; NULL for a NULL model).
//
// # Safety
// `model` must be NULL or a live handle.
const char *pw_model_name(const PwModel *model);

// The number of body parts edits and style swaps can name (0 for a NULL model).
//
// # Safety
// `model` must be NULL or a live handle.
size_t pw_model_part_count(const PwModel *model);

// The name of body part `index` (0-based, in the model's order), e.g. `"arms"`; NULL when `index` is out of
// range. Valid while the model lives; do not free it.
//
// # Safety
// `model` must be NULL or a live handle.
const char *pw_model_part_name(const PwModel *model, size_t index);

// The frame rate the model runs at (frames per second; 0 for a NULL model). Context, target and style poses
// are taken to be this far apart, and BVH clips must be at this rate.
//
// # Safety
// `model` must be NULL or a live handle.
double pw_model_fps(const PwModel *model);

// The fewest context poses a character needs (the last of them is the last context frame; 0 for a NULL
// model). More are welcome: the phases of the context are read from up to 30 poses before it.
//
// # Safety
// `model` must be NULL or a live handle.
size_t pw_model_context_frames(const PwModel *model);

// The number of poses of a style clip the style encoder reads from its start frame (0 for a NULL model).
//
// # Safety
// `model` must be NULL or a live handle.
size_t pw_model_style_frames(const PwModel *model);

#ifdef __cplusplus
}  // extern "C"
#endif  // __cplusplus

#endif  /* PHASEWISE_H */
