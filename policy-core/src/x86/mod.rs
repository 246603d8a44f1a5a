//! Host SIMD: the explicit AVX2/FMA kernels of the float network ([`mlp`]) and of the
//! fixed-point networks ([`dot`]), on every x86-64 build, chosen at run time by [`cpu`] (no
//! `std` needed). The integer kernels give the portable path's results bit for bit; the float
//! kernel fuses its multiply-adds, so its bits are its own (`docs/DETERMINISM.md`). The
//! portable code stays the reference.

pub(crate) mod cpu;
pub(crate) mod dot;
pub(crate) mod mlp;
