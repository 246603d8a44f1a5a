#include "semihosting.h"

enum { SYS_OPEN = 0x01, SYS_WRITE = 0x05, SYS_EXIT_EXTENDED = 0x20 };
enum { MODE_W = 4, MODE_A = 8 };

static int call(int op, const void *arg) {
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static Line out, err;

static int open_tt(int mode) {
    const void *block[3] = {":tt", (const void *)(uintptr_t)mode, (const void *)3};
    return call(SYS_OPEN, block);
}

void semihosting_init(void) {
    out.handle = open_tt(MODE_W);
    err.handle = open_tt(MODE_A);
}

Line *out_line(void) { return &out; }
Line *err_line(void) { return &err; }

static void flush(Line *l) {
    if (l->len > 0) {
        const void *block[3] = {(const void *)(uintptr_t)l->handle, l->buf,
                                (const void *)(uintptr_t)l->len};
        call(SYS_WRITE, block);
        l->len = 0;
    }
}

void put_str(Line *l, const char *s) {
    while (*s) {
        if (l->len == sizeof l->buf) flush(l);
        l->buf[l->len++] = *s++;
    }
}

void put_u64(Line *l, uint64_t v) {
    char tmp[21];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10);
        v /= 10;
    } while (v);
    char s[21];
    for (int i = 0; i < n; i++) s[i] = tmp[n - 1 - i];
    s[n] = 0;
    put_str(l, s);
}

void put_u32(Line *l, uint32_t v) { put_u64(l, v); }

void put_i32(Line *l, int32_t v) {
    if (v < 0) {
        put_str(l, "-");
        put_u64(l, (uint64_t)(-(int64_t)v));
    } else {
        put_u64(l, (uint64_t)v);
    }
}

void put_hex8(Line *l, uint32_t v) {
    char s[9];
    for (int i = 0; i < 8; i++) s[i] = "0123456789abcdef"[(v >> (28 - 4 * i)) & 0xf];
    s[8] = 0;
    put_str(l, s);
}

void put_end(Line *l) {
    put_str(l, "\n");
    flush(l);
}

void metric_u64(const char *name, uint64_t value) {
    put_str(&err, "metric ");
    put_str(&err, name);
    put_str(&err, " ");
    put_u64(&err, value);
    put_end(&err);
}

void metric_str(const char *name, const char *value) {
    put_str(&err, "metric ");
    put_str(&err, name);
    put_str(&err, " ");
    put_str(&err, value);
    put_end(&err);
}

void semihosting_exit(uint32_t code) {
    const void *block[2] = {(const void *)0x20026, (const void *)(uintptr_t)code};
    call(SYS_EXIT_EXTENDED, block);
    for (;;) __asm__ volatile("bkpt 0");
}
