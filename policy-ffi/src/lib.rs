//! C ABI over policy-core, for firmware written in C and control code written in C++.
//!
//! The library allocates nothing and keeps no global state. A model stays where the caller
//! put it (a `const` array in flash, say): [`wdrq_model_init`] validates it once (envelope,
//! CRC-32, shapes, weight format, every header field) and writes a validated view into a
//! [`WdrqModel`] the caller provides; [`wdrq_run`] then answers a state the way the wdrq
//! server does (policy-core's `query::Policy::answer`: the same accepted range, the same
//! terminal handling, the same status codes), and [`wdrq_run_q16`] runs an integer network
//! on a Q16.16 state without touching floating point. On Cortex-M4 targets the network is
//! policy-core's DSP (int8) or FPU (f32) kernel, as in the Rust firmware.
//!
//! Every pointer is checked: a null pointer, a short buffer, a misaligned or uninitialised
//! model storage is an error code, never undefined behaviour. The model bytes must stay
//! valid and unchanged while a [`WdrqModel`] that was initialised from them is used. An
//! initialised storage is only read, so any number of threads may run it at once; only the
//! inits write it (the header states this for C, and the `c_host` test runs one model from
//! several threads).
//!
//! The items' docs are the header's comments, so they are written in C terms (no rustdoc
//! links, preconditions in C words); cbindgen.toml holds the header's general notes.
//!
//! The header `include/wdrq.h` (repository root) is generated from this crate by cbindgen (the `header` test
//! fails when the committed file differs; `WDRQ_BLESS=1` rewrites it).
#![no_std]
#![deny(missing_docs)]
#![forbid(unsafe_op_in_unsafe_fn)]

// On a host the static library links std for its panic runtime; on bare metal the handler
// below is the library's own. Validated inputs cannot reach a panic (policy-core checks every
// bound at load), so neither runs in practice.
#[cfg(not(target_os = "none"))]
extern crate std;

mod abi;
pub mod status;
mod text;
mod types;

pub use abi::*;
pub use status::*;
pub use types::*;

/// Stops the core: a panic is a bug, and a C caller has no way to catch it.
#[cfg(target_os = "none")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}
