//! int8 inference on the golden states: the DSP (`SMLAD`) kernel on cores that have it
//! (mps2-an386), policy-core's portable integer path otherwise (lm3s6965evb). Both print the
//! same lines, which must equal the host's portable fixed-point inference bit for bit.
//!
//! On DSP cores the image also checks, on the chip, that the DSP kernel equals the portable
//! path on every golden state and on 512 pseudo-random states (for the int8 model and for an
//! int8-weight model with 16-bit activations, `WDRQ_MODEL_I8A16`), and that its requantization
//! and input-quantization rules equal policy-core's on 100000 random operands each (exit
//! status 3 otherwise).
#![no_std]
#![no_main]

use cortex_m_rt::entry;
#[cfg(wdrq_dsp)]
use cortex_m_semihosting::hprintln;
#[cfg(not(wdrq_dsp))]
use policy_core::fixed::Int8;
#[cfg(wdrq_dsp)]
use wdrq_firmware::board::{self, metric};
#[cfg(wdrq_dsp)]
use wdrq_firmware::report::print_fixed;
#[cfg(wdrq_dsp)]
use wdrq_firmware::{golden, status};
use wdrq_firmware::{load, models, run};

/// The int8 model, in flash (`.rodata`).
#[no_mangle]
static WDRQ_MODEL_I8: [u8; models::I8_LEN] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/model-i8.wdrq"));

/// An int8-weight model with 16-bit activations, in flash: only the DSP image runs it, to check
/// the kernel's 16-bit path on the chip (the 8-bit path is the one printed).
#[cfg(wdrq_dsp)]
#[no_mangle]
static WDRQ_MODEL_I8A16: [u8; models::I8A16_LEN] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/model-i8a16.wdrq"));

#[entry]
fn main() -> ! {
    let (paint, counter) = run::start();
    #[cfg(wdrq_dsp)]
    let model = run::load_or_reject(|| load::dsp_int8_model(&WDRQ_MODEL_I8));
    #[cfg(not(wdrq_dsp))]
    let model = run::load_or_reject(|| load::int_model::<Int8>(&WDRQ_MODEL_I8));
    run::print_header("policy-i8", &model);

    #[cfg(wdrq_dsp)]
    {
        metric("kernel", "smlad");
        let mut ok = true;
        for (name, s) in golden::NAMES.iter().zip(&golden::Q16) {
            let out = model.net.q_values(s);
            if out != model.net.portable().q_values_portable(s) {
                hprintln!(
                    "{} MISMATCH between the DSP kernel and the portable path",
                    name
                );
                ok = false;
            }
            print_fixed(name, &out);
        }
        hprintln!("end");
        let mut rng = board::XorShift(0x2545_f491);
        let mut same = 0;
        let mut hidden_clamped = 0;
        const RANDOM: u32 = 512;
        for _ in 0..RANDOM {
            let s = rng.state_q16();
            let out = model.net.q_values(&s);
            let reference = model.net.portable().q_values_portable(&s);
            if out == reference {
                same += 1;
            }
            let mut input_clamps = 0;
            model.net.portable().quantize_input(&s, &mut input_clamps);
            if reference.clamps > input_clamps {
                hidden_clamped += 1;
            }
        }
        metric("selfcheck_dsp_random_identical", same);
        metric("selfcheck_dsp_random_total", RANDOM);
        metric("selfcheck_dsp_random_with_layer_clamps", hidden_clamped);
        // The 16-bit-activation kernel on the same golden and pseudo-random states.
        let wide = load::dsp_int8_model(&WDRQ_MODEL_I8A16).unwrap_or_else(|e| load::reject(e));
        let (wide_same, wide_total) = board::identical_on(RANDOM, 0x9e37_79b9, |s| {
            (
                wide.net.q_values(s),
                wide.net.portable().q_values_portable(s),
            )
        });
        metric("selfcheck_dsp_a16_quant", wide.quant);
        metric("selfcheck_dsp_a16_identical", wide_same);
        metric("selfcheck_dsp_a16_total", wide_total);
        ok &= wide_same == wide_total && wide.quant == "i8a16";
        let mut rq_same = 0;
        const RQ: u32 = 100_000;
        for n in 0..RQ {
            let v = match n {
                0 => i32::MIN,
                1 => i32::MAX,
                _ => rng.next_u32() as i32 >> (rng.next_u32() % 32),
            };
            let m = (rng.next_u32() >> 1).max(1) as i32;
            let shift = 1 + (n % 62) as u8;
            let fast = policy_core::arm::requant::requantize(v, m, shift);
            if fast == policy_core::fixed::requantize_i64(i64::from(v), m, shift) {
                rq_same += 1;
            }
        }
        metric("selfcheck_requant_identical", rq_same);
        metric("selfcheck_requant_total", RQ);
        // The i64 input step against policy-core's i128 one, over the whole i32 range.
        let mut in_same = 0;
        for n in 0..RQ {
            let (s, off) = match n {
                0 => (i32::MIN, i32::MAX),
                1 => (i32::MAX, i32::MIN),
                _ => (
                    rng.next_u32() as i32,
                    rng.next_u32() as i32 >> (rng.next_u32() % 32),
                ),
            };
            let m = if n < 2 {
                i32::MAX
            } else {
                (rng.next_u32() >> 1).max(1) as i32
            };
            let shift = 1 + (n % 62) as u8;
            let fast = policy_core::arm::requant::quantize_one(s, off, m, shift);
            let reference =
                policy_core::fixed::requantize_i128(i64::from(s) - i64::from(off), m, shift);
            if fast == reference {
                in_same += 1;
            }
        }
        metric("selfcheck_input_identical", in_same);
        metric("selfcheck_input_total", RQ);
        ok &= same == RANDOM && rq_same == RQ && in_same == RQ;

        run::count(&counter, "insns", &golden::Q16, |s| model.net.q_values(s));
        // The 16-bit-activation path (int8 weights), for users who flash an i8a16 model.
        run::count(&counter, "insns_a16", &golden::Q16, |s| {
            wide.net.q_values(s)
        });
        run::count(&counter, "insns_portable", &golden::Q16, |s| {
            model.net.portable().q_values_portable(s)
        });
        board::report_stacks(&paint, || {
            core::hint::black_box(model.net.q_values(core::hint::black_box(&golden::Q16[0])))
        });
        board::exit(if ok {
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
