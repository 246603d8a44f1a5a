//! Boot-time rejection of a damaged model: embeds the int8 fixture with bit 0 of its middle
//! payload byte flipped (done by `build.rs`), validates it like every image does at boot, and
//! must print policy-core's error and exit with status 2 (`status::MODEL_REJECTED`) instead of
//! running inference on garbage.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use policy_core::fixed::Int8;
use wdrq_firmware::{board, load, models, status};

/// The damaged int8 model, in flash.
#[no_mangle]
static WDRQ_MODEL_I8_CORRUPT: [u8; models::I8_LEN] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/model-i8-corrupt.wdrq"));

#[entry]
fn main() -> ! {
    hprintln!(
        "wdrq corrupt-model: int8 model with bit 0 of byte {} flipped",
        models::CORRUPT_BYTE
    );
    match load::int_model::<Int8>(&WDRQ_MODEL_I8_CORRUPT) {
        Ok(_) => {
            hprintln!("model accepted (the corruption went unnoticed)");
            board::exit(status::SELF_CHECK_FAILED)
        }
        Err(e) => {
            hprintln!("model rejected: {}", e);
            board::exit(status::MODEL_REJECTED)
        }
    }
}
