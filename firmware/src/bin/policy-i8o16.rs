//! An int8 model with an int16 output layer (`i8a16o16` or `i8o16`, `WDRQ_MODEL_I8A16O16`) on
//! the golden states: the DSP kernels (`SMLAD` hidden layers, `SMLALD` output layer) on cores
//! that have them (mps2-an386), policy-core's portable integer path otherwise (lm3s6965evb).
//! Both print the same lines, which must equal the host's portable fixed-point inference bit
//! for bit.
//!
//! On DSP cores the image also checks, on the chip, that the DSP kernels equal the portable
//! path on every golden state and on 512 pseudo-random states, and that the output layer's
//! requantization equals policy-core's on 100000 random operands (exit status 3 otherwise).
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use wdrq_firmware::{load, models, run};

/// The model, in flash (`.rodata`).
#[no_mangle]
static WDRQ_MODEL_I8A16O16: [u8; models::I8A16O16_LEN] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/model-i8a16o16.wdrq"));

#[entry]
fn main() -> ! {
    let (paint, counter) = run::start();
    #[cfg(wdrq_dsp)]
    let model = run::load_or_reject(|| load::dsp_wide_model(&WDRQ_MODEL_I8A16O16));
    #[cfg(not(wdrq_dsp))]
    let model = run::load_or_reject(|| load::wide_model(&WDRQ_MODEL_I8A16O16));
    run::print_header("policy-i8o16", &model);

    #[cfg(wdrq_dsp)]
    {
        use wdrq_firmware::board::{self, metric};
        use wdrq_firmware::{golden, status};

        metric("kernel", "smlad+smlald");
        run::print_golden_fixed(|s| model.net.q_values(s));
        let (same, total) = board::identical_on(512, 0x5bd1_e995, |s| {
            (
                model.net.q_values(s),
                model.net.portable().q_values_portable(s),
            )
        });
        metric("selfcheck_dsp_identical", same);
        metric("selfcheck_dsp_total", total);
        // The output layer's i64 requantization (with its i128 fallback) against policy-core's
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
            let fast = policy_core::arm::requant::requantize_wide(acc, m, shift);
            if fast == policy_core::fixed::requantize_i128(acc, m, shift) {
                rq_same += 1;
            }
        }
        metric("selfcheck_requant_wide_identical", rq_same);
        metric("selfcheck_requant_wide_total", RQ);
        run::count(&counter, "insns", &golden::Q16, |s| model.net.q_values(s));
        run::count(&counter, "insns_portable", &golden::Q16, |s| {
            model.net.portable().q_values_portable(s)
        });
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
    run::single_path("portable", &paint, &counter, |s| {
        model.net.q_values_portable(s)
    })
}
