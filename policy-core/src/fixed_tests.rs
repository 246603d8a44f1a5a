//! Unit tests of the integer inference path: the rounding rule, validation and hand-computed
//! networks.

use super::*;
#[cfg(target_arch = "x86_64")]
use crate::fixed_scheme::requant_hidden_wide;

#[test]
fn rounding_rule_is_nearest_ties_up() {
    // 3 * 1 / 2 = 1.5 -> 2 ; -3 / 2 = -1.5 -> -1 (ties toward +inf)
    assert_eq!(requantize_i64(3, 1, 1), 2);
    assert_eq!(requantize_i64(-3, 1, 1), -1);
    assert_eq!(requantize_i64(5, 3, 2), 4); // 15/4 = 3.75 -> 4
    assert_eq!(requantize_i128(-5, 3, 2), -4); // -3.75 -> -4
    assert_eq!(requantize_i128(i64::MAX, i32::MAX, 1), i64::MAX);
}

#[cfg(target_arch = "x86_64")]
#[test]
fn wide_hidden_requant_equals_the_rule() {
    let mut seed = 0x1234_5678_9abc_def0u64;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    for k in 0..200_000 {
        let v = match k % 5 {
            0 => i64::MAX >> (next() % 64),
            1 => (u32::MAX as i64) + (k as i64 % 3) - 1,
            2 => (next() >> (next() % 64)) as i64 & i64::MAX,
            3 => (next() % 70_000) as i64,
            _ => 0,
        };
        let m = match k % 3 {
            0 => i32::MAX,
            _ => ((next() >> 33) as i32).max(1),
        };
        let shift = 1 + (next() % 62) as u8;
        for max in [127i64, 32767] {
            let (mut c1, mut c2) = (0u32, 0u32);
            let want = clamp_count(requantize_i128(v, m, shift), 0, max, &mut c1);
            let got = requant_hidden_wide(v, m, shift, max, &mut c2);
            assert_eq!((got, c2), (want, c1), "v {v} m {m} shift {shift} max {max}");
        }
    }
}

/// Random networks whose records make hidden clamps and zeros common: the dispatched path
/// (AVX2 kernels on capable hosts) must equal the portable one in q, action and clamps.
#[cfg(feature = "std")]
#[test]
fn dispatched_equals_portable_with_frequent_clamps() {
    use std::vec::Vec;
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    fn records(next: &mut impl FnMut() -> u64, n: usize, lo: u8, span: u64) -> Vec<u8> {
        let mut r = Vec::new();
        for _ in 0..n {
            r.extend_from_slice(&(((next() >> 49) as u16).max(1)).to_le_bytes());
        }
        r.push(lo + (next() % span) as u8);
        r
    }
    let mut input = Vec::new();
    for _ in 0..8 {
        input.extend_from_slice(&0i32.to_le_bytes());
        input.extend_from_slice(&(1i32 << 30).to_le_bytes());
        input.push(34); // ~ s / 16 in Q16.16 units
    }
    for (wbytes, bbytes, act_bits) in [(1usize, 2usize, 8u8), (1, 2, 16), (2, 8, 16)] {
        let dims = [(8usize, 150usize), (150, 150), (150, 9)];
        let blobs: Vec<(Vec<u8>, Vec<u8>, Vec<u8>)> = dims
            .iter()
            .enumerate()
            .map(|(k, &(i, o))| {
                let w: Vec<u8> = (0..i * o * wbytes).map(|_| next() as u8).collect();
                let mut b: Vec<u8> = (0..o)
                    .flat_map(|_| {
                        let v = (next() % 2001) as i64 - 1000;
                        v.to_le_bytes()[..bbytes].to_vec()
                    })
                    .collect();
                if wbytes == 1 {
                    b.push((next() % 3) as u8); // the int8 bias exponent
                }
                // Hidden shifts spread around the scale where outputs sit near act_max.
                // (Multipliers are below 2^15, so shifts sit 15 below an i32 multiplier's.)
                let (lo, span) = match (k, wbytes, act_bits) {
                    (2, _, _) => (21, 8),
                    (_, 1, 8) => (15, 10),
                    (_, 1, _) => (11, 10),
                    _ => (19, 10),
                };
                (w, b, records(&mut next, o, lo, span))
            })
            .collect();
        let layers = [0, 1, 2].map(|k| FixedLayer {
            weights: &blobs[k].0,
            bias: &blobs[k].1,
            requant: &blobs[k].2,
        });
        let mut total_clamps = 0u32;
        for _ in 0..300 {
            let state: [i32; 8] = core::array::from_fn(|_| (next() >> 40) as i32 - (1 << 23));
            let (fast, slow) = if wbytes == 1 {
                let net = FixedMlp::<Int8, 8, 150, 150, 9>::new(&input, layers, act_bits).unwrap();
                (net.q_values(&state), net.q_values_portable(&state))
            } else {
                let net = FixedMlp::<Int16, 8, 150, 150, 9>::new(&input, layers, act_bits).unwrap();
                (net.q_values(&state), net.q_values_portable(&state))
            };
            assert_eq!(
                fast, slow,
                "{wbytes}-byte weights, {act_bits}-bit activations"
            );
            total_clamps += slow.clamps;
        }
        // The records really do make clamping common (so clamp counting is exercised).
        assert!(
            total_clamps > 3000,
            "{wbytes}/{act_bits}: only {total_clamps} clamps"
        );
    }
}

#[test]
fn q16_conversion_saturates() {
    assert_eq!(to_q16(1.5), 98304);
    assert_eq!(to_q16(-0.25), -16384);
    assert_eq!(to_q16(1e9), i32::MAX);
    assert_eq!(to_q16(-1e9), i32::MIN);
    assert_eq!(to_q16(f32::NAN), 0);
}

#[test]
fn validation_rejects_bad_shift_multiplier_and_overflow() {
    // 1 -> 1 -> 1 -> 1 network.
    let input = [0, 0, 0, 0, 1, 0, 0, 0, 16];
    let w = [1u8];
    let b = [0u8; 3];
    let good = [1, 0, 1];
    let layer = FixedLayer {
        weights: &w,
        bias: &b,
        requant: &good,
    };
    assert!(FixedMlp::<Int8, 1, 1, 1, 1>::new(&input, [layer; 3], 8).is_ok());
    let bad_shift = [1, 0, 0];
    let l2 = FixedLayer {
        requant: &bad_shift,
        ..layer
    };
    assert!(matches!(
        FixedMlp::<Int8, 1, 1, 1, 1>::new(&input, [layer, l2, layer], 8),
        Err(FixedError::Shift { layer: 1, .. })
    ));
    let bad_m = [0, 0, 3];
    let l3 = FixedLayer {
        requant: &bad_m,
        ..layer
    };
    assert!(matches!(
        FixedMlp::<Int8, 1, 1, 1, 1>::new(&input, [layer, layer, l3], 8),
        Err(FixedError::Multiplier { layer: 2, .. })
    ));
    // The extreme i16 bias is fine for a small layer...
    let [lo, hi] = i16::MIN.to_le_bytes();
    let big_bias = [lo, hi, 0];
    let l4 = FixedLayer {
        bias: &big_bias,
        ..layer
    };
    assert!(FixedMlp::<Int8, 1, 1, 1, 1>::new(&input, [l4, layer, layer], 8).is_ok());
    // ...but 600 inputs of 16-bit activations times int8 weights can leave i32:
    // 600 * 127 * 32767 > 2^31 - 1.
    let (w600, b600) = ([1u8; 600], [0u8; 1201]);
    let mut r600 = [0u8; 1201];
    for k in 0..600 {
        r600[2 * k] = 1;
    }
    r600[1200] = 1;
    let wide_out = FixedLayer {
        weights: &w600,
        bias: &b600,
        requant: &r600,
    };
    let wide_in = FixedLayer {
        weights: &w600,
        ..layer
    };
    assert!(matches!(
        FixedMlp::<Int8, 1, 600, 1, 1>::new(&input, [wide_out, wide_in, layer], 16),
        Err(FixedError::AccumulatorOverflow { layer: 1, .. })
    ));
    assert!(FixedMlp::<Int8, 1, 600, 1, 1>::new(&input, [wide_out, wide_in, layer], 8).is_ok());
    let bad_exponent = [1, 0, 16];
    let l5 = FixedLayer {
        bias: &bad_exponent,
        ..layer
    };
    assert!(matches!(
        FixedMlp::<Int8, 1, 1, 1, 1>::new(&input, [layer, l5, layer], 8),
        Err(FixedError::BiasExponent {
            layer: 1,
            exponent: 16
        })
    ));
    assert!(matches!(
        FixedMlp::<Int8, 1, 1, 1, 1>::new(&input, [layer; 3], 12),
        Err(FixedError::ActivationBits(12))
    ));
    assert!(matches!(
        FixedMlp::<Int8, 2, 1, 1, 1>::new(&input, [layer; 3], 8),
        Err(FixedError::Length { .. })
    ));
}

#[test]
fn tiny_network_computes_by_hand() {
    // input: x = (s - 0) * 1/2^16 (Q16.16 -> integer units): m = 1, shift = 16.
    let input = [0, 0, 0, 0, 1, 0, 0, 0, 16];
    let w = [2u8]; // weight 2
    let b = [1, 0, 0]; // bias 1 (mantissa 1, exponent 0)
    let unit = [1, 0, 1]; // multiplier 1, shift 1: R(v; 1, 1) = round(v / 2)
    let layer = FixedLayer {
        weights: &w,
        bias: &b,
        requant: &unit,
    };
    let net = FixedMlp::<Int8, 1, 1, 1, 1>::new(&input, [layer; 3], 8).unwrap();
    // s = 3.0 -> x = 3; h1 = R(2*3+1) = R(7) = 4; h2 = R(2*4+1) = 5 (4.5 -> 5); q = R(11) = 6.
    let out = net.q_values(&[3 << 16]);
    assert_eq!(out.q, [6]);
    assert_eq!(out.clamps, 0);
    // s = -3.0: h1 = R(max(-5, 0)) = 0; h2 = R(1) = 1; q = R(3) = 2.
    assert_eq!(net.q_values(&[-3 << 16]).q, [2]);
    // A huge state clamps at the input.
    // input 127 (clamped), h1 = R(255) = 128 -> 127, h2 likewise: three saturations.
    assert_eq!(net.q_values(&[i32::MAX]).clamps, 3);
}
