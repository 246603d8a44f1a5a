//! (`calibrate`) Seeded randomness the scene generators and the calibration states draw
//! from: the generator type and per-episode seeding, shared with the trainer's simulator.
//!
//! Everything is built on `next_u64` with explicit formulas (no `rand` distribution objects
//! here), so a seed gives the same numbers on every platform and `rand` release that keeps
//! Xoshiro256++'s specified stream.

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

#[cfg(test)]
mod tests {
    use super::*;

    /// A seed and index give one stream; other seeds or indices give others.
    #[test]
    fn episode_streams_are_reproducible_and_distinct() {
        let mut a = episode_rng(7, 0);
        let first = a.next_u64();
        assert_eq!(episode_rng(7, 0).next_u64(), first);
        assert_ne!(episode_rng(7, 1).next_u64(), first);
        assert_ne!(episode_rng(8, 0).next_u64(), first);
        let u = unit_f64(&mut a);
        assert!((0.0..1.0).contains(&u), "{u}");
        assert_eq!(mix64(0), 0);
    }
}
