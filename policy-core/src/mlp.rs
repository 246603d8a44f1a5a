//! Float inference for the fixed-size Q-network `I -> H1 -> H2 -> O` with ReLU.
//!
//! The weights are never copied: [`F32Mlp`] borrows little-endian `f32` words straight from a
//! validated model file (flash on a microcontroller, a file buffer on the host). Layers are stored
//! *input-major* (`w[i * OUT + j]` is the weight from input `i` to output `j`) so that each input
//! contributes one contiguous `axpy` over the outputs: that vectorises without reassociating float
//! sums, and lets the kernel skip inputs that ReLU set to zero (about half of the hidden units).

/// One dense layer as borrowed little-endian `f32` words.
#[derive(Debug, Clone, Copy)]
pub struct F32Layer<'a> {
    /// `inputs * outputs` words, input-major.
    pub weights: &'a [[u8; 4]],
    /// `outputs` words.
    pub bias: &'a [[u8; 4]],
}

/// A borrowed float network whose shape has been checked against its const generics.
#[derive(Debug, Clone, Copy)]
pub struct F32Mlp<'a, const I: usize, const H1: usize, const H2: usize, const O: usize> {
    layers: [F32Layer<'a>; 3],
    offset: [f32; I],
    scale: [f32; I],
}

/// Why a set of layer slices cannot form a network of the requested shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ShapeError {
    /// A weight or bias slice has the wrong number of words.
    Length {
        /// Layer index, 0 for the first hidden layer.
        layer: usize,
        /// `"weights"` or `"bias"`.
        part: &'static str,
        /// Words the shape requires.
        expected: usize,
        /// Words found.
        found: usize,
    },
    /// A parameter is NaN or infinite.
    NonFinite {
        /// Layer index, or `usize::MAX` for the input normalisation.
        layer: usize,
    },
}

impl core::fmt::Display for ShapeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Length {
                layer,
                part,
                expected,
                found,
            } => write!(
                f,
                "layer {layer} {part}: expected {expected} values, found {found}"
            ),
            Self::NonFinite { layer } if *layer == usize::MAX => {
                write!(f, "input normalisation holds a NaN or infinite value")
            }
            Self::NonFinite { layer } => write!(f, "layer {layer} holds a NaN or infinite value"),
        }
    }
}

impl core::error::Error for ShapeError {}

fn check_words(
    layer: usize,
    part: &'static str,
    words: &[[u8; 4]],
    expected: usize,
) -> Result<(), ShapeError> {
    if words.len() != expected {
        return Err(ShapeError::Length {
            layer,
            part,
            expected,
            found: words.len(),
        });
    }
    if words.iter().any(|w| !f32::from_le_bytes(*w).is_finite()) {
        return Err(ShapeError::NonFinite { layer });
    }
    Ok(())
}

impl<'a, const I: usize, const H1: usize, const H2: usize, const O: usize>
    F32Mlp<'a, I, H1, H2, O>
{
    /// Checks lengths and finiteness once, so that inference afterwards cannot fail or panic.
    pub fn new(
        layers: [F32Layer<'a>; 3],
        offset: [f32; I],
        scale: [f32; I],
    ) -> Result<Self, ShapeError> {
        let dims = [(I, H1), (H1, H2), (H2, O)];
        for (k, (layer, (n_in, n_out))) in layers.iter().zip(dims).enumerate() {
            check_words(k, "weights", layer.weights, n_in * n_out)?;
            check_words(k, "bias", layer.bias, n_out)?;
        }
        if offset.iter().chain(scale.iter()).any(|v| !v.is_finite()) {
            return Err(ShapeError::NonFinite { layer: usize::MAX });
        }
        Ok(Self {
            layers,
            offset,
            scale,
        })
    }

    /// The input normalisation `(s - offset) * scale` applied before the first layer.
    pub fn normalise(&self, state: &[f32; I]) -> [f32; I] {
        let mut out = [0.0; I];
        for (((o, s), off), sc) in out.iter_mut().zip(state).zip(&self.offset).zip(&self.scale) {
            *o = (s - off) * sc;
        }
        out
    }

    /// Q-values for a raw (un-normalised) state.
    pub fn q_values(&self, state: &[f32; I]) -> [f32; O] {
        let x = self.normalise(state);
        self.q_values_normalised(&x)
    }

    /// Q-values for a state that is already normalised.
    pub fn q_values_normalised(&self, x: &[f32; I]) -> [f32; O] {
        #[cfg(target_arch = "x86_64")]
        {
            if crate::x86::cpu::has(crate::x86::cpu::FLOAT_KERNEL) {
                // SAFETY: the CPU supports AVX2, FMA and POPCNT (checked just above), the only
                // requirement `forward_avx2_fma` adds over the portable path.
                return unsafe { forward_avx2_fma::<I, H1, H2, O>(&self.layers, x) };
            }
        }
        forward::<Separate, I, H1, H2, O>(&self.layers, x)
    }

    /// The greedy action over all outputs and the Q-values it was chosen from.
    pub fn act(&self, state: &[f32; I]) -> Greedy<f32, O> {
        let q = self.q_values(state);
        Greedy {
            action: argmax(&q),
            q,
        }
    }

    /// The portable (non-FMA) path, exposed so tests can compare it with the dispatched one.
    pub fn q_values_portable(&self, state: &[f32; I]) -> [f32; O] {
        let x = self.normalise(state);
        forward::<Separate, I, H1, H2, O>(&self.layers, &x)
    }
}

/// A greedy decision: the chosen action index and the Q-values behind it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Greedy<T, const O: usize> {
    /// Index of the largest Q-value (lowest index wins ties).
    pub action: usize,
    /// All Q-values.
    pub q: [T; O],
}

/// Index of the largest value; the lowest index wins ties and NaN never wins (all-NaN gives 0).
pub fn argmax<T: PartialOrd + Copy>(values: &[T]) -> usize {
    let mut best: Option<(usize, T)> = None;
    for (i, &v) in values.iter().enumerate() {
        // `v == v` is false only for NaN, which must never be chosen.
        #[allow(clippy::eq_op)]
        let is_number = v == v;
        match best {
            _ if !is_number => {}
            None => best = Some((i, v)),
            Some((_, b)) if v > b => best = Some((i, v)),
            Some(_) => {}
        }
    }
    best.map_or(0, |(i, _)| i)
}

/// How a kernel combines `a * b + c`: fused on CPUs with FMA, separate otherwise.
trait MulAdd {
    fn mul_add(a: f32, b: f32, c: f32) -> f32;
}

/// Separate multiply and add: available everywhere, including soft-float targets.
struct Separate;

impl MulAdd for Separate {
    #[inline(always)]
    fn mul_add(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// The forward pass through the explicit AVX2/FMA kernels of `x86::mlp`: active inputs only,
/// register-blocked, fused (see that module for the order of summation).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
fn forward_avx2_fma<const I: usize, const H1: usize, const H2: usize, const O: usize>(
    layers: &[F32Layer<'_>; 3],
    x: &[f32; I],
) -> [f32; O] {
    use crate::x86::mlp::{active, dense};
    let (mut rows0, mut vals0) = ([0u32; I], [0.0f32; I]);
    let mut h1 = [0.0f32; H1];
    dense(
        layers[0].weights,
        layers[0].bias,
        active(x, H1, &mut rows0, &mut vals0),
        &mut h1,
        true,
    );
    let (mut rows1, mut vals1) = ([0u32; H1], [0.0f32; H1]);
    let mut h2 = [0.0f32; H2];
    dense(
        layers[1].weights,
        layers[1].bias,
        active(&h1, H2, &mut rows1, &mut vals1),
        &mut h2,
        true,
    );
    let (mut rows2, mut vals2) = ([0u32; H2], [0.0f32; H2]);
    let mut q = [0.0f32; O];
    dense(
        layers[2].weights,
        layers[2].bias,
        active(&h2, O, &mut rows2, &mut vals2),
        &mut q,
        false,
    );
    q
}

#[inline(always)]
fn forward<K: MulAdd, const I: usize, const H1: usize, const H2: usize, const O: usize>(
    layers: &[F32Layer<'_>; 3],
    x: &[f32; I],
) -> [f32; O] {
    let h1: [f32; H1] = dense::<K, I, H1>(&layers[0], x, true);
    let h2: [f32; H2] = dense::<K, H1, H2>(&layers[1], &h1, true);
    dense::<K, H2, O>(&layers[2], &h2, false)
}

/// Outputs computed per register block: 64 lanes are eight AVX registers of accumulators, which
/// stay in registers across the whole input loop instead of round-tripping through memory.
const BLOCK: usize = 64;

#[inline(always)]
fn dense<K: MulAdd, const IN: usize, const OUT: usize>(
    layer: &F32Layer<'_>,
    x: &[f32; IN],
    relu: bool,
) -> [f32; OUT] {
    // ReLU leaves about half the hidden units at zero; gather the rest once for all blocks.
    let mut active_idx = [0usize; IN];
    let mut active_val = [0.0f32; IN];
    let mut n = 0;
    for (i, &xi) in x.iter().enumerate() {
        // Branch-free: always write, advance only past non-zero inputs (n <= i < IN, so the
        // slots exist). A data-dependent branch here mispredicts about half the time.
        if let (Some(slot_i), Some(slot_v)) = (active_idx.get_mut(n), active_val.get_mut(n)) {
            *slot_i = i;
            *slot_v = xi;
        }
        n += usize::from(xi != 0.0);
    }
    let (idx, val) = (&active_idx[..n], &active_val[..n]);
    let mut out = [0.0f32; OUT];
    let mut start = 0;
    while start + BLOCK <= OUT {
        let acc = block::<K, BLOCK>(layer, OUT, start, idx, val);
        out[start..start + BLOCK].copy_from_slice(&acc);
        start += BLOCK;
    }
    let tail = &mut out[start..];
    for (o, b) in tail
        .iter_mut()
        .zip(&layer.bias[start.min(layer.bias.len())..])
    {
        *o = f32::from_le_bytes(*b);
    }
    for (&i, &xi) in idx.iter().zip(val) {
        // Lengths were checked in `F32Mlp::new`, so the row always exists.
        if let Some(row) = layer.weights.get(i * OUT + start..(i + 1) * OUT) {
            for (o, w) in tail.iter_mut().zip(row) {
                *o = K::mul_add(xi, f32::from_le_bytes(*w), *o);
            }
        }
    }
    if relu {
        for o in out.iter_mut() {
            *o = o.max(0.0);
        }
    }
    out
}

#[inline(always)]
fn block<K: MulAdd, const B: usize>(
    layer: &F32Layer<'_>,
    stride: usize,
    start: usize,
    idx: &[usize],
    val: &[f32],
) -> [f32; B] {
    let mut acc = [0.0f32; B];
    if let Some(bias) = layer.bias.get(start..start + B) {
        for (a, b) in acc.iter_mut().zip(bias) {
            *a = f32::from_le_bytes(*b);
        }
    }
    for (&i, &xi) in idx.iter().zip(val) {
        let at = i * stride + start;
        if let Some(row) = layer.weights.get(at..at + B) {
            for (a, w) in acc.iter_mut().zip(row) {
                *a = K::mul_add(xi, f32::from_le_bytes(*w), *a);
            }
        }
    }
    acc
}

/// Folds a dueling head `Q_k = V + A_k - mean(A)` into one plain linear layer, exactly.
///
/// `value_w` has `H` weights of the value stream, `adv_w` is `O x H` (output-major) advantage
/// weights. The folded layer is written input-major into `out_w` (`H x O`, the layout
/// [`F32Mlp`] reads) and `out_b` (`O`). Sums are formed in `f64`, so the fold's only rounding is
/// the final cast to `f32`. Returns `false` (writing nothing) when a slice length does not fit.
pub fn fold_dueling(
    value_w: &[f32],
    value_b: f32,
    adv_w: &[f32],
    adv_b: &[f32],
    out_w: &mut [f32],
    out_b: &mut [f32],
) -> bool {
    let h = value_w.len();
    let o = adv_b.len();
    if o == 0 || adv_w.len() != o * h || out_w.len() != o * h || out_b.len() != o {
        return false;
    }
    let inv_o = 1.0 / o as f64;
    let mean_b = adv_b.iter().map(|&b| b as f64).sum::<f64>() * inv_o;
    for (k, ob) in out_b.iter_mut().enumerate() {
        *ob = (value_b as f64 + adv_b[k] as f64 - mean_b) as f32;
    }
    for i in 0..h {
        let mean_w = (0..o).map(|k| adv_w[k * h + i] as f64).sum::<f64>() * inv_o;
        for k in 0..o {
            out_w[i * o + k] = (value_w[i] as f64 + adv_w[k * h + i] as f64 - mean_w) as f32;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_lowest_index_wins_ties_and_skips_nan() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0, 2.0]), 1);
        assert_eq!(argmax(&[f32::NAN, -1.0, -1.0]), 1);
        assert_eq!(argmax(&[f32::NAN, f32::NAN]), 0);
        assert_eq!(argmax::<i32>(&[]), 0);
        assert_eq!(argmax(&[5i32, 7, 7, -1]), 1);
    }

    #[test]
    fn fold_rejects_mismatched_lengths() {
        let mut w = [0.0; 6];
        let mut b = [0.0; 3];
        assert!(!fold_dueling(
            &[1.0, 2.0],
            0.0,
            &[0.0; 5],
            &[0.0; 3],
            &mut w,
            &mut b
        ));
        assert!(fold_dueling(
            &[1.0, 2.0],
            0.0,
            &[0.0; 6],
            &[0.0; 3],
            &mut w,
            &mut b
        ));
    }
}
