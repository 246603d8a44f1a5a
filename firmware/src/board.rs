//! Exit codes, the SysTick instruction counter and stack painting.
//!
//! # Counting instructions
//! QEMU is run with `-icount shift=0`: its virtual clock then advances exactly 2^0 ns per
//! executed instruction, and SysTick (clocked from the core clock, 25 MHz on mps2-an386) counts
//! that virtual time. One tick is therefore a fixed number of instructions (40 on mps2-an386,
//! 80 on lm3s6965evb), which [`InsnCounter::new`] measures instead of assuming: it times an
//! assembly loop of exactly 2 x 2^23 instructions. [`InsnCounter::per_call`] runs a closure `reps` times, subtracts the
//! same loop around an empty closure, and converts ticks to instructions; the resolution is
//! one tick divided by `reps`. DWT's cycle counter is not emulated by QEMU, and QEMU does not
//! model cycles at all, so instructions (not cycles) are what this measures.
//!
//! # Stack high-water mark
//! [`StackPaint::paint`] fills the free stack (from `_stack_end`, the top of `.bss`/`.uninit`,
//! up to just below the current stack pointer) with a pattern; the lowest overwritten word is
//! the deepest the stack has reached. [`stack_probe`] repaints and measures around one call.

use core::arch::asm;
use core::ptr::{addr_of, read_volatile, write_volatile};
use core::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;

/// Exits QEMU with `code` via `SYS_EXIT_EXTENDED` (`ADP_Stopped_ApplicationExit`, subcode).
pub fn exit(code: u32) -> ! {
    const SYS_EXIT_EXTENDED: usize = 0x20;
    const ADP_STOPPED_APPLICATION_EXIT: usize = 0x20026;
    let block = [ADP_STOPPED_APPLICATION_EXIT, code as usize];
    // SAFETY: a semihosting call with a valid two-word parameter block.
    unsafe {
        cortex_m_semihosting::syscall(SYS_EXIT_EXTENDED, &block);
    }
    loop {
        cortex_m::asm::bkpt();
    }
}

/// The current main stack pointer.
#[inline(always)]
pub fn stack_pointer() -> usize {
    let sp: usize;
    // SAFETY: reads a register, no memory or flags touched.
    unsafe { asm!("mov {}, sp", out(reg) sp, options(nomem, nostack, preserves_flags)) };
    sp
}

const PAINT: u32 = 0xC5AC_CE55;
/// Bytes below the stack pointer left unpainted for the painting code itself.
const PAINT_MARGIN: usize = 32;

extern "C" {
    static _stack_end: u32;
    static _stack_start: u32;
}

fn stack_bottom() -> usize {
    addr_of!(_stack_end) as usize
}

fn stack_top() -> usize {
    addr_of!(_stack_start) as usize
}

/// Lowest stack address seen touched before the latest repaint (0: never painted).
static LOWEST_BEFORE_REPAINT: AtomicUsize = AtomicUsize::new(usize::MAX);
/// Whether the stack has been painted since boot.
static PAINTED: AtomicBool = AtomicBool::new(false);

/// Paints `[bottom, sp - PAINT_MARGIN)`, first folding the current mark into the running
/// minimum; `#[inline(always)]` so no frame sits below it.
#[inline(always)]
fn paint_below(sp: usize) {
    if PAINTED.load(Ordering::Relaxed) {
        let low = lowest_touched().min(LOWEST_BEFORE_REPAINT.load(Ordering::Relaxed));
        LOWEST_BEFORE_REPAINT.store(low, Ordering::Relaxed);
    }
    PAINTED.store(true, Ordering::Relaxed);
    let mut a = stack_bottom();
    while a + 4 <= sp - PAINT_MARGIN {
        // SAFETY: the range lies between the end of the static RAM sections and the live stack,
        // which nothing else uses (no interrupts are enabled).
        unsafe { write_volatile(a as *mut u32, PAINT) };
        a += 4;
    }
}

/// The lowest stack address that no longer holds the paint.
fn lowest_touched() -> usize {
    let mut a = stack_bottom();
    let top = stack_top();
    // SAFETY: reads RAM between the static sections and the stack top.
    while a < top && unsafe { read_volatile(a as *const u32) } == PAINT {
        a += 4;
    }
    a
}

/// The painted free stack, painted once at boot for the whole-program high-water mark.
pub struct StackPaint(());

impl StackPaint {
    /// Paints all free stack below the caller's frame.
    #[inline(always)]
    pub fn paint() -> Self {
        paint_below(stack_pointer());
        Self(())
    }

    /// Deepest stack use since boot (across [`stack_probe`] repaints), in bytes from the top
    /// of RAM.
    pub fn high_water(&self) -> usize {
        stack_top() - lowest_touched().min(LOWEST_BEFORE_REPAINT.load(Ordering::Relaxed))
    }

    /// Bytes between the end of the static RAM sections and the top of RAM.
    pub fn capacity(&self) -> usize {
        stack_top() - stack_bottom()
    }
}

/// Runs `f` on freshly painted stack and returns its result and the bytes of stack it used
/// below the caller's stack pointer (an upper bound: the call's own return frame is included).
#[inline(never)]
pub fn stack_probe<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let sp = stack_pointer();
    paint_below(sp);
    let r = call(f);
    let low = lowest_touched();
    (r, sp.saturating_sub(low))
}

/// Calls `f` in its own frame, below the probe's stack pointer.
#[inline(never)]
fn call<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// Exactly `2 * n` instructions (`n` iterations of `subs` + `bne`), `n >= 1`.
#[inline(always)]
fn spin(n: u32) {
    // SAFETY: a register-only countdown loop.
    unsafe {
        asm!(
            "2:",
            "subs {0}, {0}, #1",
            "bne 2b",
            inout(reg) n => _,
            options(nomem, nostack),
        )
    };
}

/// Instructions per SysTick tick, calibrated at start-up (see the module docs).
pub struct InsnCounter {
    _syst: SYST,
    calib_insns: u64,
    calib_ticks: u64,
}

/// Iterations of the long calibration loop beyond the short one: 2^24 instructions, i.e.
/// 419430 ticks at 40 instructions per tick, within SysTick's 24-bit range.
const CALIB_ITERS: u32 = 1 << 23;
const RELOAD: u32 = 0x00FF_FFFF;

#[inline(always)]
fn ticks(f: impl FnOnce()) -> u64 {
    let a = SYST::get_current();
    f();
    let b = SYST::get_current();
    u64::from(a.wrapping_sub(b) & RELOAD)
}

impl InsnCounter {
    /// Starts SysTick from the core clock with the largest reload, interrupt off, and
    /// calibrates it.
    pub fn new(mut syst: SYST) -> Self {
        syst.disable_interrupt();
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_counter();
        let short = ticks(|| spin(16));
        let long = ticks(|| spin(16 + CALIB_ITERS));
        Self {
            _syst: syst,
            calib_insns: 2 * u64::from(CALIB_ITERS),
            calib_ticks: long.saturating_sub(short).max(1),
        }
    }

    /// Instructions per tick times 1000, for the report.
    pub fn milli_insns_per_tick(&self) -> u64 {
        self.calib_insns * 1000 / self.calib_ticks
    }

    /// Instructions of one call of `f`, averaged over `reps` calls (at most ~400M instructions
    /// in all, the SysTick range), net of the loop around it.
    pub fn per_call(&self, reps: u32, mut f: impl FnMut()) -> u64 {
        let busy = ticks(|| repeat(reps, &mut f));
        let idle = ticks(|| repeat(reps, &mut || core::hint::black_box(())));
        let net = busy.saturating_sub(idle);
        let den = self.calib_ticks * u64::from(reps.max(1));
        (net * self.calib_insns + den / 2) / den
    }
}

#[inline(never)]
fn repeat(reps: u32, f: &mut impl FnMut()) {
    for _ in 0..reps {
        f();
    }
}

/// Minimum, mean and maximum of per-state instruction counts.
#[derive(Clone, Copy, Debug, Default)]
pub struct Spread {
    /// Smallest count.
    pub min: u64,
    /// Mean count, rounded.
    pub mean: u64,
    /// Largest count.
    pub max: u64,
}

impl InsnCounter {
    /// Instructions of `f(state)` for every state (`reps` calls each), summarised.
    pub fn over<T>(&self, reps: u32, states: &[T], mut f: impl FnMut(&T)) -> Spread {
        let mut s = Spread {
            min: u64::MAX,
            ..Spread::default()
        };
        let mut sum = 0;
        for state in states {
            let n = self.per_call(reps, || f(core::hint::black_box(state)));
            s.min = s.min.min(n);
            s.max = s.max.max(n);
            sum += n;
        }
        let count = states.len().max(1) as u64;
        s.mean = (sum + count / 2) / count;
        if states.is_empty() {
            s.min = 0;
        }
        s
    }
}

/// Prints `metric <name>_{min,mean,max} <n>` lines on the semihosting stderr.
pub fn report_spread(name: &str, s: Spread) {
    cortex_m_semihosting::heprintln!("metric {}_min {}", name, s.min);
    cortex_m_semihosting::heprintln!("metric {}_mean {}", name, s.mean);
    cortex_m_semihosting::heprintln!("metric {}_max {}", name, s.max);
}

/// Prints one `metric <name> <value>` line on the semihosting stderr.
pub fn metric(name: &str, value: impl core::fmt::Display) {
    cortex_m_semihosting::heprintln!("metric {} {}", name, value);
}

/// A small xorshift generator for on-chip self-checks (integers only).
pub struct XorShift(pub u32);

impl XorShift {
    /// The next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.0 = x;
        x
    }

    /// Uniform-ish integer in `[lo, hi]` (modulo bias is irrelevant here).
    pub fn range(&mut self, lo: i32, hi: i32) -> i32 {
        let span = (hi as i64 - lo as i64 + 1) as u64;
        (lo as i64 + (u64::from(self.next_u32()) % span) as i64) as i32
    }

    /// A Q16.16 state: positions within +-12 m, and one in eight coordinates far outside
    /// (+-200 m) so that the input clamps are exercised too.
    pub fn state_q16(&mut self) -> [i32; 8] {
        core::array::from_fn(|_| {
            if self.next_u32().is_multiple_of(8) {
                self.range(-200 << 16, 200 << 16)
            } else {
                self.range(-12 << 16, 12 << 16)
            }
        })
    }
}

/// How many of the golden states and `random` pseudo-random states (from `seed`) give equal
/// outputs from the two paths `f` returns, and how many were tried.
pub fn identical_on<T: PartialEq>(
    random: u32,
    seed: u32,
    mut f: impl FnMut(&[i32; 8]) -> (T, T),
) -> (u32, u32) {
    let total = crate::golden::COUNT as u32 + random;
    let mut rng = XorShift(seed);
    let mut same = 0;
    for k in 0..total {
        let s = match crate::golden::Q16.get(k as usize) {
            Some(s) => *s,
            None => rng.state_q16(),
        };
        let (a, b) = f(&s);
        same += u32::from(a == b);
    }
    (same, total)
}

/// Reports the stack one inference needs, what a semihosting print needs, and the whole run's
/// high-water mark: the `stack_*` metrics `cargo xtask firmware` checks.
pub fn report_stacks<R>(paint: &StackPaint, infer_once: impl FnOnce() -> R) {
    let (_, stack) = stack_probe(infer_once);
    metric("stack_inference", stack);
    let ((), print_stack) = stack_probe(|| metric("probe", 0));
    metric("stack_semihosting_print", print_stack);
    metric("stack_high_water", paint.high_water());
}
