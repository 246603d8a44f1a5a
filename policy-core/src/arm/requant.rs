//! The rounding identities the DSP kernels compute, each equal to policy-core's one rule
//! `R(v; m, shift) = (v * m + 2^(shift-1)) >> shift` on the ranges the kernels see.
//!
//! Plain Rust, so it builds everywhere: the host tests (`tests/arm_requant.rs`) check every
//! rule against policy-core's on random and extreme operands, and the firmware's `policy-i8`
//! repeats the check on 100000 random operands each, on the chip.

use crate::fixed::{requantize_i128, requantize_i64};
use crate::layout::InputRecord;

/// The kernel's fast requantization needs `shift >= FAST_SHIFT_MIN` (see [`requantize`]).
pub const FAST_SHIFT_MIN: i32 = 17;

/// `floor((p + 2^(shift-1)) / 2^shift)` without forming `p + 2^(shift-1)`, for
/// `1 <= shift <= 63` and `p < i64::MAX`.
///
/// With `q = p >> (shift - 1)` (floor) and `p = q * 2^(shift-1) + r`, `0 <= r < 2^(shift-1)`:
/// `(p + 2^(shift-1)) / 2^shift = (q + 1) / 2 + r / 2^shift` and `r / 2^shift < 1/2`, so the
/// floor is `floor((q + 1) / 2) = (q + 1) >> 1`.
#[inline(always)]
pub fn round_shift(p: i64, shift: u8) -> i64 {
    ((p >> (shift - 1)) + 1) >> 1
}

/// `R(v; m, shift)` of policy-core, equal to `requantize_i64(v, m, shift)` for `|v| <= 2^31`,
/// `0 < m < 2^31`, `1 <= shift <= 62` (the ranges policy-core validates; its model format keeps
/// `m < 2^15`).
///
/// For `shift >= 17`, `floor(P / 2^(shift-1)) = floor(floor(P / 2^16) / 2^(shift-17))` (floors
/// of floors), so the result is [`round_shift`]`(P >> 16, shift - 16)`. With `m < 2^15`,
/// `P >> 16` is exactly `SMULWB v, m`, so the assembly is `SMULWB`, `ASR #(shift - 17)`,
/// `ADDS #1`, `ASRS #1`. `|P| < 2^62` keeps every step in range.
#[inline(always)]
pub fn requantize(v: i32, m: i32, shift: u8) -> i64 {
    let p = i64::from(v) * i64::from(m);
    if i32::from(shift) >= FAST_SHIFT_MIN {
        round_shift(p >> 16, shift - 16)
    } else {
        round_shift(p, shift)
    }
}

/// policy-core's input step `clamp(R(s - offset; m, shift), -max, max)` (computed there in
/// `i128`) in `i64`: `|s - offset| < 2^32` and `m < 2^31` give `|P| < 2^63 - 2^32`, so
/// [`round_shift`] applies, and the exact result always fits `i64`, so policy-core's clamp to
/// the `i64` range never acts.
#[inline(always)]
pub fn quantize_one(s: i32, offset: i32, m: i32, shift: u8) -> i64 {
    round_shift((i64::from(s) - i64::from(offset)) * i64::from(m), shift)
}

/// The assembly's out-of-line path for hidden layers whose shift is below 17 (not produced by
/// policy-core's quantizer for hidden layers, but valid): `min(R(acc; m, shift), i32::MAX)` for
/// `acc >= 0`; the caller clamps to the activation range and counts the clamp.
#[cfg(wdrq_dsp)]
#[no_mangle]
extern "C" fn wdrq_requant_slow(acc: i32, m: i32, shift: u32) -> i32 {
    requantize(acc, m, shift as u8).min(i64::from(i32::MAX)) as i32
}

/// Quantizes a Q16.16 state like `FixedMlp::quantize_input` (same records, same clamps).
pub fn quantize_input(
    records: &[u8],
    state_q16: &[i32; 8],
    act_max: i32,
    clamps: &mut u32,
) -> [i16; 8] {
    let max = i64::from(act_max);
    core::array::from_fn(|i| {
        let rec = InputRecord::read(records, i);
        let v = quantize_one(state_q16[i], rec.offset, rec.multiplier, rec.shift);
        if v > max {
            *clamps = clamps.saturating_add(1);
            max as i16
        } else if v < -max {
            *clamps = clamps.saturating_add(1);
            -max as i16
        } else {
            v as i16
        }
    })
}

/// policy-core's rounding rule for an `i64` accumulator: the `i64` product where it is exact.
#[inline(always)]
pub fn requantize_wide(acc: i64, m: i32, shift: u8) -> i64 {
    // |acc| < 2^47 and 0 < m < 2^15 keep |acc * m| + 2^(shift-1) below 2^63 for shift <= 62.
    if acc.unsigned_abs() < 1 << 47 && (0..1 << 15).contains(&m) {
        requantize_i64(acc, m, shift)
    } else {
        requantize_i128(acc, m, shift)
    }
}
