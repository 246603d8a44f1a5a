//! Seeded randomness: the generator type, per-episode seeding and the few sampling
//! primitives the simulator and the noise generators share.
//!
//! Everything is built on `next_u64` with explicit formulas (no `rand` distribution
//! objects), so a seed gives the same numbers on every platform and `rand` release that
//! keeps Xoshiro256++'s specified stream.

use rand::{Rng, SeedableRng};

/// The simulator's random number generator (portable Xoshiro256++).
pub type SimRng = rand::rngs::Xoshiro256PlusPlus;

/// SplitMix64 finaliser: a bijective 64-bit mixer.
pub const fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The generator for episode `index` of a run seeded with `seed`.
///
/// Both inputs go through a full mixer before `seed_from_u64`, because that function's
/// SplitMix expansion would make seeds `k` and `k + 0x9e37..` share state words.
pub fn episode_rng(seed: u64, index: u64) -> SimRng {
    let key = mix64(mix64(seed ^ 0x5851_f42d_4c95_7f2d) ^ mix64(index.wrapping_add(1)));
    SimRng::seed_from_u64(key)
}

/// Uniform `f64` in `[0, 1)` from the top 53 bits of one `next_u64`.
pub fn unit_f64<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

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
