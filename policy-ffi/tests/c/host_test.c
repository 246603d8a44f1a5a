/* Host test of the C interface, driven by policy-ffi/tests/c_host.rs.
 *
 *   host_test run MODEL STATES   answers every state of STATES (one per line: 8 f32 bit
 *                                patterns in hex, then 8 Q16.16 integers, then flags) with
 *                                wdrq_run and wdrq_run_q16 and prints one line per state
 *   host_test misuse F32 I8      provokes every interface error with two good models
 *   host_test load FILE...       initialises a model from each FILE and prints the status
 *   host_test trusted FILE...    the same with wdrq_model_init_trusted, and answers one state
 *   host_test threads MODEL STATES N   runs every state of STATES on one shared model from N
 *                                threads at once and compares with one thread's answers
 *   host_test nonfinite MODEL    NaN and infinite states: wdrq_run refuses them, wdrq_q_values
 *                                answers them as the header says
 *   host_test names FILE...      each model's format name: length, and life after the storage
 *                                and the bytes are gone
 *
 * The Rust side computes the same lines with policy-core and diffs them. */
#define _POSIX_C_SOURCE 200809L
#include <inttypes.h>
#include <math.h>
#include <pthread.h>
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
        printf(" | region %d %" PRIu32, st, region);
        region = 99;
        st = wdrq_classify_state(&model, s, &region);
        printf(" | state-region %d %" PRIu32 "\n", st, region);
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
    expect("classify_state null model", wdrq_classify_state(NULL, s, &region), WDRQ_NULL_POINTER);
    expect("classify_state null state", wdrq_classify_state(&mf, NULL, &region),
           WDRQ_NULL_POINTER);
    expect("classify_state null region", wdrq_classify_state(&mf, s, NULL), WDRQ_NULL_POINTER);
    expect("classify_state zeroed storage", wdrq_classify_state(&zeroed, s, &region),
           WDRQ_NOT_INITIALISED);
    expect("classify_state NaN state", wdrq_classify_state(&mf, nan_state, &region),
           WDRQ_NON_FINITE_STATE);
    expect("classify_state far state", wdrq_classify_state(&mf, far, &region),
           WDRQ_STATE_OUT_OF_RANGE);
    /* The robot on the state's first obstacle, which the state moved from its training place
     * to (-7, -6): wdrq_run's WDRQ_AUTO_TERMINAL and wdrq_classify_state say collision; the
     * training scene has nothing there, so wdrq_classify says free. */
    float on_moved[WDRQ_INPUTS] = {-7.0f, -6.0f, 6.0f, 5.0f, -7.0f, -6.0f, 3.5f, 0.0f};
    expect("run on the state's obstacle", wdrq_run(&mf, on_moved, WDRQ_AUTO_TERMINAL, &r), WDRQ_OK);
    printf("on the state's obstacle: run flags %" PRIu32 " action %" PRIu32 "\n", r.flags,
           r.action);
    region = 99;
    expect("classify_state on the state's obstacle", wdrq_classify_state(&mf, on_moved, &region),
           WDRQ_OK);
    printf("on the state's obstacle: classify_state %" PRIu32 "\n", region);
    region = 99;
    expect("classify on the state's obstacle", wdrq_classify(&mf, on_moved[0], on_moved[1], &region),
           WDRQ_OK);
    printf("on the state's obstacle: classify %" PRIu32 "\n", region);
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

/* One state of `threads`, and every answer the read-only calls give for it. */
typedef struct {
    float s[WDRQ_INPUTS];
    int32_t q16[WDRQ_INPUTS];
    uint32_t flags;
} State;

typedef struct {
    WdrqStatus run_st, qv_st, q16_st, region_st;
    WdrqResult run, qv;
    WdrqIntResult q16;
    uint32_t region;
} Answers;

static void answer_all(const WdrqModel *m, const State *st, Answers *a) {
    /* memset first: padding and unwritten results compare equal across threads. */
    memset(a, 0, sizeof *a);
    a->run_st = wdrq_run(m, st->s, st->flags, &a->run);
    a->qv_st = wdrq_q_values(m, st->s, &a->qv);
    a->q16_st = wdrq_run_q16(m, st->q16, st->flags & WDRQ_TERMINAL, &a->q16);
    a->region_st = wdrq_classify_state(m, st->s, &a->region);
}

typedef struct {
    const WdrqModel *model;
    const State *states;
    const Answers *want;
    size_t n;
    size_t first;
    size_t mismatches;
} Worker;

/* Runs every state, starting at a different one in each thread so that threads answer
 * different states at the same moment, and counts answers that differ from one thread's. */
static void *work(void *arg) {
    Worker *w = arg;
    for (size_t k = 0; k < w->n; k++) {
        size_t i = (w->first + k) % w->n;
        Answers got;
        answer_all(w->model, &w->states[i], &got);
        if (memcmp(&got, &w->want[i], sizeof got) != 0) w->mismatches++;
    }
    return NULL;
}

static int threads(const char *model_path, const char *states_path, int nthreads) {
    size_t len;
    uint8_t *bytes = read_file(model_path, &len);
    static WdrqModel model;
    init_or_die(&model, bytes, len);
    FILE *f = fopen(states_path, "r");
    if (!f) return 2;
    size_t cap = 1024, n = 0;
    State *states = malloc(cap * sizeof *states);
    for (;;) {
        uint32_t sb[WDRQ_INPUTS];
        State st;
        int got = 0;
        for (int i = 0; i < WDRQ_INPUTS; i++) got += fscanf(f, "%" SCNx32, &sb[i]);
        for (int i = 0; i < WDRQ_INPUTS; i++) got += fscanf(f, "%" SCNd32, &st.q16[i]);
        got += fscanf(f, "%" SCNu32, &st.flags);
        if (got != 2 * WDRQ_INPUTS + 1) break;
        memcpy(st.s, sb, sizeof st.s);
        if (n == cap) states = realloc(states, (cap *= 2) * sizeof *states);
        if (!states) return 2;
        states[n++] = st;
    }
    fclose(f);
    Answers *want = malloc((n ? n : 1) * sizeof *want);
    if (!want) return 2;
    for (size_t i = 0; i < n; i++) answer_all(&model, &states[i], &want[i]);
    pthread_t tid[64];
    Worker w[64];
    if (nthreads < 1 || nthreads > 64) return 2;
    for (int t = 0; t < nthreads; t++) {
        w[t] = (Worker){&model, states, want, n, (size_t)t * n / (size_t)nthreads, 0};
        if (pthread_create(&tid[t], NULL, work, &w[t]) != 0) return 2;
    }
    size_t mismatches = 0;
    for (int t = 0; t < nthreads; t++) {
        pthread_join(tid[t], NULL);
        mismatches += w[t].mismatches;
    }
    printf("threads %d states %zu mismatches %zu\n", nthreads, n, mismatches);
    free(want);
    free(states);
    free(bytes);
    return 0;
}

/* The Q16.16 state wdrq_q_values reads, by the rule the header states: round(metres * 65536)
 * saturated to the int32_t range, NaN read as 0. */
static int32_t header_q16(float v) {
    if (isnan(v)) return 0;
    double scaled = round((double)v * 65536.0);
    if (scaled >= 2147483647.0) return INT32_MAX;
    if (scaled <= -2147483648.0) return INT32_MIN;
    return (int32_t)scaled;
}

static int nonfinite(const char *model_path) {
    size_t len;
    uint8_t *bytes = read_file(model_path, &len);
    static WdrqModel model;
    init_or_die(&model, bytes, len);
    const float base[WDRQ_INPUTS] = {9.0f, 9.0f, 6.0f, 5.0f, -3.5f, 0.0f, 3.5f, 0.0f};
    const float values[3] = {NAN, INFINITY, -INFINITY};
    int k = 0;
    /* Each coordinate NaN, +inf, -inf in turn (24 states), then all of them at once (3). */
    for (int at = 0; at <= WDRQ_INPUTS; at++) {
        for (int v = 0; v < 3; v++, k++) {
            float s[WDRQ_INPUTS];
            for (int i = 0; i < WDRQ_INPUTS; i++) s[i] = (at == WDRQ_INPUTS || i == at) ? values[v] : base[i];
            WdrqResult sentinel, r;
            memset(&sentinel, 0xa5, sizeof sentinel);
            r = sentinel;
            WdrqStatus run_st = wdrq_run(&model, s, WDRQ_AUTO_TERMINAL, &r);
            int untouched = memcmp(&r, &sentinel, sizeof r) == 0;
            uint32_t region = 99;
            WdrqStatus region_st = wdrq_classify_state(&model, s, &region);
            WdrqStatus qv_st = wdrq_q_values(&model, s, &r);
            int finite = 1;
            for (int j = 0; j < WDRQ_OUTPUTS; j++) finite &= isfinite(r.q[j]) ? 1 : 0;
            printf("nonfinite %d run %d untouched %d state-region %d %" PRIu32 " q_values %d finite %d"
                   " a=%" PRIu32 " c=%" PRIu32 " f=%" PRIu32 " i=%" PRIu32 " q=",
                   k, run_st, untouched, region_st, region, qv_st, finite, r.action, r.clamps,
                   r.flags, r.integer);
            for (int j = 0; j < WDRQ_OUTPUTS; j++) printf("%s%08" PRIx32, j ? "," : "", bits(r.q[j]));
            if (r.integer) {
                int32_t q16[WDRQ_INPUTS];
                for (int i = 0; i < WDRQ_INPUTS; i++) q16[i] = header_q16(s[i]);
                WdrqIntResult ri;
                WdrqStatus st = wdrq_run_q16(&model, q16, 0, &ri);
                int same = st == WDRQ_OK && ri.action == r.action && ri.clamps == r.clamps &&
                           memcmp(ri.q, r.q_int, sizeof ri.q) == 0;
                printf(same ? " q16 same" : " q16 MISMATCH");
            }
            printf("\n");
        }
    }
    free(bytes);
    return 0;
}

static int names(int n, char **paths) {
    for (int k = 0; k < n; k++) {
        size_t len;
        uint8_t *bytes = read_file(paths[k], &len);
        static WdrqModel m;
        init_or_die(&m, bytes, len);
        WdrqInfo info;
        if (wdrq_model_info(&m, &info) != WDRQ_OK) return 2;
        char copy[WDRQ_FORMAT_NAME_MAX + 1];
        size_t name_len = strlen(info.format_name);
        if (name_len > WDRQ_FORMAT_NAME_MAX) {
            printf("name %s TOO LONG %zu\n", info.format_name, name_len);
            continue;
        }
        memcpy(copy, info.format_name, name_len + 1);
        /* The string is static: wiping the storage and the model bytes, then freeing them,
         * leaves it as it was. */
        memset(&m, 0xff, sizeof m);
        memset(bytes, 'X', len);
        free(bytes);
        printf("name %s len %zu max %d %s\n", copy, name_len, WDRQ_FORMAT_NAME_MAX,
               strcmp(copy, info.format_name) == 0 ? "kept" : "CHANGED");
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 4 && strcmp(argv[1], "run") == 0) return run(argv[2], argv[3]);
    if (argc == 4 && strcmp(argv[1], "misuse") == 0) return misuse(argv[2], argv[3]);
    if (argc >= 3 && strcmp(argv[1], "load") == 0) return load(argc - 2, argv + 2, 0);
    if (argc >= 3 && strcmp(argv[1], "trusted") == 0) return load(argc - 2, argv + 2, 1);
    if (argc == 5 && strcmp(argv[1], "threads") == 0) return threads(argv[2], argv[3], atoi(argv[4]));
    if (argc == 3 && strcmp(argv[1], "nonfinite") == 0) return nonfinite(argv[2]);
    if (argc >= 3 && strcmp(argv[1], "names") == 0) return names(argc - 2, argv + 2);
    fprintf(stderr, "usage: host_test run MODEL STATES | misuse F32 I8 | load FILE... | "
                    "trusted FILE... | threads MODEL STATES N | nonfinite MODEL | names FILE...\n");
    return 2;
}
