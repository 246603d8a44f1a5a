//! Seeded randomness: the generator type, per-episode seeding (both policy-core's) and the
//! few sampling primitives the simulator and the noise generators share.
//!
//! Everything is built on `next_u64` with explicit formulas (no `rand` distribution
//! objects), so a seed gives the same numbers on every platform and `rand` release that
//! keeps Xoshiro256++'s specified stream.

use rand::Rng;

/// The generator, per-episode seeding and `[0, 1)` draws: policy-core's, which the scene
/// generators and the calibration states draw from too.
pub use policy_core::rng::{episode_rng, mix64, unit_f64, SimRng};

/// Uniform `f64` in the open interval `(0, 1)`, safe for logarithms.
pub fn open_unit_f64<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    ((rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// Uniform integer in `0..n` (`n > 0`) by multiply-shift; bias is below `n / 2^64`.
pub fn below<R: Rng + ?Sized>(rng: &mut R, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

/// Two independent standard normals from one Box-Muller transform.
pub fn normal_pair<R: Rng + ?Sized>(rng: &mut R) -> [f64; 2] {
    let r = (-2.0 * open_unit_f64(rng).ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * unit_f64(rng)).sin_cos();
    [r * c, r * s]
}

/// Laplace(0, b) by inverse CDF: `-b sgn(u) ln(1 - 2|u|)`, `u ~ U(-1/2, 1/2)` open.
pub fn laplace<R: Rng + ?Sized>(rng: &mut R, b: f64) -> f64 {
    let u = open_unit_f64(rng) - 0.5;
    -b * u.signum() * (1.0 - 2.0 * u.abs()).ln()
}
