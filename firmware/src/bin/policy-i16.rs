//! int16 inference on the golden states: policy-core's portable integer path (int16 weights
//! and activations, `i64` accumulators); no floating point anywhere.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use policy_core::fixed::Int16;
use wdrq_firmware::{load, models, run};

/// The int16 model, in flash (`.rodata`).
#[no_mangle]
static WDRQ_MODEL_I16: [u8; models::I16_LEN] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/model-i16.wdrq"));

#[entry]
fn main() -> ! {
    let (paint, counter) = run::start();
    let model = run::load_or_reject(|| load::int_model::<Int16>(&WDRQ_MODEL_I16));
    run::print_header("policy-i16", &model);
    run::single_path("policy-core-portable-i16", &paint, &counter, |s| {
        model.net.q_values_portable(s)
    })
}
