//! Host SIMD: the explicit AVX2/FMA kernels of the float network ([`mlp`]) and of the
//! fixed-point networks ([`dot`]), for x86-64 with `std` (runtime feature detection). Each
//! gives the portable path's results bit for bit; the portable code stays the reference.

pub(crate) mod dot;
pub(crate) mod mlp;
