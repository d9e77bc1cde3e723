/* A minimal check harness for the C-side tests: CHECK records a failure with its line and goes on, so one run
 * reports every broken expectation; check_summary prints the count and gives the exit code. */
#ifndef PW_TEST_CHECK_H
#define PW_TEST_CHECK_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int checks_passed = 0;
static int checks_failed = 0;

#define CHECK(cond, ...)                                                                                      \
    do {                                                                                                      \
        if (cond) {                                                                                           \
            checks_passed++;                                                                                  \
        } else {                                                                                              \
            checks_failed++;                                                                                  \
            fprintf(stderr, "%s:%d: CHECK failed: %s: ", __FILE__, __LINE__, #cond);                          \
            fprintf(stderr, __VA_ARGS__);                                                                     \
            fprintf(stderr, "\n");                                                                            \
        }                                                                                                     \
    } while (0)

/* Whether `message` mentions `needle` (a NULL needle or message: nothing to check). */
static inline int mentions(const char *message, const char *needle) {
    return message == NULL || needle == NULL || strstr(message, needle) != NULL;
}

/* The status is `want` and the message (if given) contains `needle` (if given). */
#define CHECK_STATUS(got, want, message, needle)                                                              \
    do {                                                                                                      \
        int got_ = (int)(got);                                                                                \
        const char *msg_ = (message);                                                                         \
        const char *needle_ = (needle);                                                                       \
        CHECK(got_ == (int)(want), "status %d (%s), expected %d (%s); message: %s", got_,                    \
              pw_status_describe(got_), (int)(want), pw_status_describe((int)(want)), msg_ ? msg_ : "(none)"); \
        CHECK(mentions(msg_, needle_), "message `%s` does not mention `%s`", msg_ ? msg_ : "", needle_ ? needle_ : ""); \
    } while (0)

static inline int check_summary(void) {
    printf("%d passed, %d failed\n", checks_passed, checks_failed);
    return checks_failed == 0 ? 0 : 1;
}

/* The whole file at `path`, or NULL (and a message on stderr). */
static inline unsigned char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    unsigned char *buf = NULL;
    long n;
    if (f == NULL) {
        fprintf(stderr, "cannot open %s\n", path);
        return NULL;
    }
    if (fseek(f, 0, SEEK_END) != 0 || (n = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fclose(f);
        return NULL;
    }
    buf = (unsigned char *)malloc((size_t)n + 1);
    if (buf != NULL && fread(buf, 1, (size_t)n, f) != (size_t)n) {
        free(buf);
        buf = NULL;
    }
    fclose(f);
    if (buf != NULL) {
        buf[n] = 0;
        *len = (size_t)n;
    }
    return buf;
}

#endif
