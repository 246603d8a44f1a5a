//! The integer identities of the Cortex-M DSP kernels (`arm::requant`) against policy-core's
//! rules, on the host: random operands over the ranges the kernels see, and their edges.

use policy_core::arm::requant::{
    quantize_input, quantize_one, requantize, requantize_wide, round_shift, FAST_SHIFT_MIN,
};
use policy_core::fixed::{requantize_i128, requantize_i64, FixedMlp, Int8};
use policy_core::model::ModelView;
use proptest::prelude::*;

proptest! {
    #[test]
    fn requantize_is_policy_cores_rule(
        v in -(1i64 << 31)..=(1i64 << 31) - 1,
        m in 1i32..1 << 15,
        shift in 1u8..=62,
    ) {
        let v = v as i32;
        prop_assert_eq!(requantize(v, m, shift), requantize_i64(i64::from(v), m, shift));
        prop_assert_eq!(requantize(v, m, shift), requantize_i128(i64::from(v), m, shift));
    }

    #[test]
    fn quantize_one_is_the_i128_input_rule(
        s in any::<i32>(),
        offset in any::<i32>(),
        m in 1i32..i32::MAX,
        shift in 1u8..=62,
    ) {
        let exact = requantize_i128(i64::from(s) - i64::from(offset), m, shift);
        prop_assert_eq!(quantize_one(s, offset, m, shift), exact);
    }

    #[test]
    fn requantize_wide_is_the_i128_rule(acc in any::<i64>(), m in 1i32..i32::MAX, shift in 1u8..=62) {
        prop_assert_eq!(requantize_wide(acc, m, shift), requantize_i128(acc, m, shift));
    }

    #[test]
    fn round_shift_rounds_half_up(p in -(1i64 << 62)..(1i64 << 62), shift in 1u8..=62) {
        let exact = (i128::from(p) + (1i128 << (shift - 1))) >> shift;
        prop_assert_eq!(i128::from(round_shift(p, shift)), exact);
    }
}

#[test]
fn the_fast_path_starts_where_smulwb_is_exact() {
    // SMULWB keeps the top 32 bits of a 48-bit product: exact for shifts of 17 and more.
    assert_eq!(FAST_SHIFT_MIN, 17);
    for shift in [1u8, 16, 17, 18, 62] {
        for v in [i32::MIN, -1, 0, 1, i32::MAX] {
            assert_eq!(
                requantize(v, (1 << 15) - 1, shift),
                requantize_i64(i64::from(v), (1 << 15) - 1, shift)
            );
        }
    }
}

#[test]
fn input_quantization_matches_the_portable_network() {
    let bytes = include_bytes!("../../fixtures/dqn-i8.wdrq");
    let view = ModelView::from_bytes(bytes).unwrap();
    let net: FixedMlp<'_, Int8, 8, 150, 150, 9> = view.fixed_mlp().unwrap();
    let records = view.body().input_quant;
    let mut x = 0x9e37_79b9_u32;
    for _ in 0..20_000 {
        let state: [i32; 8] = core::array::from_fn(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x as i32 >> (x % 16)
        });
        let (mut ours, mut theirs) = (0, 0);
        let got = quantize_input(records, &state, i32::from(net.activation_max()), &mut ours);
        assert_eq!(got, net.quantize_input(&state, &mut theirs));
        assert_eq!(ours, theirs);
    }
}
