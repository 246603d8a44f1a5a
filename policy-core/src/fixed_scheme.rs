//! The integer arithmetic the fixed-point networks are made of: Q16.16 states, the
//! requantization records and rounding rules, and the two weight schemes ([`Int8`],
//! [`Int16`]). The portable networks (`fixed`) and the x86 kernels (`x86`) both follow these
//! rules, so they live below both (re-exported from `fixed`).

/// Bytes of one input-quantization record (layout: [`crate::layout::input_record`]).
pub const INPUT_RECORD_BYTES: usize = crate::layout::input_record::LEN;
pub use crate::layout::MAX_BIAS_EXPONENT;

/// The exponent byte that ends an int8 bias blob, as a shift count (0 for an empty blob; the
/// mask keeps an unvalidated byte from overflowing the shift).
#[inline(always)]
pub fn int8_bias_exponent(blob: &[u8]) -> u32 {
    blob.last().map_or(0, |&e| u32::from(e) & 31)
}

/// Bytes of one channel's requantization multiplier (a positive `i16`) in a layer's requant blob.
pub const REQUANT_MULTIPLIER_BYTES: usize = 2;

/// Bytes of a layer's requant blob: one multiplier (`1..=32767`, stored as `i16`) per output
/// channel, then the layer's shift (format version 2; version 1 had an `i32` multiplier and a
/// shift per channel).
///
/// 15 bits lose nothing that matters: the quantizer picks each channel's weight scale so that its
/// factor is exactly `m * 2^-shift` (`quantize::layer_shift`), so the multiplier's resolution
/// only restricts the weight scales to a fine grid, not the arithmetic. (15 rather than 16 bits
/// let a Cortex-M4 requantize with one `SMULWB`, a signed 32 x 16 multiply.)
pub const fn requant_bytes(outputs: usize) -> usize {
    REQUANT_MULTIPLIER_BYTES * outputs + 1
}

/// Channel `channel`'s multiplier and the layer's shift, from a requant blob that
/// [`crate::fixed::FixedMlp::new`] (or [`crate::model::ModelView`]) validated; out-of-range channels panic.
#[inline(always)]
pub fn requant_record(requant: &[u8], channel: usize) -> (i32, u8) {
    let at = REQUANT_MULTIPLIER_BYTES * channel;
    (
        i32::from(i16::from_le_bytes([requant[at], requant[at + 1]])),
        requant[requant.len() - 1],
    )
}

/// Converts a float to Q16.16 with round-to-nearest and saturation (host-side helper).
pub fn to_q16(value: f32) -> i32 {
    let scaled = libm::roundf(value * 65536.0);
    if scaled.is_nan() {
        0
    } else if scaled >= i32::MAX as f32 {
        i32::MAX
    } else if scaled <= i32::MIN as f32 {
        i32::MIN
    } else {
        scaled as i32
    }
}

/// The single rounding rule of this module, in `i64` (see the module docs for the bounds).
#[inline(always)]
pub fn requantize_i64(value: i64, multiplier: i32, shift: u8) -> i64 {
    let product = value.wrapping_mul(multiplier as i64);
    product.wrapping_add(1i64 << (shift - 1)) >> shift
}

/// The single rounding rule of this module, in `i128` for wide accumulators.
#[inline(always)]
pub fn requantize_i128(value: i64, multiplier: i32, shift: u8) -> i64 {
    let product = value as i128 * multiplier as i128;
    let rounded = (product + (1i128 << (shift - 1))) >> shift;
    rounded.clamp(i64::MIN as i128, i64::MAX as i128) as i64
}

/// Which integer weight format a [`crate::fixed::FixedMlp`] reads.
pub trait FixedScheme: Copy + core::fmt::Debug {
    /// Bytes per weight.
    const WEIGHT_BYTES: usize;
    /// Bytes of a layer's bias blob for `outputs` channels.
    fn bias_bytes(outputs: usize) -> usize;
    /// Largest bias magnitude in accumulator units.
    const BIAS_MAX: i64;
    /// Largest weight magnitude (symmetric quantization).
    const WEIGHT_MAX: i64;
    /// Dot product of one output-major weight row with the activations.
    fn dot(row: &[u8], x: &[i16]) -> i64;
    /// Channel `channel`'s bias in accumulator units, from a validated bias blob.
    fn bias(blob: &[u8], channel: usize) -> i64;
    /// Applies the rounding rule with a product wide enough for this scheme.
    fn requantize(acc: i64, multiplier: i32, shift: u8) -> i64;
}

/// int8 weights, `i16` bias mantissas with a per-layer exponent, `i32` accumulators.
#[derive(Debug, Clone, Copy)]
pub struct Int8;

/// int16 weights, `i64` accumulators.
#[derive(Debug, Clone, Copy)]
pub struct Int16;

impl FixedScheme for Int8 {
    const WEIGHT_BYTES: usize = 1;
    const BIAS_MAX: i64 = (i16::MAX as i64) << MAX_BIAS_EXPONENT;

    /// `i16` mantissas, then one exponent byte for the layer: `bias = mantissa << exponent`.
    fn bias_bytes(outputs: usize) -> usize {
        2 * outputs + 1
    }
    const WEIGHT_MAX: i64 = 127;

    #[inline(always)]
    fn dot(row: &[u8], x: &[i16]) -> i64 {
        // Wrapping adds never wrap for validated models (see `FixedMlp::new`); they only keep
        // debug builds from carrying overflow checks that block vectorisation.
        row.iter()
            .zip(x)
            .map(|(&w, &a)| (w as i8 as i32) * (a as i32))
            .fold(0i32, |s, p| s.wrapping_add(p)) as i64
    }

    #[inline(always)]
    fn bias(blob: &[u8], channel: usize) -> i64 {
        let mantissa = i16::from_le_bytes([blob[2 * channel], blob[2 * channel + 1]]) as i64;
        mantissa << int8_bias_exponent(blob)
    }

    #[inline(always)]
    fn requantize(acc: i64, multiplier: i32, shift: u8) -> i64 {
        requantize_i64(acc, multiplier, shift)
    }
}

impl FixedScheme for Int16 {
    const WEIGHT_BYTES: usize = 2;
    const BIAS_MAX: i64 = i64::MAX;

    /// One `i64` per channel.
    fn bias_bytes(outputs: usize) -> usize {
        8 * outputs
    }
    const WEIGHT_MAX: i64 = 32767;

    #[inline(always)]
    fn dot(row: &[u8], x: &[i16]) -> i64 {
        row.chunks_exact(2)
            .zip(x)
            .map(|(w, &a)| (i16::from_le_bytes([w[0], w[1]]) as i64) * (a as i64))
            .fold(0i64, |s, p| s.wrapping_add(p))
    }

    #[inline(always)]
    fn bias(blob: &[u8], channel: usize) -> i64 {
        let mut b = [0u8; 8];
        b.copy_from_slice(&blob[8 * channel..8 * channel + 8]);
        i64::from_le_bytes(b)
    }

    #[inline(always)]
    fn requantize(acc: i64, multiplier: i32, shift: u8) -> i64 {
        requantize_i128(acc, multiplier, shift)
    }
}

/// `clamp_count(requantize_i128(v, m, shift), 0, max, clamps)` for `v >= 0`, `max >= 0` and a
/// validated record (`m > 0`, `shift` in `1..=62`), with one 64 x 64 -> 128-bit multiply and a
/// shift below 64: for `p = v * m >= 0`, `(p + 2^(s-1)) >> s == ((p >> (s-1)) + 1) >> 1`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(crate) fn requant_hidden_wide(v: i64, m: i32, shift: u8, max: i64, clamps: &mut u32) -> i64 {
    let (v, m, k) = (v.max(0) as u64, m.max(0) as u64, shift.wrapping_sub(1) & 63);
    // Below 2^32 the product fits in 63 bits, so the common case needs no 128-bit shift.
    let r = if v >> 32 == 0 {
        (((v * m) >> k) + 1) >> 1
    } else {
        let q = ((v as u128 * m as u128) >> k) + 1;
        u64::try_from(q >> 1).unwrap_or(u64::MAX)
    };
    if r > max as u64 {
        *clamps = clamps.saturating_add(1);
        max
    } else {
        r as i64
    }
}
