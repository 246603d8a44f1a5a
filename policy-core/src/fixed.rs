//! Integer-only inference for FPU-less cores (Cortex-M0/M3): no floating point anywhere.
//!
//! # Number formats
//! - The raw state arrives in Q16.16 (`i32`, metres times 65536): see [`to_q16`] on the host.
//! - Input quantization, per input `i`: `x_i = clamp(R(s_i - offset_i; m_i, shift_i))`, which
//!   folds the model's input normalisation and the first activation scale into one integer step.
//! - Weights are symmetric per output channel (int8 or int16), stored *output-major*
//!   (`w[j * IN + i]`) so each output is one contiguous dot product, the layout the Cortex-M4 DSP
//!   dual multiply-accumulate wants.
//! - Activations are int8 (`|a| <= 127`) or int16 (`|a| <= 32767`), held in `i16` lanes.
//! - Accumulators are `i32` for int8 weights (validated to be overflow-free for the model's sizes
//!   and biases) and `i64` for int16 weights. Biases are in accumulator units: for int8 layers an
//!   `i16` mantissa per channel and one exponent per layer (`b = mantissa << exponent`, the
//!   exponent last in the blob, at most [`MAX_BIAS_EXPONENT`]); `i64` for int16 layers.
//! - Requantization: one multiplier in `1..=32767` per output channel and one shift per layer
//!   (see [`requant_bytes`]).
//! - Hidden outputs: `a_j = clamp(R(max(acc_j, 0); m_j, shift_j), 0, act_max)`; the Q-values:
//!   `q_j = clamp(R(acc_j; m_j, shift_j), i32::MIN, i32::MAX)` on one common scale for all
//!   actions, so the integer argmax is meaningful.
//!
//! # The one rounding rule
//! `R(v; m, shift) = (v * m + 2^(shift-1)) >> shift` with an arithmetic shift: the exact product
//! `v * m / 2^shift` rounded to the nearest integer, ties toward positive infinity. The product is
//! formed in `i64` for int8 layers (|acc| < 2^31 and 0 < m < 2^31 keep it below 2^62) and in
//! `i128` for int16 layers and for the input step, so it never overflows.
//!
//! # Schemes per layer
//! [`FixedMlp`] takes the hidden layers' scheme and, separately, the output layer's: a model
//! may pair int8 hidden layers with an int16 output layer
//! (`header::Quantization::Int8WideOutput`), each layer following its own scheme's rules above.

use core::marker::PhantomData;

pub use crate::fixed_error::FixedError;
use crate::layout::InputRecord;

pub use crate::fixed_scheme::{
    int8_bias_exponent, requant_bytes, requant_record, requantize_i128, requantize_i64, to_q16,
    FixedScheme, Int16, Int8, INPUT_RECORD_BYTES, MAX_BIAS_EXPONENT, REQUANT_MULTIPLIER_BYTES,
};

/// One integer layer as borrowed bytes.
#[derive(Debug, Clone, Copy)]
pub struct FixedLayer<'a> {
    /// `outputs * inputs` weights, output-major.
    pub weights: &'a [u8],
    /// `outputs` biases in accumulator units.
    pub bias: &'a [u8],
    /// `outputs` multipliers and the layer's shift (see [`requant_bytes`]).
    pub requant: &'a [u8],
}

/// The integer result of one inference: Q-values on the common output scale and saturations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FixedOutput<const O: usize> {
    /// Q-values in output units (multiply by the model's output scale for floats).
    pub q: [i32; O],
    /// The greedy action over all outputs (lowest index wins ties).
    pub action: usize,
    /// How many values were clamped (inputs, hidden activations and outputs).
    pub clamps: u32,
}

/// A validated, borrowed integer network; inference through it cannot fail or panic.
///
/// `S` is the hidden layers' scheme and `SO` the output layer's (the same unless the model is
/// [`Quantization::Int8WideOutput`](crate::header::Quantization::Int8WideOutput)).
#[derive(Debug, Clone, Copy)]
pub struct FixedMlp<
    'a,
    S: FixedScheme,
    const I: usize,
    const H1: usize,
    const H2: usize,
    const O: usize,
    SO: FixedScheme = S,
> {
    input: &'a [u8],
    layers: [FixedLayer<'a>; 3],
    act_max: i16,
    _scheme: PhantomData<(S, SO)>,
}

fn check_len(
    layer: usize,
    part: &'static str,
    bytes: &[u8],
    expected: usize,
) -> Result<(), FixedError> {
    if bytes.len() == expected {
        Ok(())
    } else {
        Err(FixedError::Length {
            layer,
            part,
            expected,
            found: bytes.len(),
        })
    }
}

fn check_shift(layer: usize, channel: usize, shift: u8) -> Result<(), FixedError> {
    if (1..=62).contains(&shift) {
        Ok(())
    } else {
        Err(FixedError::Shift {
            layer,
            channel,
            shift,
        })
    }
}

fn check_multiplier(layer: usize, channel: usize, m: i32) -> Result<(), FixedError> {
    if m > 0 {
        Ok(())
    } else {
        Err(FixedError::Multiplier { layer, channel })
    }
}

/// Input records: offset, multiplier and shift per input.
fn check_input_records(records: &[u8]) -> Result<(), FixedError> {
    for channel in 0..InputRecord::count(records) {
        let rec = InputRecord::read(records, channel);
        check_shift(usize::MAX, channel, rec.shift)?;
        check_multiplier(usize::MAX, channel, rec.multiplier)?;
    }
    Ok(())
}

/// A layer's requant blob of known length: positive multipliers and a shift in `1..=62`.
fn check_requant(layer: usize, requant: &[u8], outputs: usize) -> Result<(), FixedError> {
    check_shift(layer, 0, requant[requant.len() - 1])?;
    for channel in 0..outputs {
        check_multiplier(layer, channel, requant_record(requant, channel).0)?;
    }
    Ok(())
}

/// Checks one layer's blob lengths, requantization records and (int8) accumulator bound.
fn check_layer<L: FixedScheme>(
    k: usize,
    layer: &FixedLayer<'_>,
    (n_in, n_out): (usize, usize),
    act_max: i16,
) -> Result<(), FixedError> {
    check_len(k, "weights", layer.weights, n_in * n_out * L::WEIGHT_BYTES)?;
    check_len(k, "bias", layer.bias, L::bias_bytes(n_out))?;
    check_len(k, "requant", layer.requant, requant_bytes(n_out))?;
    check_requant(k, layer.requant, n_out)?;
    if L::WEIGHT_BYTES == 1 {
        // Prove the i32 accumulator cannot overflow: |bias| + IN * max|w| * max|a|.
        let worst_dot = n_in as i64 * L::WEIGHT_MAX * act_max as i64;
        let exponent = layer.bias[layer.bias.len() - 1];
        if exponent > MAX_BIAS_EXPONENT {
            return Err(FixedError::BiasExponent { layer: k, exponent });
        }
        for channel in 0..n_out {
            if L::bias(layer.bias, channel).abs() + worst_dot > i32::MAX as i64 {
                return Err(FixedError::AccumulatorOverflow { layer: k, channel });
            }
        }
    }
    Ok(())
}

impl<
        'a,
        S: FixedScheme,
        const I: usize,
        const H1: usize,
        const H2: usize,
        const O: usize,
        SO: FixedScheme,
    > FixedMlp<'a, S, I, H1, H2, O, SO>
{
    /// Validates every length, shift, multiplier and accumulator bound once.
    pub fn new(
        input: &'a [u8],
        layers: [FixedLayer<'a>; 3],
        act_bits: u8,
    ) -> Result<Self, FixedError> {
        let act_max: i16 = match (act_bits, S::WEIGHT_BYTES) {
            (8, 1) => 127,
            (16, _) => i16::MAX,
            _ => return Err(FixedError::ActivationBits(act_bits)),
        };
        check_len(usize::MAX, "records", input, I * INPUT_RECORD_BYTES)?;
        check_input_records(input)?;
        check_layer::<S>(0, &layers[0], (I, H1), act_max)?;
        check_layer::<S>(1, &layers[1], (H1, H2), act_max)?;
        check_layer::<SO>(2, &layers[2], (H2, O), act_max)?;
        Ok(Self {
            input,
            layers,
            act_max,
            _scheme: PhantomData,
        })
    }

    /// Largest activation magnitude (127 or 32767).
    pub fn activation_max(&self) -> i16 {
        self.act_max
    }

    /// Quantizes a Q16.16 state into first-layer activations, counting clamps.
    pub fn quantize_input(&self, state_q16: &[i32; I], clamps: &mut u32) -> [i16; I] {
        let mut x = [0i16; I];
        let max = self.act_max as i64;
        for (i, (xi, &s)) in x.iter_mut().zip(state_q16).enumerate() {
            let rec = InputRecord::read(self.input, i);
            let v = requantize_i128(s as i64 - rec.offset as i64, rec.multiplier, rec.shift);
            *xi = clamp_count(v, -max, max, clamps) as i16;
        }
        x
    }

    /// Q-values and the greedy action for a Q16.16 state.
    pub fn q_values(&self, state_q16: &[i32; I]) -> FixedOutput<O> {
        #[cfg(target_arch = "x86_64")]
        {
            if crate::x86::cpu::has(crate::x86::cpu::AVX2) {
                // SAFETY: AVX2 support was just checked; it is all `q_values_avx2` requires.
                return unsafe { self.q_values_avx2(state_q16) };
            }
        }
        self.q_values_portable(state_q16)
    }

    /// The same integer computation with explicit AVX2 kernels (integer results are identical).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn q_values_avx2(&self, state_q16: &[i32; I]) -> FixedOutput<O> {
        use crate::x86::dot::{dense_i16, dense_i8};
        let mut clamps = 0u32;
        let x = self.quantize_input(state_q16, &mut clamps);
        let h1: [i16; H1] = self.hidden_avx2::<I, H1>(0, &x, &mut clamps);
        let h2: [i16; H2] = self.hidden_avx2::<H1, H2>(1, &h1, &mut clamps);
        let layer = &self.layers[2];
        let mut acc = [0i64; O];
        if SO::WEIGHT_BYTES == 1 {
            let mut acc32 = [0i32; O];
            let mut scratch = [0u8; H2];
            dense_i8(layer.weights, layer.bias, &h2, &mut scratch, &mut acc32);
            for (a, &v) in acc.iter_mut().zip(&acc32) {
                *a = v as i64;
            }
        } else {
            dense_i16(layer.weights, layer.bias, &h2, &mut acc);
        }
        let mut q = [0i32; O];
        for (j, (qj, &a)) in q.iter_mut().zip(&acc).enumerate() {
            let (m, shift) = requant_record(layer.requant, j);
            let v = SO::requantize(a, m, shift);
            *qj = clamp_count(v, i32::MIN as i64, i32::MAX as i64, &mut clamps) as i32;
        }
        FixedOutput {
            q,
            action: crate::mlp::argmax(&q),
            clamps,
        }
    }

    /// One hidden layer through the AVX2 kernels: the same values and clamp count as `hidden`.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn hidden_avx2<const IN: usize, const OUT: usize>(
        &self,
        k: usize,
        x: &[i16; IN],
        clamps: &mut u32,
    ) -> [i16; OUT] {
        use crate::x86::dot::{dense_i16, dense_i8_hidden, requant_hidden_i16};
        let layer = &self.layers[k];
        let mut out = [0i16; OUT];
        if S::WEIGHT_BYTES == 1 {
            let mut scratch = [0u8; IN];
            let n = dense_i8_hidden(
                layer.weights,
                layer.bias,
                layer.requant,
                self.act_max,
                x,
                &mut scratch,
                &mut out,
            );
            *clamps = clamps.saturating_add(n);
        } else {
            let mut acc = [0i64; OUT];
            dense_i16(layer.weights, layer.bias, x, &mut acc);
            let n = requant_hidden_i16(&acc, layer.requant, self.act_max, &mut out);
            *clamps = clamps.saturating_add(n);
        }
        out
    }

    /// Q-values without CPU-specific dispatch (what firmware runs).
    pub fn q_values_portable(&self, state_q16: &[i32; I]) -> FixedOutput<O> {
        let mut clamps = 0u32;
        let x = self.quantize_input(state_q16, &mut clamps);
        let h1: [i16; H1] = self.hidden::<I, H1>(0, &x, &mut clamps);
        let h2: [i16; H2] = self.hidden::<H1, H2>(1, &h1, &mut clamps);
        let mut q = [0i32; O];
        let layer = &self.layers[2];
        for (j, qj) in q.iter_mut().enumerate() {
            let acc = Self::accumulate::<SO, H2>(layer, j, &h2);
            let (m, shift) = requant_record(layer.requant, j);
            let v = SO::requantize(acc, m, shift);
            *qj = clamp_count(v, i32::MIN as i64, i32::MAX as i64, &mut clamps) as i32;
        }
        FixedOutput {
            q,
            action: crate::mlp::argmax(&q),
            clamps,
        }
    }

    #[inline(always)]
    fn accumulate<L: FixedScheme, const IN: usize>(
        layer: &FixedLayer<'_>,
        j: usize,
        x: &[i16; IN],
    ) -> i64 {
        let row_bytes = IN * L::WEIGHT_BYTES;
        let row = &layer.weights[j * row_bytes..(j + 1) * row_bytes];
        let bias = L::bias(layer.bias, j);
        // For int8 the sum stays in i32 (proven in `new`), so wrapping here is exact.
        if L::WEIGHT_BYTES == 1 {
            (bias as i32).wrapping_add(L::dot(row, x) as i32) as i64
        } else {
            bias.wrapping_add(L::dot(row, x))
        }
    }

    #[inline(always)]
    fn hidden<const IN: usize, const OUT: usize>(
        &self,
        k: usize,
        x: &[i16; IN],
        clamps: &mut u32,
    ) -> [i16; OUT] {
        let layer = &self.layers[k];
        let mut out = [0i16; OUT];
        let max = self.act_max as i64;
        for (j, o) in out.iter_mut().enumerate() {
            let acc = Self::accumulate::<S, IN>(layer, j, x).max(0);
            let (m, shift) = requant_record(layer.requant, j);
            let v = S::requantize(acc, m, shift);
            *o = clamp_count(v, 0, max, clamps) as i16;
        }
        out
    }
}

/// A validated network with int8 hidden layers, whichever output layer it has: what a caller
/// that serves any int8 file holds (`ModelView::int8_network`).
#[derive(Debug, Clone, Copy)]
pub enum Int8Network<'a, const I: usize, const H1: usize, const H2: usize, const O: usize> {
    /// Every layer int8 (`Quantization::Int8`).
    Int8(FixedMlp<'a, Int8, I, H1, H2, O>),
    /// An int16 output layer (`Quantization::Int8WideOutput`).
    WideOutput(FixedMlp<'a, Int8, I, H1, H2, O, Int16>),
}

impl<const I: usize, const H1: usize, const H2: usize, const O: usize>
    Int8Network<'_, I, H1, H2, O>
{
    /// [`FixedMlp::q_values`] of the network.
    pub fn q_values(&self, state_q16: &[i32; I]) -> FixedOutput<O> {
        match self {
            Self::Int8(net) => net.q_values(state_q16),
            Self::WideOutput(net) => net.q_values(state_q16),
        }
    }

    /// [`FixedMlp::q_values_portable`] of the network.
    pub fn q_values_portable(&self, state_q16: &[i32; I]) -> FixedOutput<O> {
        match self {
            Self::Int8(net) => net.q_values_portable(state_q16),
            Self::WideOutput(net) => net.q_values_portable(state_q16),
        }
    }

    /// [`FixedMlp::quantize_input`] of the network.
    pub fn quantize_input(&self, state_q16: &[i32; I], clamps: &mut u32) -> [i16; I] {
        match self {
            Self::Int8(net) => net.quantize_input(state_q16, clamps),
            Self::WideOutput(net) => net.quantize_input(state_q16, clamps),
        }
    }
}

#[inline(always)]
fn clamp_count(v: i64, lo: i64, hi: i64, clamps: &mut u32) -> i64 {
    if v < lo {
        *clamps = clamps.saturating_add(1);
        lo
    } else if v > hi {
        *clamps = clamps.saturating_add(1);
        hi
    } else {
        v
    }
}

#[cfg(test)]
#[path = "fixed_tests.rs"]
mod tests;
