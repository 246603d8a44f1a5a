/* Host test of the C interface, driven by policy-ffi/tests/c_host.rs.
 *
 *   host_test run MODEL STATES   answers every state of STATES (one per line: 8 f32 bit
 *                                patterns in hex, then 8 Q16.16 integers, then flags) with
 *                                wdrq_run and wdrq_run_q16 and prints one line per state
 *   host_test misuse F32 I8      provokes every interface error with two good models
 *   host_test load FILE...       initialises a model from each FILE and prints the status
 *   host_test trusted FILE...    the same with wdrq_model_init_trusted, and answers one state
 *
 * The Rust side computes the same lines with policy-core and diffs them. */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "wdrq.h"

static uint8_t *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "cannot open %s\n", path);
        exit(2);
    }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *buf = malloc(n > 0 ? (size_t)n : 1);
    if (!buf || fread(buf, 1, (size_t)n, f) != (size_t)n) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(2);
    }
    fclose(f);
    *len = (size_t)n;
    return buf;
}

static uint32_t bits(float v) {
    uint32_t b;
    memcpy(&b, &v, sizeof b);
    return b;
}

static void init_or_die(WdrqModel *m, const uint8_t *bytes, size_t len) {
    char detail[256];
    WdrqStatus st = wdrq_model_init(m, bytes, len, detail, sizeof detail);
    if (st != WDRQ_OK) {
        fprintf(stderr, "model refused: %d %s (%s)\n", st, wdrq_status_message(st), detail);
        exit(2);
    }
}

static int run(const char *model_path, const char *states_path) {
    size_t len;
    uint8_t *bytes = read_file(model_path, &len);
    static WdrqModel model;
    init_or_die(&model, bytes, len);
    WdrqInfo info;
    if (wdrq_model_info(&model, &info) != WDRQ_OK) return 2;
    printf("info id=%08" PRIx32 " format=%" PRIu32 " name=%s bits=%" PRIu32 " classify=%" PRIu32 "\n",
           info.model_id, info.format, info.format_name, info.activation_bits, info.can_classify);
    float lo[WDRQ_INPUTS], hi[WDRQ_INPUTS];
    if (wdrq_state_range(&model, lo, hi) != WDRQ_OK) return 2;
    printf("range");
    for (int i = 0; i < WDRQ_INPUTS; i++) printf(" %08" PRIx32 ":%08" PRIx32, bits(lo[i]), bits(hi[i]));
    printf("\n");
    FILE *f = fopen(states_path, "r");
    if (!f) return 2;
    uint32_t sb[WDRQ_INPUTS];
    int32_t q16[WDRQ_INPUTS];
    uint32_t flags;
    for (;;) {
        int got = 0;
        for (int i = 0; i < WDRQ_INPUTS; i++) got += fscanf(f, "%" SCNx32, &sb[i]);
        for (int i = 0; i < WDRQ_INPUTS; i++) got += fscanf(f, "%" SCNd32, &q16[i]);
        got += fscanf(f, "%" SCNu32, &flags);
        if (got != 2 * WDRQ_INPUTS + 1) break;
        float s[WDRQ_INPUTS];
        memcpy(s, sb, sizeof s);
        WdrqResult r;
        WdrqStatus st = wdrq_run(&model, s, flags, &r);
        printf("run %d", st);
        if (st == WDRQ_OK) {
            printf(" a=%" PRIu32 " c=%" PRIu32 " f=%" PRIu32 " i=%" PRIu32 " q=", r.action, r.clamps,
                   r.flags, r.integer);
            for (int j = 0; j < WDRQ_OUTPUTS; j++) printf("%s%08" PRIx32, j ? "," : "", bits(r.q[j]));
            printf(" qi=");
            for (int j = 0; j < WDRQ_OUTPUTS; j++) printf("%s%" PRId32, j ? "," : "", r.q_int[j]);
        }
        WdrqIntResult ri;
        st = wdrq_run_q16(&model, q16, flags & WDRQ_TERMINAL, &ri);
        printf(" | q16 %d", st);
        if (st == WDRQ_OK) {
            printf(" a=%" PRIu32 " c=%" PRIu32 " f=%" PRIu32 " qi=", ri.action, ri.clamps, ri.flags);
            for (int j = 0; j < WDRQ_OUTPUTS; j++) printf("%s%" PRId32, j ? "," : "", ri.q[j]);
        }
        uint32_t region = 99;
        st = wdrq_classify(&model, s[0], s[1], &region);
        printf(" | region %d %" PRIu32 "\n", st, region);
    }
    fclose(f);
    free(bytes);
    return 0;
}

/* Prints `code <n> <message>` so the Rust side can check which codes were provoked. */
static void expect(const char *what, WdrqStatus got, WdrqStatus want) {
    printf("code %d %s: %s\n", got, what, wdrq_status_message(got));
    if (got != want) {
        printf("MISMATCH %s: got %d, want %d\n", what, got, want);
    }
}

static int misuse(const char *f32_path, const char *i8_path) {
    size_t lf, li;
    uint8_t *f32 = read_file(f32_path, &lf);
    uint8_t *i8 = read_file(i8_path, &li);
    static WdrqModel mf, mi, zeroed;
    init_or_die(&mf, f32, lf);
    init_or_die(&mi, i8, li);
    float s[WDRQ_INPUTS] = {9.0f, 9.0f, 6.0f, 5.0f, -3.5f, 0.0f, 3.5f, 0.0f};
    int32_t q16[WDRQ_INPUTS] = {0};
    WdrqResult r;
    WdrqIntResult ri;
    WdrqInfo info;
    uint32_t region;
    char detail[8];

    expect("ok", wdrq_run(&mf, s, 0, &r), WDRQ_OK);
    expect("null model", wdrq_run(NULL, s, 0, &r), WDRQ_NULL_POINTER);
    expect("null state", wdrq_run(&mf, NULL, 0, &r), WDRQ_NULL_POINTER);
    expect("null out", wdrq_run(&mf, s, 0, NULL), WDRQ_NULL_POINTER);
    expect("null info", wdrq_model_info(&mf, NULL), WDRQ_NULL_POINTER);
    float lo[WDRQ_INPUTS], hi[WDRQ_INPUTS];
    expect("range ok", wdrq_state_range(&mf, lo, hi), WDRQ_OK);
    expect("null range lo", wdrq_state_range(&mf, NULL, hi), WDRQ_NULL_POINTER);
    expect("null range hi", wdrq_state_range(&mf, lo, NULL), WDRQ_NULL_POINTER);
    expect("zeroed storage range", wdrq_state_range(&zeroed, lo, hi), WDRQ_NOT_INITIALISED);
    expect("trusted null bytes", wdrq_model_init_trusted(&zeroed, NULL, 10, NULL, 0),
           WDRQ_NULL_POINTER);
    expect("trusted misaligned", wdrq_model_init_trusted((WdrqModel *)((uint8_t *)&zeroed + 4),
                                                         f32, lf, NULL, 0),
           WDRQ_MISALIGNED);
    expect("null region", wdrq_classify(&mf, 0.0f, 0.0f, NULL), WDRQ_NULL_POINTER);
    expect("null bytes", wdrq_model_init(&zeroed, NULL, 10, NULL, 0), WDRQ_NULL_POINTER);
    expect("null storage", wdrq_model_init(NULL, f32, lf, detail, sizeof detail), WDRQ_NULL_POINTER);
    expect("zeroed storage", wdrq_run(&zeroed, s, 0, &r), WDRQ_NOT_INITIALISED);
    expect("zeroed storage q16", wdrq_run_q16(&zeroed, q16, 0, &ri), WDRQ_NOT_INITIALISED);
    expect("zeroed storage info", wdrq_model_info(&zeroed, &info), WDRQ_NOT_INITIALISED);
    /* A storage whose init failed is not usable, even if it held a model before. */
    static WdrqModel reused;
    init_or_die(&reused, f32, lf);
    expect("init of a truncated file", wdrq_model_init(&reused, f32, lf - 1, NULL, 0),
           WDRQ_MODEL_TRUNCATED);
    expect("storage after a failed init", wdrq_run(&reused, s, 0, &r), WDRQ_NOT_INITIALISED);
    static uint64_t raw[WDRQ_MODEL_WORDS + 1];
    WdrqModel *misaligned = (WdrqModel *)((uint8_t *)raw + 4);
    expect("misaligned storage", wdrq_model_init(misaligned, f32, lf, NULL, 0), WDRQ_MISALIGNED);
    expect("misaligned storage run", wdrq_run(misaligned, s, 0, &r), WDRQ_MISALIGNED);
    expect("q16 on f32", wdrq_run_q16(&mf, q16, 0, &ri), WDRQ_NOT_INTEGER);
    expect("q16 on i8", wdrq_run_q16(&mi, q16, 0, &ri), WDRQ_OK);
    expect("q16 auto-terminal", wdrq_run_q16(&mi, q16, WDRQ_AUTO_TERMINAL, &ri), WDRQ_UNSUPPORTED);
    expect("q16 unknown flag", wdrq_run_q16(&mi, q16, 8, &ri), WDRQ_BAD_FLAGS);
    expect("unknown flag", wdrq_run(&mf, s, 8, &r), WDRQ_BAD_FLAGS);
    float nan_state[WDRQ_INPUTS] = {9.0f, 9.0f, 6.0f, 5.0f, -3.5f, 0.0f, 3.5f, 0.0f};
    nan_state[3] = 0.0f / 0.0f;
    expect("NaN state", wdrq_run(&mf, nan_state, 0, &r), WDRQ_NON_FINITE_STATE);
    float far[WDRQ_INPUTS] = {1e6f, 9.0f, 6.0f, 5.0f, -3.5f, 0.0f, 3.5f, 0.0f};
    expect("far state", wdrq_run(&mf, far, 0, &r), WDRQ_STATE_OUT_OF_RANGE);
    expect("classify ok", wdrq_classify(&mf, 0.0f, 0.0f, &region), WDRQ_OK);
    /* The detail buffer is NUL-terminated even when the message is longer. */
    memset(detail, 'x', sizeof detail);
    wdrq_model_init(&zeroed, f32, 3, detail, sizeof detail);
    printf("detail truncated to \"%s\" (%zu bytes)\n", detail, strlen(detail));
    char num[4];
    size_t need = wdrq_format_f32(-0.5540241f, num, sizeof num);
    printf("format_f32 needs %zu, wrote \"%s\"\n", need, num);
    printf("unknown status: %s\n", wdrq_status_message(12345));
    free(f32);
    free(i8);
    return 0;
}

/* `load`: wdrq_model_init on each file; `trusted`: wdrq_model_init_trusted, and for an
 * accepted file the answer to one state (as `run` prints it). */
static int load(int n, char **paths, int trusted) {
    for (int k = 0; k < n; k++) {
        size_t len;
        uint8_t *bytes = read_file(paths[k], &len);
        static WdrqModel m;
        char detail[200];
        WdrqStatus st = trusted ? wdrq_model_init_trusted(&m, bytes, len, detail, sizeof detail)
                                : wdrq_model_init(&m, bytes, len, detail, sizeof detail);
        printf("load %s %d %s | %s", paths[k], st, wdrq_status_message(st), detail);
        if (trusted && st == WDRQ_OK) {
            float s[WDRQ_INPUTS] = {9.0f, 9.0f, 6.0f, 5.0f, -3.5f, 0.0f, 3.5f, 0.0f};
            WdrqResult r;
            st = wdrq_run(&m, s, 0, &r);
            printf(" | run %d", st);
            if (st == WDRQ_OK) {
                printf(" a=%" PRIu32 " q=", r.action);
                for (int j = 0; j < WDRQ_OUTPUTS; j++) printf("%s%08" PRIx32, j ? "," : "", bits(r.q[j]));
            }
        }
        printf("\n");
        free(bytes);
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 4 && strcmp(argv[1], "run") == 0) return run(argv[2], argv[3]);
    if (argc == 4 && strcmp(argv[1], "misuse") == 0) return misuse(argv[2], argv[3]);
    if (argc >= 3 && strcmp(argv[1], "load") == 0) return load(argc - 2, argv + 2, 0);
    if (argc >= 3 && strcmp(argv[1], "trusted") == 0) return load(argc - 2, argv + 2, 1);
    fprintf(stderr, "usage: host_test run MODEL STATES | misuse F32 I8 | load FILE... | "
                    "trusted FILE...\n");
    return 2;
}
