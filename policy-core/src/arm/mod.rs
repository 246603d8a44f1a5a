//! Cortex-M kernels for the paper network, bit-identical to the portable paths.
//!
//! [`Network`](crate::network::Network) picks them on the targets that have the hardware, so
//! the Rust firmware and the C library (`policy-ffi`) run the same kernels:
//! * `dsp` and `dsp_wide`: int8 layers with `SMLAD` / `SMLALD` (ARMv7E-M, `wdrq_dsp`);
//! * `fpu`: f32 layers with register-blocked `VMLA.F32` (FPv4-SP, `wdrq_fpu`);
//! * [`requant`]: the integer identities the DSP kernels rely on, plain Rust on every target so
//!   the host tests can check them against policy-core's rules.
//!
//! The first three exist only on their targets, so these docs, built on the host, show
//! `requant` alone.

#[cfg(wdrq_dsp)]
pub mod dsp;
#[cfg(wdrq_dsp)]
pub mod dsp_wide;
#[cfg(wdrq_fpu)]
pub mod fpu;
pub mod requant;
