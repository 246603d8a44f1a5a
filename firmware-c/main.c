/* A C image of the wdrq policy: the model is a `const` array from `wdrq export --format c`,
 * checked once at start-up and run through the C interface (include/wdrq.h) on the golden
 * states, printing the lines of fixtures/golden/<image>.txt, as the Rust image does.
 *
 * The start-up check is wdrq_model_init_trusted (envelope, CRC-32, structure), as the Rust
 * images' from_trusted_bytes: `wdrq export --format c` validated the whole file on the host.
 * -DWDRQ_FULL_INIT validates the header's float fields on the chip as well (wdrq_model_init).
 *
 * Built by `cargo xtask firmware` with
 *   -DWDRQ_IMAGE="policy-i8"        the image name (the golden file's first line)
 *   -DWDRQ_FLOAT / -DWDRQ_INTEGER / -DWDRQ_CORRUPT   which path to run
 *   -DWDRQ_MODEL_HEADER="model.h"   the exported header
 *   -DWDRQ_MODEL_SYMBOL=WDRQ_MODEL_I8   the exported array */
#include <stdint.h>

#include "board.h"
#include "golden_states.h"
#include "semihosting.h"
#include "wdrq.h"
#include WDRQ_MODEL_HEADER

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define MODEL WDRQ_MODEL_SYMBOL
#define MODEL_LEN CAT(WDRQ_MODEL_SYMBOL, _len)

/* Repetitions per state when counting instructions (as the Rust images). */
#define REPS 16u

static WdrqModel model;

#if defined(WDRQ_FULL_INIT)
#define MODEL_INIT wdrq_model_init
#else
#define MODEL_INIT wdrq_model_init_trusted
#endif

static int reject(WdrqStatus st, const char *detail) {
    Line *l = out_line();
    put_str(l, "model rejected: ");
    put_str(l, detail);
    put_end(l);
    put_str(err_line(), "status ");
    put_i32(err_line(), st);
    put_str(err_line(), " ");
    put_str(err_line(), wdrq_status_message(st));
    put_end(err_line());
    return EXIT_MODEL_REJECTED;
}

#if defined(WDRQ_CORRUPT)
/* The int8 model with bit 0 of its middle payload byte flipped, as firmware/build.rs does;
 * a RAM copy, since the flash array cannot be changed. */
static uint8_t damaged[sizeof MODEL];

int main(void) {
    semihosting_init();
    uint32_t payload = (uint32_t)MODEL[6] | (uint32_t)MODEL[7] << 8 | (uint32_t)MODEL[8] << 16 |
                       (uint32_t)MODEL[9] << 24;
    uint32_t at = 10 + payload / 2;
    for (uint32_t i = 0; i < sizeof MODEL; i++) damaged[i] = MODEL[i];
    damaged[at] ^= 1;
    Line *l = out_line();
    put_str(l, "wdrq corrupt-model: int8 model with bit 0 of byte ");
    put_u32(l, at);
    put_str(l, " flipped");
    put_end(l);
    char detail[160];
    WdrqStatus st = MODEL_INIT(&model, damaged, sizeof damaged, detail, sizeof detail);
    if (st == WDRQ_OK) {
        put_str(l, "model accepted (the corruption went unnoticed)");
        put_end(l);
        return EXIT_SELF_CHECK_FAILED;
    }
    return reject(st, detail);
}
#else

static void header(const WdrqInfo *info) {
    Line *l = out_line();
    put_str(l, "wdrq " WDRQ_IMAGE " model=");
    put_hex8(l, info->model_id);
    put_str(l, " quant=");
    put_str(l, info->format_name);
    put_str(l, " arch=");
    put_u32(l, info->inputs);
    put_str(l, "-");
    put_u32(l, info->hidden);
    put_str(l, "-");
    put_u32(l, info->hidden);
    put_str(l, "-");
    put_u32(l, info->outputs);
    put_str(l, " states=");
    put_u32(l, GOLDEN_COUNT);
    put_end(l);
}

#if defined(WDRQ_FLOAT)
static float states[GOLDEN_COUNT][WDRQ_INPUTS];

static void infer(const void *ctx, uint32_t k) {
    (void)ctx;
    WdrqResult r;
    wdrq_q_values(&model, states[k], &r);
    __asm__ volatile("" : : "r"(&r) : "memory");
}

static int print_golden(void) {
    for (uint32_t k = 0; k < GOLDEN_COUNT; k++) {
        for (int i = 0; i < WDRQ_INPUTS; i++) {
            union {
                uint32_t u;
                float f;
            } v = {GOLDEN_F32_BITS[k][i]};
            states[k][i] = v.f;
        }
        WdrqResult r;
        WdrqStatus st = wdrq_q_values(&model, states[k], &r);
        Line *l = out_line();
        put_str(l, GOLDEN_NAMES[k]);
        if (st != WDRQ_OK) {
            put_str(l, " status=");
            put_str(l, wdrq_status_message(st));
            put_end(l);
            return EXIT_SELF_CHECK_FAILED;
        }
        put_str(l, " action=");
        put_u32(l, r.action);
        put_str(l, " q=");
        for (int j = 0; j < WDRQ_OUTPUTS; j++) {
            union {
                float f;
                uint32_t u;
            } v = {r.q[j]};
            char dec[48];
            wdrq_format_f32(r.q[j], dec, sizeof dec);
            if (j) put_str(l, ",");
            put_hex8(l, v.u);
            put_str(l, "/");
            put_str(l, dec);
        }
        put_end(l);
    }
    return EXIT_OK;
}
#elif defined(WDRQ_INTEGER)
static void infer(const void *ctx, uint32_t k) {
    (void)ctx;
    WdrqIntResult r;
    wdrq_run_q16(&model, GOLDEN_Q16[k], 0, &r);
    __asm__ volatile("" : : "r"(&r) : "memory");
}

static int print_golden(void) {
    for (uint32_t k = 0; k < GOLDEN_COUNT; k++) {
        WdrqIntResult r;
        WdrqStatus st = wdrq_run_q16(&model, GOLDEN_Q16[k], 0, &r);
        Line *l = out_line();
        put_str(l, GOLDEN_NAMES[k]);
        if (st != WDRQ_OK) {
            put_str(l, " status=");
            put_str(l, wdrq_status_message(st));
            put_end(l);
            return EXIT_SELF_CHECK_FAILED;
        }
        put_str(l, " action=");
        put_u32(l, r.action);
        put_str(l, " clamps=");
        put_u32(l, r.clamps);
        put_str(l, " q=");
        for (int j = 0; j < WDRQ_OUTPUTS; j++) {
            if (j) put_str(l, ",");
            put_i32(l, r.q[j]);
        }
        put_end(l);
    }
    return EXIT_OK;
}
#else
#error "define WDRQ_FLOAT, WDRQ_INTEGER or WDRQ_CORRUPT"
#endif

int main(void) {
    stack_paint();
    semihosting_init();
    insn_init();
    metric_u64("insn_per_tick_x1000", insn_milli_per_tick());
    char detail[160];
    WdrqStatus st = MODEL_INIT(&model, MODEL, MODEL_LEN, detail, sizeof detail);
    if (st != WDRQ_OK) return reject(st, detail);
    WdrqInfo info;
    wdrq_model_info(&model, &info);
    header(&info);
    int code = print_golden();
    put_str(out_line(), "end");
    put_end(out_line());
    metric_str("kernel", "policy-ffi");
    Spread s = insn_over(REPS, GOLDEN_COUNT, infer, 0);
    metric_u64("insns_min", s.min);
    metric_u64("insns_mean", s.mean);
    metric_u64("insns_max", s.max);
    metric_u64("stack_high_water", stack_high_water());
    return code;
}
#endif
