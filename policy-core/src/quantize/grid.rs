//! The grid of requantization factors a model file can hold: `m * 2^-shift`.
//!
//! Input records keep a 31-bit multiplier per input ([`multiplier`]); layers keep a 15-bit
//! multiplier per channel and one shift per layer ([`layer_shift`], [`layer_multiplier`]).

/// `m * 2^-shift` closest to `real`, with `m` in `[2^30, 2^31)`; `None` if `shift` leaves 1..=62.
pub fn multiplier(real: f64) -> Option<(i32, u8)> {
    if !(real.is_finite() && real > 0.0) {
        return None;
    }
    let mut shift: i32 = 0;
    let mut v = real;
    while v < (1u64 << 30) as f64 {
        v *= 2.0;
        shift += 1;
        if shift > 62 {
            return None;
        }
    }
    while v >= (1u64 << 31) as f64 {
        v /= 2.0;
        shift -= 1;
    }
    let mut m = libm::round(v) as i64;
    if m == 1i64 << 31 {
        m >>= 1;
        shift -= 1;
    }
    if !(1..=62).contains(&shift) {
        return None;
    }
    Some((m as i32, shift as u8))
}

/// Largest multiplier a requant blob stores (a positive `i16`).
pub const MULTIPLIER_MAX: i32 = i16::MAX as i32;

/// The shift of a layer whose largest factor is at most `max`: the largest shift (at most 62)
/// with `max * 2^shift <= MULTIPLIER_MAX`, so that factor keeps 15 bits. `None` if `max` is not
/// positive and finite or no shift in `1..=62` fits.
pub fn layer_shift(max: f64) -> Option<u8> {
    if !(max.is_finite() && max > 0.0) {
        return None;
    }
    let shift = libm::floor(libm::log2(f64::from(MULTIPLIER_MAX) / max));
    // Guard the floor against log2 rounding at exact powers of two.
    let shift = (shift as i32..=shift as i32 + 1)
        .rev()
        .find(|&s| max * libm::exp2(f64::from(s)) <= f64::from(MULTIPLIER_MAX))?;
    (1..=62).contains(&shift).then_some(shift as u8)
}

/// The multiplier closest to `real * 2^shift` that a blob can hold (`1..=MULTIPLIER_MAX`).
pub fn layer_multiplier(real: f64, shift: u8) -> i32 {
    let m = libm::round(real * libm::exp2(f64::from(shift)));
    if m.is_nan() {
        1
    } else {
        m.clamp(1.0, f64::from(MULTIPLIER_MAX)) as i32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multiplier_represents_real_factors() {
        for real in [1e-9, 3.7e-4, 0.5, 0.999_999, 1.0, 1.5, 123.456] {
            let (m, shift) = multiplier(real).unwrap();
            assert!((1 << 30..=i32::MAX).contains(&m));
            let back = m as f64 / (1u64 << shift) as f64;
            assert!((back / real - 1.0).abs() < 1e-9, "{real} -> {back}");
        }
        assert!(multiplier(0.0).is_none());
        assert!(multiplier(-1.0).is_none());
        assert!(multiplier(f64::NAN).is_none());
        assert!(multiplier(1e30).is_none());
    }

    #[test]
    fn layer_shift_keeps_the_widest_factor_in_15_bits() {
        for max in [1e-6, 0.37, 1.0, 2.0, 123.4, 15000.0] {
            let shift = layer_shift(max).unwrap();
            let m = max * 2f64.powi(i32::from(shift));
            assert!(m <= 32767.0 && m > 16383.0, "{max}: {m}");
            assert_eq!(f64::from(layer_multiplier(max, shift)), m.round());
        }
        assert!(layer_shift(0.0).is_none());
        assert!(layer_shift(f64::NAN).is_none());
        assert!(layer_shift(1e30).is_none());
        assert_eq!(layer_multiplier(1e-30, 10), 1);
        assert_eq!(layer_multiplier(1e30, 10), MULTIPLIER_MAX);
    }
}
