/* Semihosting output and exit, the way the Rust images use them: golden lines on QEMU's
 * stdout (":tt" opened for writing), measurements on its stderr (":tt" opened for append). */
#ifndef WDRQ_SEMIHOSTING_H
#define WDRQ_SEMIHOSTING_H

#include <stddef.h>
#include <stdint.h>

/* Exit statuses, as firmware/src/lib.rs `status`. */
enum { EXIT_OK = 0, EXIT_PANIC = 1, EXIT_MODEL_REJECTED = 2, EXIT_SELF_CHECK_FAILED = 3,
       EXIT_HARD_FAULT = 4 };

/* A line being built; `out_end` writes it with one semihosting call. */
typedef struct {
    char buf[512];
    size_t len;
    int handle;
} Line;

void semihosting_init(void);
Line *out_line(void); /* stdout */
Line *err_line(void); /* stderr */
void put_str(Line *l, const char *s);
void put_u32(Line *l, uint32_t v);
void put_u64(Line *l, uint64_t v);
void put_i32(Line *l, int32_t v);
void put_hex8(Line *l, uint32_t v);
void put_end(Line *l);
/* `metric <name> <value>` on stderr. */
void metric_u64(const char *name, uint64_t value);
void metric_str(const char *name, const char *value);
void semihosting_exit(uint32_t code) __attribute__((noreturn));

#endif
