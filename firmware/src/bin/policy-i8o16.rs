//! An int8 model with an int16 output layer (`i8a16o16` or `i8o16`, `WDRQ_MODEL_I8A16O16`) on
//! the golden states: the DSP kernels (`SMLAD` hidden layers, `SMLALD` output layer) on cores
//! that have them (mps2-an386), policy-core's portable integer path otherwise (lm3s6965evb).
//! Both print the same lines, which must equal the host's portable fixed-point inference bit
//! for bit.
//!
//! On DSP cores the image also checks, on the chip, that the DSP kernels equal the portable
//! path on every golden state and on 512 pseudo-random states, and that the output layer's
//! requantisation equals policy-core's on 100000 random operands (exit status 3 otherwise).
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use wdrq_firmware::board::{self, metric, report_spread, InsnCounter, StackPaint};
use wdrq_firmware::report::print_fixed;
use wdrq_firmware::{golden, load, models, status, ARCH};

/// The model, in flash (`.rodata`).
#[no_mangle]
static WDRQ_MODEL_I8A16O16: [u8; models::I8A16O16_LEN] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/model-i8a16o16.wdrq"));

/// Repetitions per state when counting instructions.
const REPS: u32 = 16;

#[entry]
fn main() -> ! {
    let paint = StackPaint::paint();
    let cp = cortex_m::Peripherals::take().unwrap();
    let counter = InsnCounter::new(cp.SYST);
    metric("insn_per_tick_x1000", counter.milli_insns_per_tick());

    #[cfg(wdrq_dsp)]
    let (model, load_stack) = board::stack_probe(|| load::dsp_wide_model(&WDRQ_MODEL_I8A16O16));
    #[cfg(not(wdrq_dsp))]
    let (model, load_stack) = board::stack_probe(|| load::wide_model(&WDRQ_MODEL_I8A16O16));
    let model = model.unwrap_or_else(|e| load::reject(e));
    metric("stack_model_load", load_stack);
    hprintln!(
        "wdrq policy-i8o16 model={:08x} quant={} arch={} states={}",
        model.id,
        model.quant,
        ARCH,
        golden::COUNT
    );

    #[cfg(wdrq_dsp)]
    {
        metric("kernel", "smlad+smlald");
        for (name, s) in golden::NAMES.iter().zip(&golden::Q16) {
            print_fixed(name, &model.net.q_values(s));
        }
        hprintln!("end");
        let (same, total) = board::identical_on(512, 0x5bd1_e995, |s| {
            (
                model.net.q_values(s),
                model.net.portable().q_values_portable(s),
            )
        });
        metric("selfcheck_dsp_identical", same);
        metric("selfcheck_dsp_total", total);
        // The output layer's i64 requantisation (with its i128 fallback) against policy-core's
        // i128 rule, over accumulators of every magnitude.
        let mut rng = board::XorShift(0x0bad_5eed);
        let mut rq_same = 0;
        const RQ: u32 = 100_000;
        for n in 0..RQ {
            let wide = (u64::from(rng.next_u32()) << 32 | u64::from(rng.next_u32())) as i64;
            let acc = match n {
                0 => i64::MIN,
                1 => i64::MAX,
                _ => wide >> (rng.next_u32() % 64),
            };
            let m = (rng.next_u32() % 32767 + 1) as i32;
            let shift = 1 + (n % 62) as u8;
            let fast = wdrq_firmware::requant::requantize_wide(acc, m, shift);
            if fast == policy_core::fixed::requantize_i128(acc, m, shift) {
                rq_same += 1;
            }
        }
        metric("selfcheck_requant_wide_identical", rq_same);
        metric("selfcheck_requant_wide_total", RQ);
        let dsp = counter.over(REPS, &golden::Q16, |s| {
            core::hint::black_box(model.net.q_values(s));
        });
        report_spread("insns", dsp);
        let portable = counter.over(REPS, &golden::Q16, |s| {
            core::hint::black_box(model.net.portable().q_values_portable(s));
        });
        report_spread("insns_portable", portable);
        board::report_stacks(&paint, || {
            core::hint::black_box(model.net.q_values(core::hint::black_box(&golden::Q16[0])))
        });
        board::exit(if same == total && rq_same == RQ {
            status::OK
        } else {
            status::SELF_CHECK_FAILED
        })
    }

    #[cfg(not(wdrq_dsp))]
    {
        metric("kernel", "portable");
        for (name, s) in golden::NAMES.iter().zip(&golden::Q16) {
            print_fixed(name, &model.net.q_values_portable(s));
        }
        hprintln!("end");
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
}
