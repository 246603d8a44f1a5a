//! Post-training quantisation of a float model into the integer formats of [`crate::fixed`].
//!
//! Host-side only (`alloc`): it uses floats to choose scales, then emits integer parameters.
//! - Activations: one symmetric scale per tensor, `max|a| / act_max` over calibration states
//!   (twice that range for 16-bit activations, as headroom).
//! - Weights: one symmetric scale per output channel, `max_i |w_ij| / w_max`.
//! - Biases: rounded to the accumulator unit `s_in * s_w[j]`, clamped so the int8 accumulator
//!   provably fits `i32`.
//! - Multipliers: the real factor `s_in * s_w[j] / s_out` as `m * 2^-shift` with
//!   `m` in `[2^30, 2^31)`.
//! - Q-values: one common output scale `max|q| / 2^20`, leaving 2^11 of headroom in `i32` for
//!   states outside the calibration set.
//!
//! Negative normalisation scales are folded into the sign of the first layer's weights, because
//! integer multipliers are positive.

use alloc::vec::Vec;

use crate::fixed::{INPUT_RECORD_BYTES, REQUANT_RECORD_BYTES};
use crate::model::{ModelError, ModelView, OwnedModel, QuantScales, Quantization};

/// Bits of resolution given to the largest calibrated |Q| on the integer output scale.
pub const OUTPUT_BITS: u32 = 20;

/// What quantisation did, for the export report.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QuantReport {
    /// Weights that hit the int range (only from rounding at the channel maximum: expected 0).
    pub weight_clamps: usize,
    /// Biases clamped to keep the accumulator bound.
    pub bias_clamps: usize,
    /// Calibration states used.
    pub calibration_states: usize,
    /// Largest |input| after normalisation seen in calibration.
    pub input_max: f32,
    /// Largest first hidden activation seen.
    pub hidden1_max: f32,
    /// Largest second hidden activation seen.
    pub hidden2_max: f32,
    /// Largest |Q| seen.
    pub output_max: f32,
}

/// The target integer format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// int8 weights with int8 (8) or int16 (16) activations.
    Int8 {
        /// Activation width in bits.
        activation_bits: u8,
    },
    /// int16 weights and activations.
    Int16,
}

struct FloatLayer {
    w: Vec<f32>, // input-major
    b: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

fn decode_words(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn dense(layer: &FloatLayer, x: &[f32], relu: bool) -> Vec<f32> {
    let mut out = layer.b.clone();
    for (i, &xi) in x.iter().enumerate() {
        for (o, w) in out
            .iter_mut()
            .zip(&layer.w[i * layer.n_out..(i + 1) * layer.n_out])
        {
            *o += xi * w;
        }
    }
    if relu {
        out.iter_mut().for_each(|v| *v = v.max(0.0));
    }
    out
}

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

fn push_requant(out: &mut Vec<u8>, real: f64) -> Result<(), ModelError> {
    let (m, shift) = multiplier(real).ok_or(ModelError::Encode { needed: 0 })?;
    out.extend_from_slice(&m.to_le_bytes());
    out.push(shift);
    Ok(())
}

/// Quantises an `f32` model, calibrating activation ranges on `states` (raw, un-normalised).
pub fn quantize(
    model: &ModelView<'_>,
    target: Target,
    states: &[&[f32]],
) -> Result<(OwnedModel, QuantReport), ModelError> {
    let header = model.header();
    if header.quant != Quantization::F32 {
        return Err(ModelError::WrongQuantization {
            expected: "f32",
            found: header.quant.name(),
        });
    }
    let dims = header.arch.layer_dims();
    let body = model.body();
    let mut layers: Vec<FloatLayer> = body
        .layers
        .iter()
        .zip(dims)
        .map(|(l, (n_in, n_out))| FloatLayer {
            w: decode_words(l.weights),
            b: decode_words(l.bias),
            n_in,
            n_out,
        })
        .collect();
    let inputs = dims[0].0;
    // Integer multipliers are positive, so a negative input scale moves into the weight signs.
    let mut scale_abs = Vec::with_capacity(inputs);
    for (i, &s) in header.norm_scale.iter().enumerate() {
        scale_abs.push(s.abs());
        if s < 0.0 {
            let n_out = layers[0].n_out;
            layers[0].w[i * n_out..(i + 1) * n_out]
                .iter_mut()
                .for_each(|w| *w = -*w);
        }
    }

    let mut report = QuantReport {
        calibration_states: states.len(),
        ..QuantReport::default()
    };
    for s in states {
        if s.len() != inputs {
            return Err(ModelError::ShapeMismatch {
                field: "calibration state",
                expected: inputs,
                found: s.len(),
            });
        }
        let x: Vec<f32> = s
            .iter()
            .zip(&header.norm_offset)
            .zip(&scale_abs)
            .map(|((v, o), sc)| (v - o) * sc)
            .collect();
        let h1 = dense(&layers[0], &x, true);
        let h2 = dense(&layers[1], &h1, true);
        let q = dense(&layers[2], &h2, false);
        let amax = |v: &[f32]| v.iter().fold(0.0f32, |m, a| m.max(a.abs()));
        report.input_max = report.input_max.max(amax(&x));
        report.hidden1_max = report.hidden1_max.max(amax(&h1));
        report.hidden2_max = report.hidden2_max.max(amax(&h2));
        report.output_max = report.output_max.max(amax(&q));
    }
    if states.is_empty() {
        return Err(ModelError::ShapeMismatch {
            field: "calibration states",
            expected: 1,
            found: 0,
        });
    }

    let (act_max, w_max, w_bytes, quant) = match target {
        Target::Int8 { activation_bits } => {
            let a = if activation_bits == 16 {
                32767.0
            } else {
                127.0
            };
            (a, 127.0, 1usize, Quantization::Int8 { activation_bits })
        }
        Target::Int16 => (32767.0, 32767.0, 2usize, Quantization::Int16),
    };
    // 16-bit activations can spare one bit of range as headroom for states beyond the
    // calibration set; 8-bit ones cannot, and saturate instead (counted at inference).
    let headroom = if act_max > 127.0 { 2.0 } else { 1.0 };
    let positive = |v: f32| if v > 0.0 { v as f64 * headroom } else { 1.0 };
    let act_scales = [
        positive(report.input_max) / act_max,
        positive(report.hidden1_max) / act_max,
        positive(report.hidden2_max) / act_max,
        positive(report.output_max) / (1u64 << OUTPUT_BITS) as f64,
    ];

    let mut input_quant = Vec::with_capacity(inputs * INPUT_RECORD_BYTES);
    for (o, sc) in header.norm_offset.iter().zip(&scale_abs) {
        input_quant.extend_from_slice(&crate::fixed::to_q16(*o).to_le_bytes());
        push_requant(&mut input_quant, *sc as f64 / (65536.0 * act_scales[0]))?;
    }

    let mut out_layers: [[Vec<u8>; 3]; 3] = Default::default();
    for (k, layer) in layers.iter().enumerate() {
        let (s_in, s_out) = (act_scales[k], act_scales[k + 1]);
        let (n_in, n_out) = (layer.n_in, layer.n_out);
        let mut weights = Vec::with_capacity(n_in * n_out * w_bytes);
        let mut bias = Vec::new();
        let mut requant = Vec::with_capacity(n_out * REQUANT_RECORD_BYTES);
        let bias_limit = if w_bytes == 1 {
            i32::MAX as f64 - n_in as f64 * w_max * act_max
        } else {
            i64::MAX as f64 / 4.0
        };
        for j in 0..n_out {
            let col_max = (0..n_in).fold(0.0f32, |m, i| m.max(layer.w[i * n_out + j].abs()));
            let s_w = if col_max > 0.0 {
                col_max as f64 / w_max
            } else {
                1.0
            };
            for i in 0..n_in {
                let q = libm::round(layer.w[i * n_out + j] as f64 / s_w);
                if q.abs() > w_max {
                    report.weight_clamps += 1;
                }
                let q = q.clamp(-w_max, w_max) as i32;
                if w_bytes == 1 {
                    weights.push(q as i8 as u8);
                } else {
                    weights.extend_from_slice(&(q as i16).to_le_bytes());
                }
            }
            let bq = libm::round(layer.b[j] as f64 / (s_in * s_w));
            if bq.abs() > bias_limit {
                report.bias_clamps += 1;
            }
            let bq = bq.clamp(-bias_limit, bias_limit);
            if w_bytes == 1 {
                bias.extend_from_slice(&(bq as i32).to_le_bytes());
            } else {
                bias.extend_from_slice(&(bq as i64).to_le_bytes());
            }
            push_requant(&mut requant, s_in * s_w / s_out)?;
        }
        out_layers[k] = [weights, bias, requant];
    }

    let mut new_header = header.clone();
    new_header.quant = quant;
    new_header.norm_scale.iter_mut().for_each(|s| *s = s.abs());
    new_header.scales = QuantScales {
        input: act_scales[0] as f32,
        hidden1: act_scales[1] as f32,
        hidden2: act_scales[2] as f32,
        output: act_scales[3] as f32,
    };
    Ok((
        OwnedModel {
            header: new_header,
            input_quant,
            layers: out_layers,
        },
        report,
    ))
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
}
