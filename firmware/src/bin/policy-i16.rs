//! int16 inference on the golden states: policy-core's portable integer path (int16 weights
//! and activations, `i64` accumulators); no floating point anywhere.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use policy_core::fixed::Int16;
use wdrq_firmware::board::{self, metric, report_spread, InsnCounter, StackPaint};
use wdrq_firmware::report::print_fixed;
use wdrq_firmware::{golden, load, models, status, ARCH};

/// The int16 model, in flash (`.rodata`).
#[no_mangle]
static WDRQ_MODEL_I16: [u8; models::I16_LEN] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/model-i16.wdrq"));

/// Repetitions per state when counting instructions.
const REPS: u32 = 16;

#[entry]
fn main() -> ! {
    let paint = StackPaint::paint();
    let cp = cortex_m::Peripherals::take().unwrap();
    let counter = InsnCounter::new(cp.SYST);
    metric("insn_per_tick_x1000", counter.milli_insns_per_tick());
    let (model, load_stack) = board::stack_probe(|| load::int_model::<Int16>(&WDRQ_MODEL_I16));
    let model = model.unwrap_or_else(|e| load::reject(e));
    metric("stack_model_load", load_stack);
    hprintln!(
        "wdrq policy-i16 model={:08x} quant={} arch={} states={}",
        model.id,
        model.quant,
        ARCH,
        golden::COUNT
    );
    for (name, s) in golden::NAMES.iter().zip(&golden::Q16) {
        print_fixed(name, &model.net.q_values_portable(s));
    }
    hprintln!("end");
    metric("kernel", "policy-core-portable-i16");
    let spread = counter.over(REPS, &golden::Q16, |s| {
        core::hint::black_box(model.net.q_values_portable(s));
    });
    report_spread("insns", spread);
    board::report_stacks(&paint, || {
        core::hint::black_box(
            model
                .net
                .q_values_portable(core::hint::black_box(&golden::Q16[0])),
        )
    });
    board::exit(status::OK)
}
