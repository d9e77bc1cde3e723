/* C-side tests of the API's error paths: every bad input gets its status and a message, nothing crashes.
 * Run by tests/c_errors.rs as `errors WALK.bvh`. */
#include <math.h>

#include "phasewise.h"

#include "check.h"

static void helpers(const unsigned char *walk, size_t walk_len) {
    char err[512];
    size_t n = 0;
    PwStatus s;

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
}

int main(int argc, char **argv) {
    size_t walk_len = 0;
    unsigned char *walk;
    if (argc != 2) {
        fprintf(stderr, "usage: errors WALK.bvh\n");
        return 2;
    }
    walk = read_file(argv[1], &walk_len);
    if (walk == NULL) {
        return 2;
    }
    helpers(walk, walk_len);
    free(walk);
    return check_summary();
}
