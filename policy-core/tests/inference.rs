//! Inference: the dueling fold, and fixed-point against float and against a spec-level reference.

mod common;

use common::{f32_model, random_layers, Rng};
use policy_core::fixed::{to_q16, Int16, Int8};
use policy_core::mlp::fold_dueling;
use policy_core::model::{Architecture, ModelView};
use policy_core::quantize::{quantize, Target};

#[test]
fn dueling_head_folds_exactly_into_a_plain_layer() {
    let mut rng = Rng(11);
    let arch = Architecture::PAPER;
    let mut layers = random_layers(arch, &mut rng);
    let h = 150;
    let value_w = rng.vec(h, 0.2);
    let value_b = 0.3;
    let adv_w = rng.vec(9 * h, 0.2); // output-major
    let adv_b = rng.vec(9, 0.1);
    let mut w = vec![0.0; 9 * h];
    let mut b = vec![0.0; 9];
    assert!(fold_dueling(
        &value_w, value_b, &adv_w, &adv_b, &mut w, &mut b
    ));
    layers[2] = (w.clone(), b.clone());

    let bytes = f32_model(arch, &layers).encode().unwrap();
    let view = ModelView::from_bytes(&bytes).unwrap();
    let net = view.f32_mlp::<8, 150, 150, 9>().unwrap();
    for _ in 0..100 {
        let hidden: Vec<f64> = (0..h).map(|_| rng.uniform(0.0, 2.0) as f64).collect();
        // Dueling head in f64: Q_k = V + A_k - mean(A).
        let v: f64 = value_b as f64 + (0..h).map(|i| value_w[i] as f64 * hidden[i]).sum::<f64>();
        let a: Vec<f64> = (0..9)
            .map(|k| {
                adv_b[k] as f64
                    + (0..h)
                        .map(|i| adv_w[k * h + i] as f64 * hidden[i])
                        .sum::<f64>()
            })
            .collect();
        let mean = a.iter().sum::<f64>() / 9.0;
        for k in 0..9 {
            let dueling = v + a[k] - mean;
            let folded = b[k] as f64 + (0..h).map(|i| w[i * 9 + k] as f64 * hidden[i]).sum::<f64>();
            // Only the final f32 rounding of each folded weight separates the two.
            assert!((dueling - folded).abs() < 1e-5, "{dueling} vs {folded}");
        }
    }
    // The folded network runs through the plain inference path.
    let q = net.q_values(&[1.0, -2.0, 3.0, 4.0, -3.5, 0.0, 3.5, 0.0]);
    assert!(q.iter().all(|v| v.is_finite()));
}

/// The documented integer semantics, written independently in i128 from the raw blobs.
///
/// `wbytes[k]` is layer k's weight width in bytes (an int16 output layer behind int8 ones is
/// `[1, 1, 2]`).
fn spec_fixed(
    view: &ModelView<'_>,
    state: &[i32; 8],
    act_max: i128,
    wbytes: [usize; 3],
) -> Vec<i128> {
    let body = view.body();
    let r = |v: i128, m: i128, s: u32| (v * m + (1i128 << (s - 1))) >> s;
    let rec = |b: &[u8], at: usize| {
        (
            i32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as i128,
            b[at + 4] as u32,
        )
    };
    let mut x: Vec<i128> = (0..8)
        .map(|i| {
            let off =
                i32::from_le_bytes(body.input_quant[i * 9..i * 9 + 4].try_into().unwrap()) as i128;
            let (m, s) = rec(body.input_quant, i * 9 + 4);
            r(state[i] as i128 - off, m, s).clamp(-act_max, act_max)
        })
        .collect();
    for (k, l) in body.layers.iter().enumerate() {
        let wbytes = wbytes[k];
        let n_out = view.header().arch.layer_dims()[k].1;
        let n_in = x.len();
        let mut out = Vec::new();
        for j in 0..n_out {
            let mut acc: i128 = if wbytes == 1 {
                // Format 2: i16 mantissas, then the layer's exponent byte.
                (i16::from_le_bytes(l.bias[j * 2..j * 2 + 2].try_into().unwrap()) as i128)
                    << *l.bias.last().unwrap()
            } else {
                i64::from_le_bytes(l.bias[j * 8..j * 8 + 8].try_into().unwrap()) as i128
            };
            for (i, xi) in x.iter().enumerate() {
                let at = (j * n_in + i) * wbytes;
                let w = if wbytes == 1 {
                    l.weights[at] as i8 as i128
                } else {
                    i16::from_le_bytes([l.weights[at], l.weights[at + 1]]) as i128
                };
                acc += w * xi;
            }
            // Format 2: the channels' i16 multipliers, then one shift for the layer.
            let m = i16::from_le_bytes(l.requant[j * 2..j * 2 + 2].try_into().unwrap()) as i128;
            let s = *l.requant.last().unwrap() as u32;
            out.push(if k < 2 {
                r(acc.max(0), m, s).clamp(0, act_max)
            } else {
                r(acc, m, s).clamp(i32::MIN as i128, i32::MAX as i128)
            });
        }
        x = out;
    }
    x
}

fn states(rng: &mut Rng, n: usize) -> Vec<[f32; 8]> {
    (0..n)
        .map(|_| {
            let mut s: [f32; 8] = core::array::from_fn(|_| rng.uniform(-10.0, 10.0));
            s[6] = s[4] + 7.0; // authors' layout: second obstacle 7 to the right of the first
            s[7] = s[5];
            s
        })
        .collect()
}

#[test]
fn fixed_point_matches_float_and_the_integer_spec() {
    let mut rng = Rng(21);
    let arch = Architecture::PAPER;
    let layers = random_layers(arch, &mut rng);
    let bytes = f32_model(arch, &layers).encode().unwrap();
    let float_view = ModelView::from_bytes(&bytes).unwrap();
    let float = float_view.f32_mlp::<8, 150, 150, 9>().unwrap();
    let calib = states(&mut rng, 2000);
    let calib_refs: Vec<&[f32]> = calib.iter().map(|s| s.as_slice()).collect();
    let test_states = states(&mut rng, 1000);

    // (scheme, act max, weight bytes per layer, worst and mean |dQ| relative to the state's
    // max |Q|)
    for (target, act_max, wbytes, worst_tol, mean_tol) in [
        (
            Target::Int8 { activation_bits: 8 },
            127i128,
            [1usize; 3],
            0.15f64,
            0.02f64,
        ),
        (
            Target::Int8 {
                activation_bits: 16,
            },
            32767,
            [1; 3],
            0.05,
            0.01,
        ),
        (Target::Int16, 32767, [2; 3], 2e-3, 2e-4),
        (
            Target::Int8WideOutput {
                activation_bits: 16,
            },
            32767,
            [1, 1, 2],
            0.05,
            0.01,
        ),
        (
            Target::Int8WideOutput { activation_bits: 8 },
            127,
            [1, 1, 2],
            0.15,
            0.02,
        ),
    ] {
        let (owned, report) = quantize(&float_view, target, &calib_refs).unwrap();
        // The scale search may clip a few outlying weights on purpose, never many.
        assert!(report.weight_clamps <= arch.macs() / 200, "{report:?}");
        assert_eq!(report.bias_clamps, 0);
        let qbytes = owned.encode().unwrap();
        let view = ModelView::from_bytes(&qbytes).unwrap();
        let out_scale = view.header().scales.output as f64;
        let mut worst = 0.0f64;
        let mut sum = 0.0f64;
        let mut agree = 0usize;
        let mut clamps = 0u32;
        for s in &test_states {
            let sq: [i32; 8] = s.map(to_q16);
            // The dispatched (AVX2 on capable hosts) and portable paths must agree bit for bit.
            let (fixed, portable) = if wbytes == [1, 1, 2] {
                let net = view.wide_output_mlp::<8, 150, 150, 9>().unwrap();
                (net.q_values(&sq), net.q_values_portable(&sq))
            } else if wbytes[0] == 1 {
                let net = view.fixed_mlp::<Int8, 8, 150, 150, 9>().unwrap();
                (net.q_values(&sq), net.q_values_portable(&sq))
            } else {
                let net = view.fixed_mlp::<Int16, 8, 150, 150, 9>().unwrap();
                (net.q_values(&sq), net.q_values_portable(&sq))
            };
            assert_eq!(fixed, portable);
            let spec = spec_fixed(&view, &sq, act_max, wbytes);
            let fixed_wide: Vec<i128> = fixed.q.iter().map(|&v| v as i128).collect();
            assert_eq!(fixed_wide, spec, "{target:?} differs from the integer spec");
            let fq = float.q_values(s);
            let qmax = fq.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
            for (a, b) in fixed.q.iter().zip(&fq) {
                let rel = (*a as f64 * out_scale - *b as f64).abs() / qmax.max(1e-3);
                worst = worst.max(rel);
                sum += rel / 9.0;
            }
            clamps += fixed.clamps;
            agree += usize::from(fixed.action == float.act(s).action);
        }
        let mean = sum / test_states.len() as f64;
        println!(
            "{target:?}: worst {worst:.2e}, mean {mean:.2e}, agreement {agree}, clamps {clamps}"
        );
        assert!(worst < worst_tol, "{target:?}: worst relative |dQ| {worst}");
        assert!(mean < mean_tol, "{target:?}: mean relative |dQ| {mean}");
        let rate = agree as f64 / test_states.len() as f64;
        // Random (untrained) nets have close Q-values, so this bar is loose; trained-model
        // agreement targets live in the tests crate.
        assert!(rate > 0.8, "{target:?}: argmax agreement {rate}");
    }
}
