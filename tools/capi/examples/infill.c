/*
 * infill.c: in-between two characters with the phasewise C API, the way an engine would.
 *
 *   infill [BUNDLE_DIR [CLIPS_DIR [OUT_DIR]]]
 *
 * Defaults (run from the repository root): the shipped model bundle assets/models/phasewise-2part, the
 * sample clips in assets/clips, and out/capi/ for the results. Build it against the library (README.md in
 * tools/capi), e.g. from the repository root after `cargo build --release -p phasewise-capi`:
 *
 *   cc -std=c99 -Itools/capi/include tools/capi/examples/infill.c -Ltarget/release -lphasewise_capi \
 *      -Wl,-rpath,target/release -lm -o infill && ./infill
 *
 * Two characters of one skeleton, 30 frames each, from a walk (context) to a keyframe of a run (target):
 *  - character 0 is given its poses as numbers, as an engine holds them: the context is the 40 motion lines
 *    up to frame 100 of the walk, the target the run's frames 39 and 40 (the last is the keyframe, the one
 *    before gives its velocity). Its style comes from the left-hand wave clip, and its arms are edited: twice
 *    the phase amplitude from the start, then, from frame 15 on, normal amplitude at 1.5 times the frequency.
 *  - character 1 gets the same walk and run through the BVH-file convenience calls, the walk as its style,
 *    its arms' style from the right-hand wave clip (a style swap), and seed 7 for its latent noise.
 * Each character's context and generated frames are written as OUT_DIR/infill_<character>.bvh (the walk's
 * own hierarchy, then the motion lines the library wrote into the caller's buffer).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "phasewise.h"

#define CHARACTERS 2
#define LENGTH 30
#define CONTEXT_LAST 100 /* the walk's last context frame */
#define CONTEXT_ROWS 40  /* rows handed to character 0: the 10 context frames and 30 before them */
#define TARGET_FRAME 40  /* the run's keyframe */
#define EDIT_CHANGE_AT 15

static const char *WALK = "dataset-2_walk_normal_013.bvh";
static const char *RUN = "dataset-2_run_normal_001.bvh";
static const char *WAVE_LEFT = "dataset-2_wave-left-hand_normal_001.bvh";
static const char *WAVE_RIGHT = "dataset-2_wave-right-hand_normal_001.bvh";

/* A BVH file read whole, with its motion lines parsed into numbers. */
typedef struct {
    char *text;
    size_t len;
    size_t hierarchy_len; /* bytes before "MOTION" */
    double *values;       /* frames x channels */
    size_t frames;
} Clip;

static void die(const char *what, const char *detail) {
    fprintf(stderr, "infill: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    exit(1);
}

/* `PwStatus` checks: on an error, print the call, the status and the library's message, and exit. */
static void check(PwStatus s, const char *call, const char *message) {
    if (s != PW_STATUS_OK) {
        fprintf(stderr, "infill: %s: %s (status %d): %s\n", call, pw_status_describe(s), (int)s, message);
        exit(1);
    }
}

static char *join(const char *dir, const char *file) {
    size_t n = strlen(dir) + strlen(file) + 2;
    char *p = (char *)malloc(n);
    if (p == NULL) die("out of memory", NULL);
    snprintf(p, n, "%s/%s", dir, file);
    return p;
}

/* Reads a BVH file and parses its motion section as an engine's own loader would (whitespace-separated
 * numbers after the `Frame Time:` line); `channels` numbers make one frame. */
static Clip load_clip(const char *path, size_t channels) {
    Clip c;
    FILE *f = fopen(path, "rb");
    long n;
    char *p, *end;
    size_t count = 0, cap = 1024;
    memset(&c, 0, sizeof c);
    if (f == NULL) die("cannot open", path);
    if (fseek(f, 0, SEEK_END) != 0 || (n = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) die("cannot read", path);
    c.text = (char *)malloc((size_t)n + 1);
    if (c.text == NULL || fread(c.text, 1, (size_t)n, f) != (size_t)n) die("cannot read", path);
    fclose(f);
    c.text[n] = 0;
    c.len = (size_t)n;
    p = strstr(c.text, "MOTION");
    if (p == NULL) die("no MOTION section in", path);
    c.hierarchy_len = (size_t)(p - c.text);
    p = strstr(p, "Frame Time:");
    if (p == NULL || (p = strchr(p, '\n')) == NULL) die("no Frame Time line in", path);
    c.values = (double *)malloc(cap * sizeof(double));
    for (;;) {
        double v = strtod(p, &end);
        if (end == p) break;
        if (count == cap) {
            cap *= 2;
            c.values = (double *)realloc(c.values, cap * sizeof(double));
            if (c.values == NULL) die("out of memory", NULL);
        }
        c.values[count++] = v;
        p = end;
    }
    if (channels == 0 || count % channels != 0) die("the motion lines do not hold whole frames", path);
    c.frames = count / channels;
    return c;
}

/* Writes the walk's hierarchy, then `rows` motion lines of `channels` numbers. */
static void write_bvh(const char *path, const Clip *skeleton, const double *rows, size_t frames, size_t channels,
                      double fps) {
    size_t f, k;
    FILE *out = fopen(path, "w");
    if (out == NULL) die("cannot write", path);
    fwrite(skeleton->text, 1, skeleton->hierarchy_len, out);
    fprintf(out, "MOTION\nFrames: %zu\nFrame Time: %.7f\n", frames, 1.0 / fps);
    for (f = 0; f < frames; f++) {
        for (k = 0; k < channels; k++) {
            fprintf(out, k == 0 ? "%.10f" : " %.10f", rows[f * channels + k]);
        }
        fputc('\n', out);
    }
    if (fclose(out) != 0) die("cannot write", path);
}

int main(int argc, char **argv) {
    const char *bundle = argc > 1 ? argv[1] : "assets/models/phasewise-2part";
    const char *clips = argc > 2 ? argv[2] : "assets/clips";
    const char *out_dir = argc > 3 ? argv[3] : "out/capi";
    char err[1024];
    char *walk_path = join(clips, WALK), *run_path = join(clips, RUN);
    char *wave_left_path = join(clips, WAVE_LEFT), *wave_right_path = join(clips, WAVE_RIGHT);
    PwModel *model = NULL;
    PwInbetweener *ib = NULL;
    size_t channels, ctx_frames, c, i, frame;
    double *out, *written[CHARACTERS];
    Clip walk, run;
    FILE *probe;

    if (argc > 4) die("usage: infill [BUNDLE_DIR [CLIPS_DIR [OUT_DIR]]]", NULL);

    /* The model: loaded once, shareable by any number of in-betweeners and threads. */
    check(pw_model_load(bundle, &model, err, sizeof err), "pw_model_load", err);
    printf("model %s: %zu parts (", pw_model_name(model), pw_model_part_count(model));
    for (i = 0; i < pw_model_part_count(model); i++) printf(i ? ", %s" : "%s", pw_model_part_name(model, i));
    printf("), %.0f fps, %zu context frames\n", pw_model_fps(model), pw_model_context_frames(model));
    ctx_frames = pw_model_context_frames(model);

    /* The in-betweener: the skeleton of the walk, two characters. */
    check(pw_inbetweener_new_file(model, walk_path, CHARACTERS, &ib, err, sizeof err), "pw_inbetweener_new_file", err);
    channels = pw_inbetweener_pose_len(ib);
    walk = load_clip(walk_path, channels);
    run = load_clip(run_path, channels);
    if (walk.frames <= CONTEXT_LAST || run.frames <= TARGET_FRAME) die("the sample clips are shorter than expected", clips);
    printf("skeleton: %zu channels per pose; walk %zu frames, run %zu frames\n", channels, walk.frames, run.frames);

    /* Character 0: poses as numbers. */
    check(pw_inbetweener_set_context(ib, 0, walk.values + (CONTEXT_LAST + 1 - CONTEXT_ROWS) * channels, CONTEXT_ROWS),
          "pw_inbetweener_set_context", pw_inbetweener_last_error(ib));
    check(pw_inbetweener_set_target(ib, 0, run.values + (TARGET_FRAME - 1) * channels, 2), "pw_inbetweener_set_target",
          pw_inbetweener_last_error(ib));
    check(pw_inbetweener_set_style_bvh_file(ib, 0, wave_left_path, 0), "pw_inbetweener_set_style_bvh_file",
          pw_inbetweener_last_error(ib));
    check(pw_inbetweener_set_edit(ib, 0, "arms", 2.0, 1.0), "pw_inbetweener_set_edit", pw_inbetweener_last_error(ib));

    /* Character 1: the BVH-file conveniences, a style swap and a seed. */
    check(pw_inbetweener_set_context_bvh_file(ib, 1, walk_path, CONTEXT_LAST), "pw_inbetweener_set_context_bvh_file",
          pw_inbetweener_last_error(ib));
    check(pw_inbetweener_set_target_bvh_file(ib, 1, run_path, TARGET_FRAME), "pw_inbetweener_set_target_bvh_file",
          pw_inbetweener_last_error(ib));
    check(pw_inbetweener_set_style_bvh_file(ib, 1, walk_path, 0), "pw_inbetweener_set_style_bvh_file",
          pw_inbetweener_last_error(ib));
    check(pw_inbetweener_set_style_swap_bvh_file(ib, 1, "arms", wave_right_path, 0),
          "pw_inbetweener_set_style_swap_bvh_file", pw_inbetweener_last_error(ib));
    check(pw_inbetweener_set_seed(ib, 1, 7), "pw_inbetweener_set_seed", pw_inbetweener_last_error(ib));

    check(pw_inbetweener_set_length(ib, LENGTH), "pw_inbetweener_set_length", pw_inbetweener_last_error(ib));
    check(pw_inbetweener_start(ib), "pw_inbetweener_start", pw_inbetweener_last_error(ib));

    /* Each character's file: its 10 context frames (the walk's own numbers), then the generated ones. */
    out = (double *)malloc(CHARACTERS * channels * sizeof(double));
    for (c = 0; c < CHARACTERS; c++) {
        written[c] = (double *)malloc((ctx_frames + LENGTH) * channels * sizeof(double));
        if (written[c] == NULL) die("out of memory", NULL);
        memcpy(written[c], walk.values + (CONTEXT_LAST + 1 - ctx_frames) * channels, ctx_frames * channels * sizeof(double));
    }
    if (out == NULL) die("out of memory", NULL);
    for (frame = 0;; frame++) {
        PwStatus s;
        if (frame == EDIT_CHANGE_AT) {
            /* An online edit: from this frame on, character 0's arms swing at normal size, 1.5 times as often. */
            check(pw_inbetweener_set_edit(ib, 0, "arms", 1.0, 1.5), "pw_inbetweener_set_edit",
                  pw_inbetweener_last_error(ib));
        }
        s = pw_inbetweener_step(ib, out, CHARACTERS * channels);
        if (s == PW_STATUS_DONE) break;
        check(s, "pw_inbetweener_step", pw_inbetweener_last_error(ib));
        if (frame >= LENGTH) die("the transition did not end after its length", NULL);
        for (c = 0; c < CHARACTERS; c++) {
            memcpy(written[c] + (ctx_frames + frame) * channels, out + c * channels, channels * sizeof(double));
        }
    }
    if (frame != LENGTH) die("the transition ended early", NULL);

    /* The output folder must exist (this example does not create folders portably). */
    for (c = 0; c < CHARACTERS; c++) {
        char name[64];
        char *path;
        const double *last = written[c] + (ctx_frames + LENGTH - 1) * channels;
        const double *key = run.values + TARGET_FRAME * channels;
        snprintf(name, sizeof name, "infill_%zu.bvh", c);
        path = join(out_dir, name);
        probe = fopen(path, "w");
        if (probe == NULL) die("cannot write into the output folder (create it first)", out_dir);
        fclose(probe);
        write_bvh(path, &walk, written[c], ctx_frames + LENGTH, channels, pw_model_fps(model));
        /* Channels 6-8 are the hips' position in the sample clips' rig (after the static joint_Root's six). */
        printf("character %zu: %d frames -> %s; hips at the last frame (%.1f, %.1f, %.1f) cm, at the keyframe "
               "(%.1f, %.1f, %.1f)\n",
               c, LENGTH, path, last[6], last[7], last[8], key[6], key[7], key[8]);
        free(path);
        free(written[c]);
    }

    free(out);
    pw_inbetweener_free(ib);
    pw_model_free(model);
    free(walk.text);
    free(walk.values);
    free(run.text);
    free(run.values);
    free(walk_path);
    free(run_path);
    free(wave_left_path);
    free(wave_right_path);
    return 0;
}
