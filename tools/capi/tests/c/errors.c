/* C-side tests of the API's error paths: every bad input gets its status and a message that says what is
 * wrong, nothing crashes, and a failed call leaves the handle usable. Run by tests/c_errors.rs as
 *   errors BUNDLE_DIR DAMAGED_BUNDLE_DIR CLIPS_DIR OTHER_RIG.bvh
 * (a valid bundle for the dataset-2 sample clips' skeleton, a copy with one weight byte flipped, the sample
 * clips, and a BVH of a rig that does not fit the model's profile). */
#include <math.h>

#include "phasewise.h"

#include "check.h"

static const char *bundle_dir, *damaged_dir, *clips_dir, *other_rig;

static char *path_in(const char *dir, const char *file) {
    static char buf[8][1024];
    static int next = 0;
    char *p = buf[next++ % 8];
    snprintf(p, sizeof buf[0], "%s/%s", dir, file);
    return p;
}

static unsigned char *must_read(const char *path, size_t *len) {
    unsigned char *b = read_file(path, len);
    if (b == NULL) {
        fprintf(stderr, "cannot read the test input %s\n", path);
        exit(2);
    }
    return b;
}

static void helpers(void) {
    char err[512];
    size_t n = 0, walk_len = 0;
    PwStatus s;
    unsigned char *walk = must_read(path_in(clips_dir, "dataset-2_walk_normal_013.bvh"), &walk_len);

    CHECK(strcmp(pw_version(), "") != 0, "a version");
    CHECK(strcmp(pw_status_describe(PW_STATUS_OK), "ok") == 0, "ok");
    CHECK(strstr(pw_status_describe(12345), "unknown") != NULL, "an unknown code is described, not a crash");

    s = pw_bvh_channel_count(walk, walk_len, &n, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_OK, err, "");
    CHECK(n > 0 && err[0] == 0, "channels %zu, message `%s`", n, err);
    s = pw_bvh_channel_count(NULL, 10, &n, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, err, "bvh");
    s = pw_bvh_channel_count(walk, walk_len, NULL, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, err, "out_channels");
    /* A wrapped negative length is refused, not read. */
    s = pw_bvh_channel_count(walk, (size_t)-1, &n, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, err, "plausible");
    /* Half a file: malformed BVH. */
    s = pw_bvh_channel_count(walk, walk_len / 2, &n, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_BVH, err, "bvh");
    s = pw_bvh_channel_count((const unsigned char *)"garbage", 7, &n, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_BVH, err, NULL);
    /* No error buffer at all is allowed. */
    s = pw_bvh_channel_count((const unsigned char *)"garbage", 7, &n, NULL, 0);
    CHECK_STATUS(s, PW_STATUS_BVH, NULL, NULL);
    /* A tiny buffer gets a truncated, NUL-terminated message and nothing written past it. */
    {
        char small[8];
        memset(small, 'x', sizeof small);
        s = pw_bvh_channel_count(NULL, 1, &n, small, 5);
        CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, NULL, NULL);
        CHECK(strlen(small) == 4 && small[5] == 'x', "truncated to `%s`", small);
    }
    free(walk);
}

/* Loading: bad paths, damaged bundles, bad memory, and what a failed load leaves behind. */
static PwModel *models(void) {
    char err[1024];
    PwModel *m = (PwModel *)&err; /* a stale value the failed calls must clear */
    PwModel *mem = NULL;
    PwStatus s;
    PwBundleBytes b;
    size_t lens[5];
    unsigned char *bytes[5];
    const char *files[5] = {"model.toml", "profile.toml", "pae.safetensors", "moe.safetensors", "sampler.safetensors"};
    int i;

    s = pw_model_load(path_in(bundle_dir, "no-such-folder"), &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_IO, err, "not a model bundle");
    CHECK(m == NULL, "a failed load sets *out_model to NULL");
    s = pw_model_load(NULL, &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, err, "dir");
    s = pw_model_load(bundle_dir, NULL, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, err, "out_model");
    s = pw_model_load("\xff\xfe", &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, err, "UTF-8");
    /* One flipped byte in a weight file: the manifest's digest catches it. */
    s = pw_model_load(damaged_dir, &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_MODEL, err, "sampler.safetensors");
    CHECK(m == NULL, "no handle from a damaged bundle");

    /* From memory: the same five files. */
    for (i = 0; i < 5; i++) bytes[i] = must_read(path_in(bundle_dir, files[i]), &lens[i]);
    b.model_toml = bytes[0];
    b.model_toml_len = lens[0];
    b.profile_toml = bytes[1];
    b.profile_toml_len = lens[1];
    b.pae = bytes[2];
    b.pae_len = lens[2];
    b.moe = bytes[3];
    b.moe_len = lens[3];
    b.sampler = bytes[4];
    b.sampler_len = lens[4];
    s = pw_model_load_memory(NULL, &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, err, "bytes");
    b.pae = NULL;
    s = pw_model_load_memory(&b, &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, err, "bytes->pae");
    b.pae = bytes[2];
    bytes[2][lens[2] / 2] ^= 0x40;
    s = pw_model_load_memory(&b, &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_MODEL, err, "pae.safetensors");
    bytes[2][lens[2] / 2] ^= 0x40;
    b.model_toml_len = lens[0] / 3;
    s = pw_model_load_memory(&b, &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_MODEL, err, "model.toml");
    b.model_toml_len = lens[0];
    b.sampler_len = 0;
    s = pw_model_load_memory(&b, &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_MODEL, err, NULL);
    b.sampler_len = lens[4];
    s = pw_model_load_memory(&b, &mem, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_OK, err, "");
    for (i = 0; i < 5; i++) free(bytes[i]); /* the library copied what it keeps */

    s = pw_model_load(bundle_dir, &m, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_OK, err, "");
    CHECK(m != NULL && err[0] == 0, "a model and an empty message");
    CHECK(mem != NULL && pw_model_part_count(mem) == pw_model_part_count(m) &&
              strcmp(pw_model_part_name(mem, 0), pw_model_part_name(m, 0)) == 0,
          "the memory-loaded model is the same bundle");
    CHECK(pw_model_part_name(m, 99) == NULL, "a part index out of range is NULL");
    CHECK(pw_model_part_count(NULL) == 0 && pw_model_fps(NULL) == 0.0 && pw_model_name(NULL) == NULL,
          "queries on NULL are harmless");
    CHECK(pw_model_fps(m) == 30.0 && pw_model_context_frames(m) == 10 && pw_model_style_frames(m) == 120,
          "fps %g, context %zu, style %zu", pw_model_fps(m), pw_model_context_frames(m), pw_model_style_frames(m));
    pw_model_free(mem);
    pw_model_free(NULL);
    return m;
}

static PwInbetweener *make(PwModel *m, size_t characters) {
    char err[1024];
    PwInbetweener *ib = NULL;
    PwStatus s = pw_inbetweener_new_file(m, path_in(clips_dir, "dataset-2_walk_normal_013.bvh"), characters, &ib, err,
                                         sizeof err);
    CHECK_STATUS(s, PW_STATUS_OK, err, "");
    if (ib == NULL) exit(1);
    return ib;
}

/* Creating in-betweeners: wrong rigs, bad counts, handles of the wrong kind. */
static void creation(PwModel *m) {
    char err[1024];
    PwInbetweener *ib = (PwInbetweener *)&err;
    PwStatus s;
    size_t len = 0;
    unsigned char *walk = must_read(path_in(clips_dir, "dataset-2_walk_normal_013.bvh"), &len);

    s = pw_inbetweener_new_file(m, other_rig, 1, &ib, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_SKELETON, err, "profile");
    CHECK(ib == NULL, "a failed creation sets *out to NULL");
    s = pw_inbetweener_new_file(m, path_in(clips_dir, "missing.bvh"), 1, &ib, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_IO, err, "missing.bvh");
    s = pw_inbetweener_new(m, walk, len / 3, 1, &ib, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_BVH, err, NULL);
    s = pw_inbetweener_new(m, walk, len, 0, &ib, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, err, "characters");
    s = pw_inbetweener_new(m, walk, len, (size_t)PW_MAX_CHARACTERS + 1, &ib, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, err, "characters");
    s = pw_inbetweener_new(NULL, walk, len, 1, &ib, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, err, "model");
    s = pw_inbetweener_new(m, walk, len, 1, NULL, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, err, "out_inbetweener");
    /* A model handle where an in-betweener belongs (and back) is recognised, not read as the other kind. */
    s = pw_inbetweener_set_length((PwInbetweener *)m, 5);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, NULL, NULL);
    s = pw_inbetweener_set_length(NULL, 5);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, NULL, NULL);
    CHECK(strstr(pw_inbetweener_last_error(NULL), "not a live") != NULL, "last_error(NULL) explains itself");
    CHECK(pw_inbetweener_pose_len(NULL) == 0 && pw_inbetweener_characters(NULL) == 0, "queries on NULL are harmless");
    s = pw_inbetweener_new(m, walk, len, 3, &ib, err, sizeof err);
    CHECK_STATUS(s, PW_STATUS_OK, err, "");
    CHECK(pw_inbetweener_characters(ib) == 3, "3 characters");
    CHECK(pw_model_part_count((const PwModel *)ib) == 0, "an in-betweener is not taken for a model");
    pw_inbetweener_free(ib);
    pw_inbetweener_free(NULL);
    free(walk);
}

/* Rows of the walk (as the example parses them). */
static double *walk_rows(size_t channels, size_t *frames) {
    size_t len = 0, count = 0;
    unsigned char *text = must_read(path_in(clips_dir, "dataset-2_walk_normal_013.bvh"), &len);
    char *p = strchr(strstr((char *)text, "Frame Time:"), '\n'), *end;
    double *v = (double *)malloc(len * sizeof(double));
    for (;;) {
        double x = strtod(p, &end);
        if (end == p) break;
        v[count++] = x;
        p = end;
    }
    free(text);
    *frames = count / channels;
    return v;
}

static void setters(PwModel *m) {
    PwInbetweener *ib = make(m, 2);
    size_t nc = pw_inbetweener_pose_len(ib), frames = 0, len = 0;
    double *rows = walk_rows(nc, &frames);
    const char *walk = path_in(clips_dir, "dataset-2_walk_normal_013.bvh");
    const char *run = path_in(clips_dir, "dataset-2_run_normal_001.bvh");
    unsigned char *walk_bytes = must_read(walk, &len);
    PwStatus s;
    double saved;

    CHECK(nc > 0 && frames > 150, "%zu channels, %zu frames", nc, frames);
    /* No such character. */
    s = pw_inbetweener_set_context(ib, 5, rows, 20);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "character 5 does not exist");
    /* Non-finite poses, named by frame and channel. */
    saved = rows[3 * nc + 17];
    rows[3 * nc + 17] = NAN;
    s = pw_inbetweener_set_context(ib, 0, rows, 20);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "frame 3, channel 17");
    rows[3 * nc + 17] = INFINITY;
    s = pw_inbetweener_set_target(ib, 0, rows, 5);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "inf");
    rows[3 * nc + 17] = saved;
    /* A success clears the message. */
    s = pw_inbetweener_set_context(ib, 0, rows, 20);
    CHECK_STATUS(s, PW_STATUS_OK, pw_inbetweener_last_error(ib), "");
    CHECK(pw_inbetweener_last_error(ib)[0] == 0, "empty after a success");
    /* Too little context, no rows, NULL rows. */
    s = pw_inbetweener_set_context(ib, 0, rows, 5);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "at least 10");
    s = pw_inbetweener_set_context(ib, 0, NULL, 20);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, pw_inbetweener_last_error(ib), "poses");
    s = pw_inbetweener_set_target(ib, 0, rows, 0);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "frames is 0");
    s = pw_inbetweener_set_context(ib, 0, rows, (size_t)-1);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "plausible");
    /* BVH inputs: another skeleton (the dataset-1 rig), damaged bytes, frames past the end, a missing file. */
    s = pw_inbetweener_set_context_bvh_file(ib, 0, path_in(clips_dir, "dataset-1_walk_normal_001.bvh"), 50);
    CHECK_STATUS(s, PW_STATUS_SKELETON, pw_inbetweener_last_error(ib), "not of the in-betweener's skeleton");
    s = pw_inbetweener_set_context_bvh(ib, 0, walk_bytes, len - 40, PW_LAST_FRAME);
    CHECK_STATUS(s, PW_STATUS_BVH, pw_inbetweener_last_error(ib), NULL);
    s = pw_inbetweener_set_target_bvh_file(ib, 0, run, 5000);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "past the clip's end");
    s = pw_inbetweener_set_target_bvh_file(ib, 0, path_in(clips_dir, "nope.bvh"), 0);
    CHECK_STATUS(s, PW_STATUS_IO, pw_inbetweener_last_error(ib), "nope.bvh");
    s = pw_inbetweener_set_context_bvh(ib, 1, walk_bytes, len, 3);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "at least 10");
    /* Styles shorter than the style encoder reads (the run has 68 frames, the model reads 120). */
    s = pw_inbetweener_set_style_bvh_file(ib, 0, run, 0);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "120");
    s = pw_inbetweener_set_style(ib, 0, rows, frames, frames - 60);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "earlier start");
    /* Edits and swaps by part name. */
    s = pw_inbetweener_set_edit(ib, 0, "tail", 2.0, 1.0);
    CHECK_STATUS(s, PW_STATUS_UNKNOWN_PART, pw_inbetweener_last_error(ib), "arms");
    s = pw_inbetweener_set_edit(ib, 0, "arms", NAN, 1.0);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "amplitude");
    s = pw_inbetweener_set_edit(ib, 0, "arms", 1.0, -2.0);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "frequency");
    s = pw_inbetweener_set_edit(ib, 0, "arms", 1e300, 1.0);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "amplitude");
    s = pw_inbetweener_set_edit(ib, 0, "arms", 1.0, 11.0);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "from 0 to 10");
    s = pw_inbetweener_set_edit(ib, 0, NULL, 1.0, 1.0);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, pw_inbetweener_last_error(ib), "part");
    s = pw_inbetweener_set_edit(ib, 0, "\xc3\x28", 1.0, 1.0);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "UTF-8");
    s = pw_inbetweener_set_style_swap_bvh_file(ib, 0, "wings", walk, 0);
    CHECK_STATUS(s, PW_STATUS_UNKNOWN_PART, pw_inbetweener_last_error(ib), "wings");
    s = pw_inbetweener_set_length(ib, 0);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "length");
    s = pw_inbetweener_set_length(ib, 1000000);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "10000");
    pw_inbetweener_free(ib);
    free(rows);
    free(walk_bytes);
}

/* Call order, buffers, the end of a transition, restarts, and a model freed before its in-betweener. */
static void lifecycle(PwModel *m) {
    PwInbetweener *ib = make(m, 2), *other = make(m, 1);
    size_t nc = pw_inbetweener_pose_len(ib), frames = 0, n, len = 0;
    double *rows = walk_rows(nc, &frames);
    double *out = (double *)malloc(2 * nc * sizeof(double));
    const char *walk = path_in(clips_dir, "dataset-2_walk_normal_013.bvh");
    const char *run = path_in(clips_dir, "dataset-2_run_normal_001.bvh");
    unsigned char *walk60;
    char *ft;
    PwStatus s;

    s = pw_inbetweener_step(ib, out, 2 * nc);
    CHECK_STATUS(s, PW_STATUS_STATE, pw_inbetweener_last_error(ib), "pw_inbetweener_start");
    s = pw_inbetweener_start(ib);
    CHECK_STATUS(s, PW_STATUS_STATE, pw_inbetweener_last_error(ib), "length");
    CHECK(pw_inbetweener_set_length(ib, 6) == PW_STATUS_OK, "length");
    s = pw_inbetweener_start(ib);
    CHECK_STATUS(s, PW_STATUS_STATE, pw_inbetweener_last_error(ib), "character 0 has no context");
    for (n = 0; n < 2; n++) {
        CHECK(pw_inbetweener_set_context(ib, n, rows + 20 * nc, 40) == PW_STATUS_OK, "%s", pw_inbetweener_last_error(ib));
        CHECK(pw_inbetweener_set_target_bvh_file(ib, n, run, 30) == PW_STATUS_OK, "%s", pw_inbetweener_last_error(ib));
    }
    CHECK(pw_inbetweener_set_style_bvh_file(ib, 0, walk, 0) == PW_STATUS_OK, "%s", pw_inbetweener_last_error(ib));
    s = pw_inbetweener_start(ib);
    CHECK_STATUS(s, PW_STATUS_STATE, pw_inbetweener_last_error(ib), "character 1 has no style");
    /* A style clip at another frame rate (the walk's bytes claiming 60 fps) is refused at start, by name. */
    walk60 = must_read(walk, &len);
    ft = strstr((char *)walk60, "0.0333333");
    CHECK(ft != NULL, "the walk's frame time");
    if (ft != NULL) memcpy(ft, "0.0166667", 9);
    CHECK(pw_inbetweener_set_style_bvh(ib, 1, walk60, len, 0) == PW_STATUS_OK, "%s", pw_inbetweener_last_error(ib));
    s = pw_inbetweener_start(ib);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "character 1");
    CHECK(pw_inbetweener_frames_left(ib) == 0, "no transition after a failed start");
    CHECK(pw_inbetweener_set_style_bvh_file(ib, 1, walk, 10) == PW_STATUS_OK, "%s", pw_inbetweener_last_error(ib));
    /* A swap clip too short is found at start. */
    CHECK(pw_inbetweener_set_style_swap_bvh_file(ib, 1, "arms", run, 0) == PW_STATUS_OK, "%s",
          pw_inbetweener_last_error(ib));
    s = pw_inbetweener_start(ib);
    CHECK_STATUS(s, PW_STATUS_INVALID_ARGUMENT, pw_inbetweener_last_error(ib), "character 1");
    CHECK(pw_inbetweener_clear_style_swaps(ib, 1) == PW_STATUS_OK, "clear swaps");
    s = pw_inbetweener_start(ib);
    CHECK_STATUS(s, PW_STATUS_OK, pw_inbetweener_last_error(ib), "");
    CHECK(pw_inbetweener_frames_left(ib) == 6, "6 frames to go, not %zu", pw_inbetweener_frames_left(ib));

    /* Buffers: too small (nothing written, nothing advanced), NULL. */
    out[0] = 12345.0;
    s = pw_inbetweener_step(ib, out, 2 * nc - 1);
    CHECK_STATUS(s, PW_STATUS_BUFFER_TOO_SMALL, pw_inbetweener_last_error(ib), "pw_inbetweener_pose_len");
    CHECK(out[0] == 12345.0 && pw_inbetweener_frames_left(ib) == 6, "untouched and not advanced");
    s = pw_inbetweener_step(ib, NULL, 2 * nc);
    CHECK_STATUS(s, PW_STATUS_NULL_ARGUMENT, pw_inbetweener_last_error(ib), "out");
    /* Errors stay with their handle: the other in-betweener's message is untouched. */
    CHECK(pw_inbetweener_set_length(other, 3) == PW_STATUS_OK, "other");
    s = pw_inbetweener_step(ib, out, 0);
    CHECK_STATUS(s, PW_STATUS_BUFFER_TOO_SMALL, NULL, NULL);
    CHECK(pw_inbetweener_last_error(other)[0] == 0, "the other handle's message is its own: `%s`",
          pw_inbetweener_last_error(other));

    /* The model may go first: the in-betweener holds its own reference. */
    pw_model_free(m);
    for (n = 0; n < 6; n++) {
        s = pw_inbetweener_step(ib, out, 2 * nc);
        CHECK_STATUS(s, PW_STATUS_OK, pw_inbetweener_last_error(ib), "");
        CHECK(isfinite(out[0]) && isfinite(out[2 * nc - 1]), "finite poses");
        /* An edit of a running transition. */
        if (n == 2) CHECK(pw_inbetweener_set_edit(ib, 1, "arms", 0.5, 2.0) == PW_STATUS_OK, "online edit");
    }
    CHECK(pw_inbetweener_frames_left(ib) == 0, "done");
    s = pw_inbetweener_step(ib, out, 2 * nc);
    CHECK_STATUS(s, PW_STATUS_DONE, pw_inbetweener_last_error(ib), "");
    s = pw_inbetweener_step(ib, out, 2 * nc);
    CHECK_STATUS(s, PW_STATUS_DONE, pw_inbetweener_last_error(ib), "");
    /* A restart replays from the settings. */
    s = pw_inbetweener_start(ib);
    CHECK_STATUS(s, PW_STATUS_OK, pw_inbetweener_last_error(ib), "");
    CHECK(pw_inbetweener_frames_left(ib) == 6, "restarted");
    pw_inbetweener_free(ib);
    pw_inbetweener_free(other);
    free(rows);
    free(out);
    free(walk60);
}

int main(int argc, char **argv) {
    PwModel *m;
    if (argc != 5) {
        fprintf(stderr, "usage: errors BUNDLE_DIR DAMAGED_BUNDLE_DIR CLIPS_DIR OTHER_RIG.bvh\n");
        return 2;
    }
    bundle_dir = argv[1];
    damaged_dir = argv[2];
    clips_dir = argv[3];
    other_rig = argv[4];
    helpers();
    m = models();
    if (m == NULL) return check_summary();
    creation(m);
    setters(m);
    lifecycle(m); /* frees the model */
    return check_summary();
}
