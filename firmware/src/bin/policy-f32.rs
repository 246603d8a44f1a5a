//! f32 inference on the golden states (Cortex-M4F, single-precision FPU).
//!
//! policy-core's float path on a target without `std` is its portable one: separate
//! multiplies and adds in a fixed order, no FMA contraction (Rust never contracts), so the
//! Q-values equal the host's `F32Mlp::q_values_portable` bit for bit; the lines print each
//! Q-value's IEEE-754 bits and its shortest round-trip decimal.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use policy_core::actions::policy_action;
use wdrq_firmware::board::{self, metric};
use wdrq_firmware::report::Floats;
use wdrq_firmware::{golden, load, models, run, status};

/// The f32 model, in flash (`.rodata`).
#[no_mangle]
static WDRQ_MODEL_F32: [u8; models::F32_LEN] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/model-f32.wdrq"));

/// policy-core's network itself on targets without the FPU kernel (soft float; not run).
#[cfg(not(wdrq_fpu))]
trait Portable {
    fn portable(&self) -> &Self;
}

#[cfg(not(wdrq_fpu))]
impl Portable for load::F32Net {
    fn portable(&self) -> &Self {
        self
    }
}

#[entry]
fn main() -> ! {
    let (paint, counter) = run::start();
    #[cfg(wdrq_fpu)]
    let model = run::load_or_reject(|| load::fast_f32_model(&WDRQ_MODEL_F32));
    #[cfg(not(wdrq_fpu))]
    let model = run::load_or_reject(|| load::f32_model(&WDRQ_MODEL_F32));
    run::print_header("policy-f32", &model);
    let states: [[f32; 8]; golden::COUNT] =
        core::array::from_fn(|k| golden::F32_BITS[k].map(f32::from_bits));
    let mut ok = true;
    for (name, s) in golden::NAMES.iter().zip(&states) {
        let q = model.net.q_values(s);
        if q.map(f32::to_bits) != model.net.portable().q_values_portable(s).map(f32::to_bits) {
            hprintln!(
                "{} MISMATCH between the register-blocked kernel and the portable path",
                name
            );
            ok = false;
        }
        hprintln!(
            "{} action={} q={}",
            name,
            policy_action(&q, false),
            Floats(&q)
        );
    }
    hprintln!("end");
    metric(
        "kernel",
        if cfg!(wdrq_fpu) {
            "register-blocked-vmla"
        } else {
            "policy-core-portable-f32"
        },
    );
    // Pseudo-random states (positions within +-12 m, some far outside) against policy-core.
    let mut rng = board::XorShift(0x9e37_79b9);
    const RANDOM: u32 = 256;
    let mut same = 0;
    for _ in 0..RANDOM {
        let s = rng.state_q16().map(|v| v as f32 / 65536.0);
        if model.net.q_values(&s).map(f32::to_bits)
            == model.net.portable().q_values_portable(&s).map(f32::to_bits)
        {
            same += 1;
        }
    }
    metric("selfcheck_f32_random_identical", same);
    metric("selfcheck_f32_random_total", RANDOM);
    ok &= same == RANDOM;
    run::count(&counter, "insns", &states, |s| model.net.q_values(s));
    run::count(&counter, "insns_portable", &states, |s| {
        model.net.portable().q_values_portable(s)
    });
    board::report_stacks(&paint, || {
        core::hint::black_box(model.net.q_values(core::hint::black_box(&states[0])))
    });
    board::exit(if ok {
        status::OK
    } else {
        status::SELF_CHECK_FAILED
    })
}
