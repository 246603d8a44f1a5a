//! The int8 network simulated in `f32`, with straight-through gradients.
//!
//! The forward pass reproduces [`policy_core::fixed`]'s integer inference: integer weights,
//! biases `mantissa * 2^exponent`, and every hidden activation
//! `clamp(floor(relu(acc) * m / 2^shift + 1/2), 0, max)`, the product taken in `f64`, where it
//! is exact. Sums stay exact in `f32` while they are below 2^24, which holds for every
//! 8-bit-activation dot product here (`150 * 127 * 127`); wider sums (16-bit activations, large
//! biases) may round, so the search only trusts the real integer inference for its
//! checkpoints. The backward pass treats rounding as the identity and clamping as a cut-off
//! (the straight-through estimator).
//!
//! An int16 output layer (`Quantization::Int8WideOutput`) is simulated exactly in `f64` and
//! left as it is: one step of a 16-bit weight is too small to be worth a move.

use policy_core::fixed::{
    int8_bias_exponent, requant_record, to_q16, FixedScheme, Int16, Int8, Int8Network,
};
use policy_core::model::{ModelError, ModelView, Quantization};
use policy_core::network::{HIDDEN, INPUTS, OUTPUTS};

use rayon::prelude::*;

use crate::nn::{add_column_sums, gemm, Grads, Head, Layer, Mlp};

/// One layer's fixed integer parameters: what fine-tuning does not change.
#[derive(Debug, Clone)]
pub(super) struct LayerConst {
    /// Inputs.
    pub n_in: usize,
    /// Outputs.
    pub n_out: usize,
    /// Real requantization factor `m_j / 2^shift` per output (`f64`: times an accumulator
    /// below 2^38 it is exact, so the rounding matches the integer rule).
    pub factor: Vec<f64>,
    /// Accumulator units per bias mantissa unit (`2^exponent`).
    pub bias_grid: f32,
    /// Largest bias mantissa magnitude the `i16` and the accumulator bound allow.
    pub bias_mantissa_max: f32,
    /// For an int16 layer, which fine-tuning leaves unchanged: its biases in accumulator
    /// units (the forward pass computes it in `f64`, exactly).
    pub frozen_bias: Option<Vec<f64>>,
}

/// The integer student: its integers (held in an [`Mlp`] as `f32`) and fixed constants.
#[derive(Debug, Clone)]
pub(super) struct Student {
    /// Integer weights (output-major) and bias mantissas.
    pub params: Mlp,
    /// Fixed per-layer constants.
    pub layers: Vec<LayerConst>,
    /// Largest hidden activation (127 or 32767).
    pub act_max: f32,
    /// Real Q-value per output unit.
    pub output_scale: f32,
}

/// Activations of one batch, kept for the backward pass.
#[derive(Default)]
pub(super) struct Tape {
    rows: usize,
    /// Layer inputs: integer input activations, hidden 1, hidden 2.
    acts: [Vec<f32>; 3],
    /// Straight-through slopes `d act / d acc` of the two hidden layers.
    slopes: [Vec<f32>; 2],
    /// Q-values in real units, `rows x outputs`.
    pub q: Vec<f32>,
}

/// The integer input activations of `states` (`n x 8`, as `f32`), exactly as `net` quantizes
/// them: the simulation's first-layer input.
pub(super) fn integer_inputs(
    net: &Int8Network<'_, INPUTS, HIDDEN, HIDDEN, OUTPUTS>,
    states: &[[f32; 8]],
) -> Vec<f32> {
    states
        .iter()
        .flat_map(|st| {
            let mut clamps = 0;
            net.quantize_input(&st.map(to_q16), &mut clamps)
                .map(f32::from)
        })
        .collect()
}

impl Tape {
    /// Mean |input activation| of each layer over the recorded batch.
    pub fn input_means(&self) -> [f32; 3] {
        self.acts.each_ref().map(|a| {
            let sum: f64 = a.iter().map(|v| f64::from(v.abs())).sum();
            (sum / a.len().max(1) as f64) as f32
        })
    }
}

impl Student {
    /// Decodes an int8-weight model (with an int8 or int16 output layer).
    pub fn from_view(view: &ModelView<'_>) -> Result<Self, ModelError> {
        let header = view.header();
        let bits = match header.quant {
            Quantization::Int8 { activation_bits }
            | Quantization::Int8WideOutput { activation_bits } => activation_bits,
            other => {
                return Err(ModelError::WrongQuantization {
                    expected: "int8",
                    found: other.name(),
                })
            }
        };
        let act_max = if bits == 16 { 32767.0 } else { 127.0 };
        let dims = header.arch.layer_dims();
        let mut params = Vec::with_capacity(3);
        let mut layers = Vec::with_capacity(3);
        for (k, (blobs, (n_in, n_out))) in view.body().layers.iter().zip(dims).enumerate() {
            let factor: Vec<f64> = (0..n_out)
                .map(|j| {
                    let (m, shift) = requant_record(blobs.requant, j);
                    f64::from(m) / (1u64 << shift) as f64
                })
                .collect();
            if header.quant.weight_bytes(k) == Int16::WEIGHT_BYTES {
                params.push(Layer {
                    w: blobs
                        .weights
                        .chunks_exact(2)
                        .map(|c| f32::from(i16::from_le_bytes([c[0], c[1]])))
                        .collect(),
                    b: vec![0.0; n_out],
                    inputs: n_in,
                    outputs: n_out,
                });
                layers.push(LayerConst {
                    n_in,
                    n_out,
                    factor,
                    bias_grid: 1.0,
                    bias_mantissa_max: 0.0,
                    frozen_bias: Some(
                        (0..n_out)
                            .map(|j| Int16::bias(blobs.bias, j) as f64)
                            .collect(),
                    ),
                });
                continue;
            }
            let exponent = int8_bias_exponent(blobs.bias);
            let bias_grid = (1u64 << exponent) as f32;
            let worst_dot = n_in as f64 * Int8::WEIGHT_MAX as f64 * f64::from(act_max);
            let bias_max = (Int8::BIAS_MAX as f64).min(f64::from(i32::MAX) - worst_dot);
            params.push(Layer {
                w: blobs.weights.iter().map(|&b| f32::from(b as i8)).collect(),
                b: (0..n_out)
                    .map(|j| (Int8::bias(blobs.bias, j) >> exponent) as f32)
                    .collect(),
                inputs: n_in,
                outputs: n_out,
            });
            layers.push(LayerConst {
                n_in,
                n_out,
                factor,
                bias_grid,
                // Both the i16 mantissa and the accumulator bound `FixedMlp::new` checks.
                bias_mantissa_max: (bias_max / f64::from(bias_grid))
                    .floor()
                    .min(f64::from(i16::MAX)) as f32,
                frozen_bias: None,
            });
        }
        Ok(Self {
            params: Mlp {
                layers: params,
                head: Head::Plain,
            },
            layers,
            act_max,
            output_scale: header.scales.output,
        })
    }

    /// Runs `rows` integer input rows (`rows x 8`, as `f32`) through the simulated net.
    pub fn forward(&self, x: &[f32], rows: usize, tape: &mut Tape) {
        tape.rows = rows;
        tape.acts[0].clear();
        tape.acts[0].extend_from_slice(x);
        let mut z = Vec::new();
        for (k, (c, p)) in self.layers.iter().zip(&self.params.layers).enumerate() {
            if let Some(bias) = &c.frozen_bias {
                // The int16 output layer: 16 x 16-bit products exceed f32's exact range.
                tape.q.clear();
                tape.q.resize(rows * c.n_out, 0.0);
                tape.q
                    .par_chunks_mut(c.n_out)
                    .zip(tape.acts[k].par_chunks(c.n_in))
                    .for_each(|(q, a)| {
                        let weights = p.w.chunks_exact(c.n_in).zip(bias).zip(&c.factor);
                        for (qj, ((row, &b), &f)) in q.iter_mut().zip(weights) {
                            let acc = b + row
                                .iter()
                                .zip(a)
                                .map(|(&w, &x)| f64::from(w) * f64::from(x))
                                .sum::<f64>();
                            *qj = (acc * f + 0.5).floor() as f32 * self.output_scale;
                        }
                    });
                continue;
            }
            // Biases in accumulator units.
            let bias: Vec<f32> = p.b.iter().map(|&m| m * c.bias_grid).collect();
            z.clear();
            z.resize(rows * c.n_out, 0.0);
            for row in z.chunks_exact_mut(c.n_out) {
                row.copy_from_slice(&bias);
            }
            // z (rows x out) += acts (rows x in) * W^T, W output-major.
            gemm(
                (rows, c.n_in, c.n_out),
                1.0,
                (&tape.acts[k], c.n_in, 1),
                (&p.w, 1, c.n_in),
                1.0,
                (&mut z, c.n_out, 1),
            );
            if k < 2 {
                let mut a = Vec::with_capacity(z.len());
                let mut slope = Vec::with_capacity(z.len());
                for row in z.chunks_exact(c.n_out) {
                    for (&acc, &f) in row.iter().zip(&c.factor) {
                        let real = f64::from(acc.max(0.0)) * f;
                        let v = (real + 0.5).floor().min(f64::from(self.act_max));
                        a.push(v as f32);
                        let live = acc > 0.0 && real < f64::from(self.act_max) + 0.5;
                        slope.push(if live { f as f32 } else { 0.0 });
                    }
                }
                tape.acts[k + 1] = a;
                tape.slopes[k] = slope;
            } else {
                tape.q.clear();
                for row in z.chunks_exact(c.n_out) {
                    for (&acc, &f) in row.iter().zip(&c.factor) {
                        let v = (f64::from(acc) * f + 0.5).floor();
                        tape.q.push(v as f32 * self.output_scale);
                    }
                }
            }
        }
    }

    /// Gradients of the integer parameters (weights, bias mantissas) from `dq = dLoss / dQ` (`rows x outputs`).
    pub fn backward(&self, tape: &Tape, dq: &[f32], grads: &mut Grads) {
        let rows = tape.rows;
        let last = &self.layers[2];
        let mut dz: Vec<f32> = dq
            .chunks_exact(last.n_out)
            .flat_map(|row| {
                row.iter()
                    .zip(&last.factor)
                    .map(|(&d, &f)| d * f as f32 * self.output_scale)
            })
            .collect();
        for k in (0..3).rev() {
            let c = &self.layers[k];
            let g = &mut grads.layers[k];
            // dW (out x in) = dz^T (out x rows) * acts (rows x in).
            gemm(
                (c.n_out, rows, c.n_in),
                1.0,
                (&dz, 1, c.n_out),
                (&tape.acts[k], c.n_in, 1),
                0.0,
                (&mut g.w, c.n_in, 1),
            );
            g.b.fill(0.0);
            add_column_sums(&mut g.b, &dz);
            g.b.iter_mut().for_each(|v| *v *= c.bias_grid);
            if k == 0 {
                break;
            }
            // d act (rows x in) = dz (rows x out) * W (out x in), then through the slopes.
            let mut da = vec![0.0f32; rows * c.n_in];
            gemm(
                (rows, c.n_out, c.n_in),
                1.0,
                (&dz, c.n_out, 1),
                (&self.params.layers[k].w, c.n_in, 1),
                0.0,
                (&mut da, c.n_in, 1),
            );
            for (d, &s) in da.iter_mut().zip(&tape.slopes[k - 1]) {
                *d *= s;
            }
            dz = da;
        }
    }
}

impl Student {
    /// The Gauss-Newton diagonal of the loss for every integer (weights, bias mantissas):
    /// `mean_rows sum_a d[a] (dq_a / dparam)^2`, with `d` the loss's per-output curvature.
    ///
    /// It is what a one-unit move costs to second order, so a move is worth trying only where
    /// the gradient's first-order gain exceeds half of it.
    pub fn curvature(&self, tape: &Tape, d: &[f32], h: &mut Grads) {
        let w = |k: usize| -> &[f32] { &self.params.layers[k].w };
        let rows = tape.rows;
        let (l0, l1, l2) = (&self.layers[0], &self.layers[1], &self.layers[2]);
        let outs = l2.n_out;
        // f[a]: real Q per output accumulator unit.
        let f: Vec<f32> = l2
            .factor
            .iter()
            .map(|&r| r as f32 * self.output_scale)
            .collect();
        let inv_rows = 1.0 / rows.max(1) as f32;
        // Per layer, s[row, j] = sum_a d[a] (dq_a / dacc_j)^2 for that row.
        let s2: Vec<f32> = (0..rows)
            .flat_map(|_| (0..outs).map(|a| d[a] * f[a] * f[a]))
            .collect();
        let c1: Vec<f32> = (0..l1.n_out)
            .map(|j| {
                (0..outs)
                    .map(|a| d[a] * (f[a] * w(2)[a * l2.n_in + j]).powi(2))
                    .sum()
            })
            .collect();
        let s1: Vec<f32> = tape.slopes[1]
            .chunks_exact(l1.n_out)
            .flat_map(|sl| sl.iter().zip(&c1).map(|(s, c)| s * s * c))
            .collect();
        // Layer 0 needs the whole Jacobian, row by row (layers numbered from 0):
        // m[(row, a), j] = sum_l g[(row, a), l] W1[l, j], g[(row, a), l] = f[a] W2[a, l] slope1[row, l].
        let mut g = Vec::with_capacity(rows * outs * l1.n_out);
        for sl in tape.slopes[1].chunks_exact(l1.n_out) {
            for (row, &fa) in w(2).chunks_exact(l2.n_in).zip(&f) {
                g.extend(row.iter().zip(sl).map(|(w, s)| fa * w * s));
            }
        }
        let mut m = vec![0.0f32; rows * outs * l0.n_out];
        gemm(
            (rows * outs, l1.n_out, l1.n_in),
            1.0,
            (&g, l1.n_out, 1),
            (w(1), l1.n_in, 1),
            0.0,
            (&mut m, l1.n_in, 1),
        );
        let s0: Vec<f32> = m
            .chunks_exact(outs * l0.n_out)
            .zip(tape.slopes[0].chunks_exact(l0.n_out))
            .flat_map(|(mr, sl)| {
                (0..l0.n_out).map(move |j| {
                    let sum: f32 = (0..outs).map(|a| d[a] * mr[a * l0.n_out + j].powi(2)).sum();
                    sl[j] * sl[j] * sum
                })
            })
            .collect();
        for (k, s) in [s0, s1, s2].iter().enumerate() {
            let c = &self.layers[k];
            let sq: Vec<f32> = tape.acts[k].iter().map(|a| a * a).collect();
            let hl = &mut h.layers[k];
            gemm(
                (c.n_out, rows, c.n_in),
                inv_rows,
                (s, 1, c.n_out),
                (&sq, c.n_in, 1),
                0.0,
                (&mut hl.w, c.n_in, 1),
            );
            hl.b.fill(0.0);
            add_column_sums(&mut hl.b, s);
            let grid2 = c.bias_grid * c.bias_grid * inv_rows;
            hl.b.iter_mut().for_each(|v| *v *= grid2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> Vec<u8> {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
        std::fs::read(root.join(name)).expect("fixture")
    }

    fn states(n: usize) -> Vec<[f32; 8]> {
        crate::calibration::calibration_states(&crate::env::SceneGenerator::Authors, n, 3)
            .expect("states")
    }

    /// The simulation is the integer inference: the same Q-values, bit for bit.
    #[test]
    fn simulated_net_is_the_integer_net() {
        for name in [
            "placeholder-i8.wdrq",
            "placeholder-i8a16.wdrq",
            "placeholder-i8o16.wdrq",
            "placeholder-i8a16o16.wdrq",
        ] {
            let bytes = fixture(name);
            let view = ModelView::from_bytes(&bytes).expect("model");
            let net = policy_core::network::Network::from_bytes(&bytes).expect("int8");
            let student = Student::from_view(&view).expect("student");
            let s = states(512);
            let x = integer_inputs(&view.int8_network().expect("int8"), &s);
            let mut tape = Tape::default();
            student.forward(&x, s.len(), &mut tape);
            // Exact while every sum stays below 2^24 in f32 (it does for these fixtures; a
            // wider one would make the odd state approximate, and the search only trusts the
            // real inference for its checkpoints anyway).
            let (mut exact, mut same) = (0, 0);
            for (st, sim) in s.iter().zip(tape.q.chunks_exact(9)) {
                let q = net.q_values(st);
                exact += usize::from(q.iter().zip(sim).all(|(a, b)| a == b));
                same += usize::from(policy_core::mlp::argmax(&q) == policy_core::mlp::argmax(sim));
            }
            assert_eq!(exact, s.len(), "{name}: states simulated exactly");
            assert_eq!(same, s.len(), "{name}: same actions");
        }
    }

    /// Curvature entries are second moments, so never negative, and the output layer's are
    /// exactly `d[a] f[a]^2 mean(h2_i^2)`.
    #[test]
    fn curvature_matches_the_output_layer_closed_form() {
        let bytes = fixture("placeholder-i8.wdrq");
        let view = ModelView::from_bytes(&bytes).expect("model");
        let student = Student::from_view(&view).expect("student");
        let net = view.int8_network().expect("int8");
        let s = states(256);
        let x = integer_inputs(&net, &s);
        let mut tape = Tape::default();
        student.forward(&x, s.len(), &mut tape);
        let d: Vec<f32> = (0..9).map(|a| 0.25 + a as f32 * 0.1).collect();
        let mut h = Grads::zeros_like(&student.params);
        student.curvature(&tape, &d, &mut h);
        assert!(h.iter().all(|v| v >= 0.0 && v.is_finite()));
        let l2 = &student.layers[2];
        for (a, i) in [(0usize, 0usize), (3, 77), (8, 149)] {
            let f = l2.factor[a] as f32 * student.output_scale;
            let mean_sq: f32 = tape.acts[2]
                .chunks_exact(l2.n_in)
                .map(|r| r[i] * r[i])
                .sum::<f32>()
                / s.len() as f32;
            let want = d[a] * f * f * mean_sq;
            let got = h.layers[2].w[a * l2.n_in + i];
            assert!(
                (got - want).abs() <= 1e-4 * want.abs() + 1e-30,
                "{a},{i}: {got} vs {want}"
            );
        }
    }
}
