//! The steps every image's `main` shares: start-up, model loading, the header and golden
//! lines, instruction counts and the stack report.

use cortex_m_semihosting::hprintln;
use policy_core::fixed::FixedOutput;
use policy_core::model::ModelError;

use crate::board::{self, metric, report_spread, InsnCounter, StackPaint};
use crate::load::{self, Loaded};
use crate::report::print_fixed;
use crate::{golden, status, ARCH};

/// Repetitions per state when counting instructions.
pub const REPS: u32 = 16;

/// Paints the free stack and calibrates the instruction counter: the first thing `main` does.
pub fn start() -> (StackPaint, InsnCounter) {
    let paint = StackPaint::paint();
    let Some(cp) = cortex_m::Peripherals::take() else {
        // Only a second call could get here; the images call this once.
        board::exit(status::PANIC)
    };
    let counter = InsnCounter::new(cp.SYST);
    metric("insn_per_tick_x1000", counter.milli_insns_per_tick());
    (paint, counter)
}

/// Runs `loader`, reports its stack, and exits with `MODEL_REJECTED` (reason on stdout) if the
/// model is refused.
pub fn load_or_reject<N>(loader: impl FnOnce() -> Result<Loaded<N>, ModelError>) -> Loaded<N> {
    let (model, stack) = board::stack_probe(loader);
    let model = model.unwrap_or_else(|e| load::reject(e));
    metric("stack_model_load", stack);
    model
}

/// The first output line: `wdrq <bin> model=<id> quant=<q> arch=<arch> states=<n>`.
pub fn print_header<N>(bin: &str, model: &Loaded<N>) {
    hprintln!(
        "wdrq {} model={:08x} quant={} arch={} states={}",
        bin,
        model.id,
        model.quant,
        ARCH,
        golden::COUNT
    );
}

/// One line per golden state from an integer path, then `end`.
pub fn print_golden_fixed(infer: impl Fn(&[i32; 8]) -> FixedOutput<9>) {
    for (name, s) in golden::NAMES.iter().zip(&golden::Q16) {
        print_fixed(name, &infer(s));
    }
    hprintln!("end");
}

/// Reports `metric <name>_{min,mean,max}`: instructions of `infer` over `states`.
pub fn count<T, R>(counter: &InsnCounter, name: &str, states: &[T], infer: impl Fn(&T) -> R) {
    let spread = counter.over(REPS, states, |s| {
        core::hint::black_box(infer(s));
    });
    report_spread(name, spread);
}

/// The rest of an image whose only path is `infer` on the integer golden states: the golden
/// lines, its instruction count, the stack report, exit 0.
pub fn single_path(
    kernel: &str,
    paint: &StackPaint,
    counter: &InsnCounter,
    infer: impl Fn(&[i32; 8]) -> FixedOutput<9>,
) -> ! {
    metric("kernel", kernel);
    print_golden_fixed(&infer);
    count(counter, "insns", &golden::Q16, &infer);
    board::report_stacks(paint, || {
        core::hint::black_box(infer(core::hint::black_box(&golden::Q16[0])))
    });
    board::exit(status::OK)
}
