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
    // The call is out of order: `step` before `start`, `start` before every character has a context, a
    // target and a style, or a setting that cannot change once started.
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

#ifdef __cplusplus
}  // extern "C"
#endif  // __cplusplus

#endif  /* PHASEWISE_H */
