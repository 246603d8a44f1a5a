#include "board.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define RELOAD 0x00FFFFFFu
#define CALIB_ITERS (1u << 23)

static uint64_t calib_ticks = 1, calib_insns = 1;

/* Exactly 2 * n instructions (`subs` + `bne` per iteration), n >= 1. */
static inline void spin(uint32_t n) {
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
}

static inline uint32_t now(void) { return SYST_CVR; }

static uint64_t elapsed(uint32_t a, uint32_t b) { return (uint64_t)((a - b) & RELOAD); }

void insn_init(void) {
    SYST_CSR = 0;
    SYST_RVR = RELOAD;
    SYST_CVR = 0;
    SYST_CSR = 5; /* enable, core clock, no interrupt */
    uint32_t a = now();
    spin(16);
    uint32_t b = now();
    uint64_t shorter = elapsed(a, b);
    a = now();
    spin(16 + CALIB_ITERS);
    b = now();
    uint64_t longer = elapsed(a, b);
    calib_insns = 2ull * CALIB_ITERS;
    calib_ticks = longer > shorter ? longer - shorter : 1;
}

uint64_t insn_milli_per_tick(void) { return calib_insns * 1000 / calib_ticks; }

static void nothing(const void *ctx, uint32_t k) {
    (void)ctx;
    (void)k;
    __asm__ volatile("" ::: "memory");
}

__attribute__((noinline)) static void repeat(uint32_t reps, void (*f)(const void *, uint32_t),
                                             const void *ctx, uint32_t k) {
    for (uint32_t r = 0; r < reps; r++) f(ctx, k);
}

Spread insn_over(uint32_t reps, uint32_t n, void (*f)(const void *ctx, uint32_t k),
                 const void *ctx) {
    Spread s = {UINT64_MAX, 0, 0};
    uint64_t sum = 0;
    for (uint32_t k = 0; k < n; k++) {
        uint32_t a = now();
        repeat(reps, f, ctx, k);
        uint32_t b = now();
        uint64_t busy = elapsed(a, b);
        a = now();
        repeat(reps, nothing, ctx, k);
        b = now();
        uint64_t idle = elapsed(a, b);
        uint64_t net = busy > idle ? busy - idle : 0;
        uint64_t den = calib_ticks * (reps ? reps : 1);
        uint64_t insns = (net * calib_insns + den / 2) / den;
        if (insns < s.min) s.min = insns;
        if (insns > s.max) s.max = insns;
        sum += insns;
    }
    s.mean = n ? (sum + n / 2) / n : 0;
    if (n == 0) s.min = 0;
    return s;
}

#define PAINT 0xC5ACCE55u
#define PAINT_MARGIN 32u

extern uint32_t _stack_end, _stack_start;

static uintptr_t stack_pointer(void) {
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

void stack_paint(void) {
    uintptr_t top = stack_pointer() - PAINT_MARGIN;
    for (uintptr_t a = (uintptr_t)&_stack_end; a + 4 <= top; a += 4) *(volatile uint32_t *)a = PAINT;
}

uint32_t stack_high_water(void) {
    uintptr_t a = (uintptr_t)&_stack_end, top = (uintptr_t)&_stack_start;
    while (a < top && *(volatile uint32_t *)a == PAINT) a += 4;
    return (uint32_t)(top - a);
}
