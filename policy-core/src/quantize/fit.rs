//! The numerical parts of quantization: calibration statistics, per-channel scale search with
//! output-error-minimising rounding, activation range choice, and an exact integer layer.
//!
//! Everything is plain sequential `f64` arithmetic in a fixed order, so the result is a pure
//! function of the model and the calibration states.

use alloc::vec;
use alloc::vec::Vec;

use crate::fixed::requantize_i128;

/// Candidate clipping ratios (of the channel's max |w|) tried by the weight scale search.
const WEIGHT_ALPHAS: [f64; 11] = [1.0, 0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55, 0.5];
/// Candidate clipping ratios (of the calibrated max) for 8-bit hidden activation ranges.
const ACT_ALPHAS: [f64; 15] = [
    1.0, 0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55, 0.5, 0.45, 0.4, 0.35, 0.3,
];
/// Coordinate-descent sweeps over a row's weights.
const SWEEPS: usize = 4;

/// First and second moments of a layer's inputs over the calibration states.
///
/// `u` are the inputs the integer net actually sees (dequantized), `v` the float net's; the
/// fit minimises the variance of `s q . u - w . v`, the bias absorbs its mean.
pub(crate) struct LayerStats {
    n: usize,
    mean_u: Vec<f64>,
    mean_v: Vec<f64>,
    /// `Cov(u_i, u_k)`, `n x n`.
    uu: Vec<f64>,
    /// `Cov(u_i, v_k)`, `n x n`.
    uv: Vec<f64>,
}

impl LayerStats {
    /// Moments of `u` and `v`, both `states x n` row-major.
    pub(crate) fn new(u: &[f64], v: &[f64], n: usize) -> Self {
        let states = (u.len() / n.max(1)).max(1);
        let mut mean_u = vec![0.0; n];
        let mut mean_v = vec![0.0; n];
        for (ru, rv) in u.chunks_exact(n).zip(v.chunks_exact(n)) {
            for i in 0..n {
                mean_u[i] += ru[i];
                mean_v[i] += rv[i];
            }
        }
        mean_u.iter_mut().for_each(|m| *m /= states as f64);
        mean_v.iter_mut().for_each(|m| *m /= states as f64);
        let mut uu = vec![0.0; n * n];
        let mut uv = vec![0.0; n * n];
        let mut du = vec![0.0; n];
        let mut dv = vec![0.0; n];
        for (ru, rv) in u.chunks_exact(n).zip(v.chunks_exact(n)) {
            for i in 0..n {
                du[i] = ru[i] - mean_u[i];
                dv[i] = rv[i] - mean_v[i];
            }
            for i in 0..n {
                if du[i] == 0.0 {
                    continue;
                }
                let (row_uu, row_uv) = (&mut uu[i * n..(i + 1) * n], &mut uv[i * n..(i + 1) * n]);
                for k in 0..n {
                    row_uu[k] += du[i] * du[k];
                    row_uv[k] += du[i] * dv[k];
                }
            }
        }
        uu.iter_mut().for_each(|c| *c /= states as f64);
        uv.iter_mut().for_each(|c| *c /= states as f64);
        Self {
            n,
            mean_u,
            mean_v,
            uu,
            uv,
        }
    }
}

/// How one output channel's weights were fitted.
pub(crate) struct RowFit {
    /// Integer weights.
    pub q: Vec<i32>,
    /// Real weight scale.
    pub scale: f64,
    /// Real bias to store: the float bias plus the mean output error (bias correction).
    pub bias: f64,
}

/// What the row fit may do.
#[derive(Clone, Copy)]
pub(crate) struct FitMode {
    pub scale_search: bool,
    pub optimise_rounding: bool,
    pub bias_correction: bool,
}

/// Fits one output channel: weight scale, integer weights and corrected bias.
///
/// Objective: `Var(s q . u - w . v)` over the calibration states, i.e. the output error the
/// rounding causes, measured on the inputs the integer net really sees.
///
/// `snap` maps every candidate scale onto the grid the requant multipliers can represent.
pub(crate) fn fit_row(
    w: &[f64],
    b: f64,
    st: &LayerStats,
    w_max: f64,
    snap: &dyn Fn(f64) -> f64,
    mode: FitMode,
) -> RowFit {
    let n = st.n;
    let col_max = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if col_max == 0.0 {
        return RowFit {
            q: vec![0; n],
            scale: snap(1.0),
            bias: b,
        };
    }
    // t = Cov(u, v) w: the cross term, shared by every candidate scale.
    let t: Vec<f64> = (0..n)
        .map(|i| {
            st.uv[i * n..(i + 1) * n]
                .iter()
                .zip(w)
                .map(|(c, w)| c * w)
                .sum()
        })
        .collect();
    let alphas: &[f64] = if mode.scale_search {
        &WEIGHT_ALPHAS
    } else {
        &WEIGHT_ALPHAS[..1]
    };
    let mut best: Option<(f64, Vec<i32>, f64)> = None;
    for &alpha in alphas {
        let s = snap(alpha * col_max / w_max);
        let mut q: Vec<i32> = w
            .iter()
            .map(|&v| libm::round(v / s).clamp(-w_max, w_max) as i32)
            .collect();
        // g = s A q - t, the half-gradient of the objective in units of s.
        let mut g: Vec<f64> = (0..n)
            .map(|i| {
                let a = &st.uu[i * n..(i + 1) * n];
                s * a.iter().zip(&q).map(|(a, &q)| a * q as f64).sum::<f64>() - t[i]
            })
            .collect();
        if mode.optimise_rounding {
            for _ in 0..SWEEPS {
                let mut changed = false;
                for i in 0..n {
                    let aii = st.uu[i * n + i];
                    if aii <= 0.0 {
                        continue;
                    }
                    // Only moves that stay next to the real value: floor or ceil of w/s.
                    let exact = w[i] / s;
                    for delta in [-1i32, 1] {
                        let nq = q[i] + delta;
                        if (nq as f64).abs() > w_max || (nq as f64 - exact).abs() >= 1.0 {
                            continue;
                        }
                        let d = delta as f64 * s;
                        let gain = 2.0 * d * g[i] + d * d * aii;
                        if gain < -1e-18 {
                            q[i] = nq;
                            let col = &st.uu[i * n..(i + 1) * n];
                            g.iter_mut().zip(col).for_each(|(g, a)| *g += d * a);
                            changed = true;
                            break;
                        }
                    }
                }
                if !changed {
                    break;
                }
            }
        }
        // Objective up to a constant: s^2 q'Aq - 2 s q't = sum_i s q_i (g_i - t_i).
        let obj: f64 = (0..n).map(|i| s * q[i] as f64 * (g[i] - t[i])).sum();
        if best.as_ref().is_none_or(|(o, _, _)| obj < *o) {
            best = Some((obj, q, s));
        }
    }
    let (_, q, scale) = best.unwrap_or_default();
    let bias = corrected_bias(w, b, &q, scale, st, mode.bias_correction);
    RowFit { q, scale, bias }
}

/// The float bias plus the channel's mean output error `w . mean(v) - s q . mean(u)`.
fn corrected_bias(w: &[f64], b: f64, q: &[i32], s: f64, st: &LayerStats, on: bool) -> f64 {
    if !on {
        return b;
    }
    let wv: f64 = w.iter().zip(&st.mean_v).map(|(w, m)| w * m).sum();
    let qu: f64 = q.iter().zip(&st.mean_u).map(|(&q, m)| q as f64 * m).sum();
    b + wv - s * qu
}

/// Weight kept on the common-mode (all-outputs) error by [`refine_outputs`]: the argmax only
/// sees differences between outputs, but `|dQ|` should not drift without bound either.
const COMMON_MODE_WEIGHT: f64 = 0.1;

/// Re-rounds the output layer jointly: minimises `sum_j Var(d_j - c dbar)`-like error, where
/// `d_j` is output `j`'s error and `dbar` their mean, so rounding errors that shift every
/// Q-value alike (and cannot change the argmax) are cheap and differential ones are not.
///
/// `rows[j]` are fits from [`fit_row`] for float rows `w[j]`; scales are kept, roundings stay
/// floor or ceil of `w / s`, biases are recomputed afterwards.
pub(crate) fn refine_outputs(
    rows: &mut [RowFit],
    w: &[Vec<f64>],
    b: &[f64],
    st: &LayerStats,
    w_max: f64,
    bias_correction: bool,
) {
    let n = st.n;
    let outs = rows.len() as f64;
    if rows.len() < 2 {
        return;
    }
    let c = 1.0 - COMMON_MODE_WEIGHT;
    // g[j] = s_j A q_j - Cov(u, v) w_j; h = sum_j g[j].
    let mut g: Vec<Vec<f64>> = rows
        .iter()
        .zip(w)
        .map(|(r, w)| {
            (0..n)
                .map(|i| {
                    let a = &st.uu[i * n..(i + 1) * n];
                    let uv = &st.uv[i * n..(i + 1) * n];
                    r.scale * a.iter().zip(&r.q).map(|(a, &q)| a * q as f64).sum::<f64>()
                        - uv.iter().zip(w).map(|(c, w)| c * w).sum::<f64>()
                })
                .collect()
        })
        .collect();
    let mut h: Vec<f64> = (0..n).map(|i| g.iter().map(|g| g[i]).sum()).collect();
    for _ in 0..SWEEPS {
        let mut changed = false;
        for j in 0..rows.len() {
            let s = rows[j].scale;
            for i in 0..n {
                let aii = st.uu[i * n + i];
                if aii <= 0.0 {
                    continue;
                }
                let exact = w[j][i] / s;
                for delta in [-1i32, 1] {
                    let nq = rows[j].q[i] + delta;
                    if (nq as f64).abs() > w_max || (nq as f64 - exact).abs() >= 1.0 {
                        continue;
                    }
                    let d = delta as f64 * s;
                    let gain =
                        2.0 * d * (g[j][i] - c * h[i] / outs) + d * d * aii * (1.0 - c / outs);
                    if gain < -1e-18 {
                        rows[j].q[i] = nq;
                        let col = &st.uu[i * n..(i + 1) * n];
                        for ((gj, hk), a) in g[j].iter_mut().zip(h.iter_mut()).zip(col) {
                            *gj += d * a;
                            *hk += d * a;
                        }
                        changed = true;
                        break;
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
    for ((r, w), &b) in rows.iter_mut().zip(w).zip(b) {
        r.bias = corrected_bias(w, b, &r.q, r.scale, st, bias_correction);
    }
}

/// The activation scale for `values` (a layer's float activations over the calibration
/// states): the clipping of the calibrated max that minimises the mean squared rounding and
/// clamping error on `levels` steps, or the max itself.
pub(crate) fn activation_scale(values: &[f64], max: f64, levels: f64, search: bool) -> f64 {
    if max <= 0.0 {
        return 1.0 / levels;
    }
    if !search {
        return max / levels;
    }
    let mut best = (f64::INFINITY, max / levels);
    for alpha in ACT_ALPHAS {
        let s = alpha * max / levels;
        let err: f64 = values
            .iter()
            .map(|&v| {
                let r = libm::round(v / s).clamp(-levels, levels) * s;
                (r - v) * (r - v)
            })
            .sum();
        if err < best.0 {
            best = (err, s);
        }
    }
    best.1
}

/// One integer layer exactly as [`crate::fixed`] computes it, for `states x n_in` inputs.
pub(crate) struct IntLayer<'a> {
    pub n_in: usize,
    pub n_out: usize,
    /// Output-major integer weights.
    pub q: &'a [i32],
    pub bias: &'a [i64],
    pub requant: &'a [(i32, u8)],
}

impl IntLayer<'_> {
    /// Hidden activations (`relu`, clamp to `[0, act_max]`) or Q-values (`i32` clamp).
    pub(crate) fn run(&self, x: &[i64], hidden: bool, act_max: i64) -> Vec<i64> {
        let mut out = Vec::with_capacity(x.len() / self.n_in.max(1) * self.n_out);
        for row in x.chunks_exact(self.n_in) {
            for j in 0..self.n_out {
                let w = &self.q[j * self.n_in..(j + 1) * self.n_in];
                let acc =
                    self.bias[j] + w.iter().zip(row).map(|(&w, &a)| w as i64 * a).sum::<i64>();
                let (m, sh) = self.requant[j];
                out.push(if hidden {
                    requantize_i128(acc.max(0), m, sh).clamp(0, act_max)
                } else {
                    requantize_i128(acc, m, sh).clamp(i32::MIN as i64, i32::MAX as i64)
                });
            }
        }
        out
    }
}
