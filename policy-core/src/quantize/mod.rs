//! Post-training quantization of a float model into the integer formats of [`crate::fixed`].
//!
//! Host-side only (`alloc`): it uses floats to choose scales, then emits integer parameters.
//! The integer inference is untouched by any of the choices below; they only pick better
//! parameters for it. Layers are fitted in order, each on the inputs the *integer* net
//! actually produces for the calibration states, so later layers compensate earlier errors.
//! - Activations: one symmetric scale per tensor, or per unit ([`ChannelScales`]; by default
//!   per unit for 16-bit tensors only). 16-bit: `2 max|a| / 32767` (one bit of headroom; a unit
//!   keeps at least 1/8 of its tensor's range). 8-bit hidden layers: the clipping of the
//!   calibrated max (30%..100%) that minimises the mean squared rounding-plus-clamping error
//!   (`activation_search`). Per-unit scales cost nothing at inference: the fit works in the
//!   integer net's input units (float weights times input scales), so the scales end up in the
//!   integer weights and multipliers.
//! - Weights: one symmetric scale per output channel, chosen among clippings of
//!   `max_i |w_ij| / w_max` (`scale_search`); each weight rounded down or up so that the
//!   channel's output error `Var(s q.u - w.v)` over the calibration states is smallest
//!   (greedy coordinate descent, AdaRound-style, `optimise_rounding`).
//! - Biases: the float bias plus the mean output error of the channel (`bias_correction`),
//!   rounded to the accumulator unit `s_in * s_w[j]`. int8 biases are stored as `i16` mantissas
//!   with the smallest per-layer exponent that holds the layer's largest bias (rounding then
//!   costs at most `2^(exponent - 1)` accumulator units); a bias beyond the accumulator bound is
//!   clamped and counted.
//! - Multipliers: the real factor `s_in * s_w[j] / s_out` as `m_j * 2^-shift`, `m_j` in
//!   `1..=32767` and one shift per layer, the largest that keeps the layer's largest possible
//!   factor within 15 bits (`layer_shift`). Every candidate weight scale is snapped to the grid
//!   this makes exact (`s = m * s_out / (s_in * 2^shift)`), so the stored multiplier *is* the
//!   fitted scale and the 15-bit width costs no accuracy beyond a grid of relative spacing
//!   2^-14 or finer for the layer's widest channels.
//! - Q-values: one common output scale `max|q| / 2^20`, leaving 2^11 of headroom in `i32` for
//!   states outside the calibration set.
//!
//! Negative normalisation scales are folded into the sign of the first layer's weights, because
//! integer multipliers are positive.

mod fit;
mod grid;

pub use grid::{layer_multiplier, layer_shift, multiplier, MULTIPLIER_MAX};

use alloc::vec;
use alloc::vec::Vec;

use crate::fixed::{
    requant_bytes, requantize_i128, to_q16, FixedScheme, Int16, Int8, INPUT_RECORD_BYTES,
    MAX_BIAS_EXPONENT,
};
use crate::layout::InputRecord;
use crate::model::{ModelError, ModelView, OwnedModel, QuantScales, Quantization};
use fit::{activation_scale, fit_row, refine_outputs, FitMode, IntLayer, LayerStats};

/// A 16-bit channel's activation range is at least its tensor's divided by this.
const WIDE_CHANNEL_FLOOR: f64 = 8.0;

/// Bits of resolution given to the largest calibrated |Q| on the integer output scale.
pub const OUTPUT_BITS: u32 = 20;

/// What quantization did, for the export report.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QuantReport {
    /// Weights clipped to the int range by the weight scale search (0 without it).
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
    /// int8 hidden layers with int8 (8) or int16 (16) activations, int16 output layer.
    Int8WideOutput {
        /// Activation width in bits.
        activation_bits: u8,
    },
}

impl Target {
    /// The integer format `q` names; `None` for `f32`.
    pub fn of(q: Quantization) -> Option<Self> {
        match q {
            Quantization::F32 => None,
            Quantization::Int16 => Some(Self::Int16),
            Quantization::Int8 { activation_bits } => Some(Self::Int8 { activation_bits }),
            Quantization::Int8WideOutput { activation_bits } => {
                Some(Self::Int8WideOutput { activation_bits })
            }
        }
    }

    /// The file format this target writes.
    pub fn quantization(self) -> Quantization {
        match self {
            Self::Int16 => Quantization::Int16,
            Self::Int8 { activation_bits } => Quantization::Int8 { activation_bits },
            Self::Int8WideOutput { activation_bits } => {
                Quantization::Int8WideOutput { activation_bits }
            }
        }
    }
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

/// Which parameter-fitting steps [`quantize_with`] runs (all on by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QuantOptions {
    /// Search each output channel's weight scale among clippings of its max |w|.
    pub scale_search: bool,
    /// Choose each weight's rounding direction to minimise the channel's output error.
    pub optimise_rounding: bool,
    /// Fold each channel's mean output error over the calibration states into its bias.
    pub bias_correction: bool,
    /// Clip 8-bit hidden activation ranges where that lowers their mean squared error.
    pub activation_search: bool,
    /// Which activation tensors get one scale per unit instead of one per tensor.
    pub channel_scales: ChannelScales,
}

/// Which activation tensors [`quantize_with`] scales per unit (input or hidden channel).
///
/// The integer format has no activation scales (they live in the weights and multipliers), so
/// every choice runs on the same inference code. Measured on the trained DQN fixture (1e5
/// held-out states, `fixtures/README.md`): per-unit 8-bit scales raise int8 agreement from
/// 91.3% to 94.6% and cut mean regret from 9.3e-4 to 3.9e-4, but move the goal rate on the
/// evaluation episodes by +0.69 pp (beyond the 0.5 pp the project holds quantized policies
/// to), so 8-bit tensors keep one scale unless asked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelScales {
    /// One scale per tensor.
    PerTensor,
    /// One scale per unit for 16-bit activations, one per tensor for 8-bit ones (the default).
    Wide,
    /// One scale per unit everywhere.
    All,
}

impl Default for QuantOptions {
    fn default() -> Self {
        Self::FULL
    }
}

impl QuantOptions {
    /// Every fitting step.
    pub const FULL: Self = Self {
        scale_search: true,
        optimise_rounding: true,
        bias_correction: true,
        activation_search: true,
        channel_scales: ChannelScales::Wide,
    };
    /// Plain max-abs scales and nearest rounding (the original quantizer, for comparison).
    pub const NAIVE: Self = Self {
        scale_search: false,
        optimise_rounding: false,
        bias_correction: false,
        activation_search: false,
        channel_scales: ChannelScales::PerTensor,
    };
}

/// The multiplier and shift of input `index`'s record for the factor `real`.
fn requant_record(real: f64, index: usize) -> Result<(i32, u8), ModelError> {
    multiplier(real).ok_or(ModelError::Unquantizable {
        part: "input",
        index,
        factor: real,
    })
}

/// Float activations of every calibration state, `states x n` row-major per tensor.
struct FloatActs {
    /// Inputs after normalisation, hidden 1, hidden 2, Q-values.
    acts: [Vec<f64>; 4],
}

fn float_acts(layers: &[FloatLayer], x0: Vec<f64>, states: usize) -> FloatActs {
    let mut acts: [Vec<f64>; 4] = [x0, Vec::new(), Vec::new(), Vec::new()];
    for (k, l) in layers.iter().enumerate() {
        let mut out = Vec::with_capacity(states * l.n_out);
        for row in acts[k].chunks_exact(l.n_in) {
            let mut z: Vec<f64> = l.b.iter().map(|&b| f64::from(b)).collect();
            for (i, &xi) in row.iter().enumerate() {
                for (o, &w) in z.iter_mut().zip(&l.w[i * l.n_out..(i + 1) * l.n_out]) {
                    *o += xi * f64::from(w);
                }
            }
            if k < 2 {
                z.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            out.extend_from_slice(&z);
        }
        acts[k + 1] = out;
    }
    FloatActs { acts }
}

/// Quantizes an `f32` model, calibrating on `states` (raw, un-normalised), with every
/// fitting step of [`QuantOptions`].
pub fn quantize(
    model: &ModelView<'_>,
    target: Target,
    states: &[&[f32]],
) -> Result<(OwnedModel, QuantReport), ModelError> {
    quantize_with(model, target, states, QuantOptions::FULL)
}

/// [`quantize`] with a choice of fitting steps.
pub fn quantize_with(
    model: &ModelView<'_>,
    target: Target,
    states: &[&[f32]],
    options: QuantOptions,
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
    if states.is_empty() {
        return Err(ModelError::ShapeMismatch {
            field: "calibration states",
            expected: 1,
            found: 0,
        });
    }
    let mut x0 = Vec::with_capacity(states.len() * inputs);
    for s in states {
        if s.len() != inputs {
            return Err(ModelError::ShapeMismatch {
                field: "calibration state",
                expected: inputs,
                found: s.len(),
            });
        }
        for (input, ((v, o), sc)) in s
            .iter()
            .zip(&header.norm_offset)
            .zip(&scale_abs)
            .enumerate()
        {
            let x = (v - o) * sc;
            // One infinite input would make its tensor's scale infinite and every factor 0.
            if !x.is_finite() {
                return Err(ModelError::NonFiniteCalibration { input });
            }
            x0.push(f64::from(x));
        }
    }
    let float = float_acts(&layers, x0, states.len());
    let amax = |v: &[f64]| v.iter().fold(0.0f64, |m, a| m.max(a.abs())) as f32;
    let report_max = [0, 1, 2, 3].map(|k| amax(&float.acts[k]));
    let mut report = QuantReport {
        calibration_states: states.len(),
        input_max: report_max[0],
        hidden1_max: report_max[1],
        hidden2_max: report_max[2],
        output_max: report_max[3],
        ..QuantReport::default()
    };

    let quant = target.quantization();
    let act_bits = match target {
        Target::Int8 { activation_bits } | Target::Int8WideOutput { activation_bits } => {
            activation_bits
        }
        Target::Int16 => 16,
    };
    let act_max: f64 = if act_bits == 16 { 32767.0 } else { 127.0 };
    // 16-bit activations can spare one bit of range as headroom for states beyond the
    // calibration set; 8-bit ones cannot, and saturate instead (counted at inference).
    let wide = act_max > 127.0;
    let headroom = if wide { 2.0 } else { 1.0 };
    let positive = |v: f32| if v > 0.0 { v as f64 * headroom } else { 1.0 };
    // One scale per tensor, or per channel: the integer format has no activation scales (they
    // live in the weights and multipliers), so both are the same inference.
    let scale_of = |values: &[f64], k: usize| {
        let m = values.iter().fold(0.0f64, |m, a| m.max(a.abs()));
        if wide || k == 0 {
            positive(m as f32) / act_max
        } else {
            activation_scale(values, m, act_max, options.activation_search)
        }
    };
    let tensor_scales = |k: usize| -> Vec<f64> {
        let n = if k == 0 { inputs } else { dims[k - 1].1 };
        let per_channel = match options.channel_scales {
            ChannelScales::PerTensor => false,
            ChannelScales::Wide => wide,
            ChannelScales::All => true,
        };
        if per_channel {
            // 16-bit channels keep at least 1/WIDE_CHANNEL_FLOOR of the tensor's range: a
            // channel that is nearly idle in calibration would otherwise saturate on the first
            // state that wakes it, and 16 bits have precision to spare.
            let floor = if wide {
                scale_of(&float.acts[k], k) / WIDE_CHANNEL_FLOOR
            } else {
                0.0
            };
            (0..n)
                .map(|j| {
                    let column: Vec<f64> =
                        float.acts[k].iter().skip(j).step_by(n).copied().collect();
                    scale_of(&column, k).max(floor)
                })
                .collect()
        } else {
            vec![scale_of(&float.acts[k], k); n]
        }
    };
    let act_scales: [Vec<f64>; 3] = [tensor_scales(0), tensor_scales(1), tensor_scales(2)];
    let output_scale = positive(report.output_max) / (1u64 << OUTPUT_BITS) as f64;

    let mut input_quant = Vec::with_capacity(inputs * INPUT_RECORD_BYTES);
    let mut input_records = Vec::with_capacity(inputs);
    for (index, ((o, sc), s_in)) in header
        .norm_offset
        .iter()
        .zip(&scale_abs)
        .zip(&act_scales[0])
        .enumerate()
    {
        let offset = to_q16(*o);
        let rec = requant_record(*sc as f64 / (65536.0 * s_in), index)?;
        let record = InputRecord {
            offset,
            multiplier: rec.0,
            shift: rec.1,
        };
        input_quant.extend_from_slice(&record.to_bytes());
        input_records.push((offset, rec));
    }
    // The integer net's own inputs, exactly as `FixedMlp::quantize_input` computes them.
    let max = act_max as i64;
    let mut x_int: Vec<i64> = Vec::with_capacity(states.len() * inputs);
    for s in states {
        for (&v, &(offset, (m, sh))) in s.iter().zip(&input_records) {
            let r = requantize_i128(i64::from(to_q16(v)) - i64::from(offset), m, sh);
            x_int.push(r.clamp(-max, max));
        }
    }

    let mode = FitMode {
        scale_search: options.scale_search,
        optimise_rounding: options.optimise_rounding,
        bias_correction: options.bias_correction,
    };
    let mut out_layers: [[Vec<u8>; 3]; 3] = Default::default();
    for (k, layer) in layers.iter().enumerate() {
        let (n_in, n_out) = (layer.n_in, layer.n_out);
        let w_bytes = quant.weight_bytes(k);
        let w_max = if w_bytes == 1 {
            Int8::WEIGHT_MAX as f64
        } else {
            Int16::WEIGHT_MAX as f64
        };
        let s_in = &act_scales[k];
        let s_out: Vec<f64> = match act_scales.get(k + 1) {
            Some(s) => s.clone(),
            None => vec![output_scale; n_out],
        };
        // The fit works in the integer net's input units: inputs are the integers themselves,
        // the float inputs are divided by their scales and the float weights multiplied by
        // them (which leaves every float product unchanged), so a row's scale is its
        // accumulator unit.
        let u: Vec<f64> = x_int.iter().map(|&a| a as f64).collect();
        let v: Vec<f64> = float.acts[k]
            .iter()
            .enumerate()
            .map(|(t, a)| a / s_in[t % n_in])
            .collect();
        let stats = LayerStats::new(&u, &v, n_in);
        let mut weights = Vec::with_capacity(n_in * n_out * w_bytes);
        let mut bias = Vec::new();
        let mut requant = Vec::with_capacity(requant_bytes(n_out));
        let mut q_all = vec![0i32; n_in * n_out];
        let mut b_all = vec![0i64; n_out];
        let mut multipliers: Vec<i32> = Vec::with_capacity(n_out);
        // int8: the i32 accumulator must hold bias plus the worst dot product (validated).
        let bias_limit = if w_bytes == 1 {
            (Int8::BIAS_MAX as f64).min(i32::MAX as f64 - n_in as f64 * w_max * act_max)
        } else {
            i64::MAX as f64 / 4.0
        };
        let float_rows: Vec<Vec<f64>> = (0..n_out)
            .map(|j| {
                (0..n_in)
                    .map(|i| f64::from(layer.w[i * n_out + j]) * s_in[i])
                    .collect()
            })
            .collect();
        let float_bias: Vec<f64> = layer.b.iter().map(|&b| f64::from(b)).collect();
        // Row j's factor is scale_j / s_out[j], and no candidate scale exceeds
        // max |w_j| / w_max, which fixes the shift.
        let widest_factor = float_rows
            .iter()
            .zip(&s_out)
            .map(|(row, so)| row.iter().fold(0.0f64, |m, v| m.max(v.abs())) / (w_max * so))
            .fold(0.0f64, f64::max);
        let shift =
            layer_shift(widest_factor.max(f64::MIN_POSITIVE)).ok_or(ModelError::Unquantizable {
                part: "layer",
                index: k,
                factor: widest_factor,
            })?;
        let units: Vec<f64> = s_out
            .iter()
            .map(|so| so / libm::exp2(f64::from(shift)))
            .collect();
        // Rounding up never makes a weight overflow its integer range.
        let snap = |unit: f64, scale: f64| {
            let m = libm::ceil(scale / unit).clamp(1.0, f64::from(MULTIPLIER_MAX));
            m * unit
        };
        let mut fits: Vec<_> = float_rows
            .iter()
            .zip(&float_bias)
            .zip(&units)
            .map(|((row, &b), &unit)| fit_row(row, b, &stats, w_max, &|s| snap(unit, s), mode))
            .collect();
        // An all-zero row may take any scale: give it the layer's largest factor, so that its
        // bias needs the fewest bits.
        let widest = fits
            .iter()
            .zip(&float_rows)
            .zip(&s_out)
            .filter(|((_, row), _)| row.iter().any(|w| *w != 0.0))
            .map(|((f, _), so)| f.scale / so)
            .fold(0.0f64, f64::max);
        for (((fit, row), so), &unit) in fits.iter_mut().zip(&float_rows).zip(&s_out).zip(&units) {
            if widest > 0.0 && row.iter().all(|w| *w == 0.0) {
                fit.scale = snap(unit, widest * so);
            }
        }
        if k == 2 && options.optimise_rounding {
            refine_outputs(
                &mut fits,
                &float_rows,
                &float_bias,
                &stats,
                w_max,
                mode.bias_correction,
            );
        }
        for (j, (fit, row)) in fits.iter().zip(&float_rows).enumerate() {
            report.weight_clamps += row
                .iter()
                .filter(|w| (*w / fit.scale).abs() > w_max + 0.5)
                .count();
            for (i, &q) in fit.q.iter().enumerate() {
                q_all[j * n_in + i] = q;
                if w_bytes == 1 {
                    weights.push(q as i8 as u8);
                } else {
                    weights.extend_from_slice(&(q as i16).to_le_bytes());
                }
            }
            let bq = libm::round(fit.bias / fit.scale);
            if bq.abs() > bias_limit {
                report.bias_clamps += 1;
            }
            b_all[j] = bq.clamp(-bias_limit, bias_limit) as i64;
            // Exact: the scale was snapped to this multiplier's grid.
            multipliers.push(layer_multiplier(fit.scale / units[j], 0));
        }
        if w_bytes == 1 {
            // i16 mantissas with the smallest exponent that holds the largest bias.
            let largest = b_all.iter().map(|b| b.unsigned_abs()).max().unwrap_or(0);
            let exponent = (0..=MAX_BIAS_EXPONENT)
                .find(|&e| largest >> e <= i16::MAX as u64)
                .unwrap_or(MAX_BIAS_EXPONENT);
            for b in b_all.iter_mut() {
                let m = libm::round(*b as f64 / libm::exp2(f64::from(exponent)));
                let m = m.clamp(-f64::from(i16::MAX), f64::from(i16::MAX)) as i16;
                bias.extend_from_slice(&m.to_le_bytes());
                *b = i64::from(m) << exponent;
            }
            bias.push(exponent);
        } else {
            for b in &b_all {
                bias.extend_from_slice(&b.to_le_bytes());
            }
        }
        for &m in &multipliers {
            requant.extend_from_slice(&(m as i16).to_le_bytes());
        }
        requant.push(shift);
        let r_all: Vec<(i32, u8)> = multipliers.iter().map(|&m| (m, shift)).collect();
        if k < 2 {
            let int = IntLayer {
                n_in,
                n_out,
                q: &q_all,
                bias: &b_all,
                requant: &r_all,
            };
            x_int = int.run(&x_int, true, max);
        }
        out_layers[k] = [weights, bias, requant];
    }

    let mut new_header = header.clone();
    new_header.quant = quant;
    new_header.norm_scale.iter_mut().for_each(|s| *s = s.abs());
    // Per-channel scales do not fit the header: it records each tensor's largest.
    let widest = |k: usize| act_scales[k].iter().copied().fold(0.0f64, f64::max) as f32;
    new_header.scales = QuantScales {
        input: widest(0),
        hidden1: widest(1),
        hidden2: widest(2),
        output: output_scale as f32,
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
