/* Reset handler and vector table: copy .data, zero .bss, enable the FPU where there is one,
 * run main, exit through semihosting. */
#include <stdint.h>

#include "semihosting.h"

extern uint32_t _data_start, _data_end, _data_load, _bss_start, _bss_end, _stack_start;
int main(void);

void wdrq_reset(void) {
    uint32_t *src = &_data_load;
    for (uint32_t *dst = &_data_start; dst < &_data_end;) *dst++ = *src++;
    for (uint32_t *dst = &_bss_start; dst < &_bss_end;) *dst++ = 0;
#if defined(__ARM_FP)
    /* CP10 and CP11 full access (CPACR), before any floating-point instruction runs. */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
#endif
    semihosting_exit((uint32_t)main());
}

static void hard_fault(void) {
    semihosting_init();
    put_str(err_line(), "hard fault");
    put_end(err_line());
    semihosting_exit(EXIT_HARD_FAULT);
}

typedef void (*Handler)(void);

/* The initial stack pointer, then reset, NMI, HardFault and the other exceptions. */
struct Vectors {
    uint32_t *stack;
    Handler handlers[15];
};

__attribute__((section(".vector_table"), used)) static const struct Vectors vectors = {
    &_stack_start,
    {wdrq_reset, hard_fault, hard_fault, hard_fault, hard_fault, hard_fault, 0, 0, 0, 0,
     hard_fault, hard_fault, 0, hard_fault, hard_fault},
};
