/* The SysTick instruction counter and stack painting of firmware/src/board.rs, in C.
 *
 * QEMU runs with `-icount shift=0`, so SysTick advances a fixed number of instructions per
 * tick; the counter measures that number with a loop of exactly 2 x 2^23 instructions, then
 * converts ticks to instructions. Stack painting fills the free stack with a pattern; the
 * lowest overwritten word is the deepest the stack has reached. */
#ifndef WDRQ_BOARD_H
#define WDRQ_BOARD_H

#include <stdint.h>

typedef struct {
    uint64_t min, mean, max;
} Spread;

/* Starts SysTick from the core clock and calibrates it. */
void insn_init(void);
/* Instructions per tick times 1000. */
uint64_t insn_milli_per_tick(void);
/* Instructions of `f(ctx, k)` for each k in [0, n), `reps` calls each, net of the loop. */
Spread insn_over(uint32_t reps, uint32_t n, void (*f)(const void *ctx, uint32_t k),
                 const void *ctx);

/* Paints the free stack below the caller; `stack_high_water` reports the deepest use since. */
void stack_paint(void);
uint32_t stack_high_water(void);

#endif
