//! The certificate of `fixed_vs_float`: a worst-case bound on `|dQ|` per output.
//!
//! In real units the integer net computes, per layer `k` with input unit `S_k[i]` per channel
//! and output unit `S_{k+1}[j]`, `z~ = W~ a~ + b~` with effective weights
//! `W~_ji = w_ji r_j S_{k+1}[j] / S_k[i]` and biases `b~_j = b_j r_j S_{k+1}[j]`
//! (`r_j = m_j / 2^shift`, exact), then rounds (`|err| <= S_{k+1}[j] / 2`) and clamps to
//! `[0, act_max S_{k+1}[j]]`. The units are recovered from the file (see `FixedRef::new`).
//! With `a` the exact float activations and `e` a bound on `|a~ - a|`:
//! `|z~ - z| <= |W~| e + |W~ - W| |a| + |b~ - b|`, ReLU and clamping are 1-Lipschitz, and the
//! float net does not clamp, so `e' = |z~ - z| + S_{k+1} / 2 + max(0, relu(z) - act_max S_{k+1})`,
//! except that a unit whose float pre-activation is below `-|z~ - z|` is off in both nets
//! (the integer accumulator is negative, so its activation is exactly 0): `e' = 0`.
//! The input error is computed exactly from the integer input quantization. The float policy
//! itself is computed in f32, so its own rounding (recursive-summation bound
//! `gamma_{n+1} (|b| + sum |w| |x|)`, propagated the same way) is added: the final bound holds
//! against the f32 Q-values the float policy acts on, and the test checks that it holds for
//! every state and output and that every certified state agrees.

use policy_core::fixed::{requant_record, FixedScheme};
use policy_core::layout::InputRecord;
use policy_core::model::{ModelView, Quantization};

fn le_f32(b: &[u8], i: usize) -> f64 {
    f64::from(f32::from_le_bytes([
        b[4 * i],
        b[4 * i + 1],
        b[4 * i + 2],
        b[4 * i + 3],
    ]))
}

/// The float network in f64, output-major, with the quantizer's sign folding applied: input
/// `i` is `(s_i - offset_i) * |scale_i|` and row `i` of the first layer is negated when
/// `scale_i < 0`, which is the same function.
pub(crate) struct FloatRef {
    dims: [(usize, usize); 3],
    /// `w[k][j * n_in + i]`.
    w: [Vec<f64>; 3],
    b: [Vec<f64>; 3],
    offset: [f64; 8],
    scale_abs: [f64; 8],
    sign: [f64; 8],
}

impl FloatRef {
    pub(crate) fn new(view: &ModelView<'_>) -> Self {
        let h = view.header();
        let dims = h.arch.layer_dims();
        let sign: [f64; 8] = std::array::from_fn(|i| h.norm_scale[i].signum() as f64);
        let body = view.body();
        let w = std::array::from_fn(|k| {
            let (n_in, n_out) = dims[k];
            let mut w = vec![0.0; n_in * n_out];
            for i in 0..n_in {
                let s = if k == 0 { sign[i] } else { 1.0 };
                for j in 0..n_out {
                    w[j * n_in + i] = s * le_f32(body.layers[k].weights, i * n_out + j);
                }
            }
            w
        });
        let b = std::array::from_fn(|k| {
            (0..dims[k].1)
                .map(|j| le_f32(body.layers[k].bias, j))
                .collect()
        });
        Self {
            dims,
            w,
            b,
            offset: std::array::from_fn(|i| f64::from(h.norm_offset[i])),
            scale_abs: std::array::from_fn(|i| f64::from(h.norm_scale[i]).abs()),
            sign,
        }
    }
}

/// The integer network as real-valued effective weights, and its distance to the float one.
pub(crate) struct FixedRef {
    /// Real value of one integer unit, per channel: input, hidden1, hidden2 and the Q-values
    /// (whose scale is common).
    pub(crate) s: [Vec<f64>; 4],
    act_max: f64,
    /// `|W~|`, output-major.
    wt_abs: [Vec<f64>; 3],
    /// `|W~ - W|`.
    dw_abs: [Vec<f64>; 3],
    /// `|b~ - b|`.
    db_abs: [Vec<f64>; 3],
}

impl FixedRef {
    /// The file holds no activation scales (quantizers may choose one per channel), so they are
    /// recovered: input scales exactly from the input records, each hidden channel's from its
    /// accumulator unit `u_j` (least squares of `q_j` against the float row in integer input
    /// units) as `u_j / r_j`, the Q-value scale from the header. Any positive `u_j` describes
    /// the integer net exactly (it only relabels the channel's real unit), so the bound below
    /// is valid whatever the fit; a good fit keeps it tight.
    pub(crate) fn new<S: FixedScheme, SO: FixedScheme>(
        view: &ModelView<'_>,
        float: &FloatRef,
    ) -> Self {
        let h = view.header();
        let act_max = match h.quant {
            Quantization::Int8 { activation_bits: 8 }
            | Quantization::Int8WideOutput { activation_bits: 8 } => 127.0,
            _ => 32767.0,
        };
        let body = view.body();
        let input: Vec<f64> = (0..InputRecord::count(body.input_quant))
            .map(|i| InputRecord::read(body.input_quant, i))
            .zip(&float.scale_abs)
            .map(|(rec, sc)| {
                sc * 2f64.powi(i32::from(rec.shift)) / (65536.0 * f64::from(rec.multiplier))
            })
            .collect();
        let mut s: [Vec<f64>; 4] = [
            input,
            Vec::new(),
            Vec::new(),
            vec![f64::from(h.scales.output); float.dims[2].1],
        ];
        let mut wt_abs: [Vec<f64>; 3] = Default::default();
        let mut dw_abs: [Vec<f64>; 3] = Default::default();
        let mut db_abs: [Vec<f64>; 3] = Default::default();
        for k in 0..3 {
            let (n_in, n_out) = float.dims[k];
            let l = &body.layers[k];
            let wb = if k == 2 {
                SO::WEIGHT_BYTES
            } else {
                S::WEIGHT_BYTES
            };
            let bias = |j: usize| {
                if k == 2 {
                    SO::bias(l.bias, j)
                } else {
                    S::bias(l.bias, j)
                }
            };
            let mut next = Vec::with_capacity(n_out);
            for j in 0..n_out {
                let (m, shift) = requant_record(l.requant, j);
                let r = f64::from(m) / 2f64.powi(i32::from(shift));
                let q: Vec<f64> = (0..n_in)
                    .map(|i| {
                        let at = (j * n_in + i) * wb;
                        if wb == 1 {
                            f64::from(l.weights[at] as i8)
                        } else {
                            f64::from(i16::from_le_bytes([l.weights[at], l.weights[at + 1]]))
                        }
                    })
                    .collect();
                let row = &float.w[k][j * n_in..(j + 1) * n_in];
                let unit = if k == 2 {
                    r * s[3][j]
                } else {
                    let qq: f64 = q.iter().map(|q| q * q).sum();
                    let qw: f64 = q
                        .iter()
                        .zip(row)
                        .zip(&s[k])
                        .map(|((q, w), si)| q * w * si)
                        .sum();
                    if qq > 0.0 && qw > 0.0 {
                        qw / qq
                    } else {
                        r * f64::from(h.scales.hidden1.max(h.scales.hidden2))
                    }
                };
                for (i, qi) in q.iter().enumerate() {
                    let wt = qi * unit / s[k][i];
                    wt_abs[k].push(wt.abs());
                    dw_abs[k].push((wt - row[i]).abs());
                }
                let bq = bias(j) as f64;
                db_abs[k].push((bq * unit - float.b[k][j]).abs());
                next.push(unit / r);
            }
            if k < 2 {
                s[k + 1] = next;
            }
        }
        Self {
            s,
            act_max,
            wt_abs,
            dw_abs,
            db_abs,
        }
    }
}

/// `sum_i m[j * n + i] * v[i]` for every `j`.
fn matvec(m: &[f64], v: &[f64], n_out: usize) -> Vec<f64> {
    let n_in = v.len();
    (0..n_out)
        .map(|j| {
            m[j * n_in..(j + 1) * n_in]
                .iter()
                .zip(v)
                .map(|(a, b)| a * b)
                .sum()
        })
        .collect()
}

/// Higham's `gamma_n = n u / (1 - n u)` for f32.
fn gamma(n: usize) -> f64 {
    let nu = n as f64 * 2f64.powi(-24);
    nu / (1.0 - nu)
}

/// Float activations (f64) of one state and the f32 rounding bound of the Q-values.
pub(crate) struct FloatPass {
    /// Inputs and hidden activations `[x, h1, h2]`.
    acts: [Vec<f64>; 3],
    /// Pre-activations of the hidden layers, for the clamp term.
    z: [Vec<f64>; 2],
    /// `|q32 - q64|` bound per output.
    pub(crate) b32: Vec<f64>,
}

pub(crate) fn float_pass(f: &FloatRef, state: &[f32; 8], x32: &[f32; 8]) -> FloatPass {
    let x: Vec<f64> = (0..8)
        .map(|i| (f64::from(state[i]) - f.offset[i]) * f.scale_abs[i])
        .collect();
    let mut e32: Vec<f64> = (0..8)
        .map(|i| (f.sign[i] * f64::from(x32[i]) - x[i]).abs())
        .collect();
    let mut acts: [Vec<f64>; 3] = [x, Vec::new(), Vec::new()];
    let mut z: [Vec<f64>; 2] = Default::default();
    let mut b32 = Vec::new();
    for k in 0..3 {
        let (n_in, n_out) = f.dims[k];
        let a = &acts[k];
        let mut zk = matvec(&f.w[k], a, n_out);
        for (zj, bj) in zk.iter_mut().zip(&f.b[k]) {
            *zj += bj;
        }
        // f32 rounding: inherited error through |W|, plus this layer's summation error.
        let wabs: Vec<f64> = f.w[k].iter().map(|w| w.abs()).collect();
        let inherited = matvec(&wabs, &e32, n_out);
        let mag: Vec<f64> = a.iter().zip(&e32).map(|(a, e)| a.abs() + e).collect();
        let size = matvec(&wabs, &mag, n_out);
        let g = gamma(n_in + 1);
        let ez: Vec<f64> = (0..n_out)
            .map(|j| inherited[j] + g * (f.b[k][j].abs() + size[j]))
            .collect();
        if k < 2 {
            acts[k + 1] = zk.iter().map(|v| v.max(0.0)).collect();
            z[k] = zk;
            e32 = ez;
        } else {
            b32 = ez;
        }
    }
    FloatPass { acts, z, b32 }
}

/// Worst-case `|q~ - q64|` per output for the integer net with input activations `xq`.
pub(crate) fn fixed_bound(f: &FloatRef, q: &FixedRef, pass: &FloatPass, xq: &[i16]) -> Vec<f64> {
    let mut e: Vec<f64> = xq
        .iter()
        .zip(&pass.acts[0])
        .enumerate()
        .map(|(i, (&v, &x))| (f64::from(v) * q.s[0][i] - x).abs())
        .collect();
    for k in 0..3 {
        let n_out = f.dims[k].1;
        let through = matvec(&q.wt_abs[k], &e, n_out);
        // |W~ - W| |a|: the inputs (k = 0) are signed, the hidden activations are not.
        let a_abs: Vec<f64> = pass.acts[k].iter().map(|a| a.abs()).collect();
        let weights = matvec(&q.dw_abs[k], &a_abs, n_out);
        let ez: Vec<f64> = (0..n_out)
            .map(|j| through[j] + weights[j] + q.db_abs[k][j])
            .collect();
        if k < 2 {
            e = (0..n_out)
                .map(|j| {
                    let unit = q.s[k + 1][j];
                    let z = pass.z[k][j];
                    if z + ez[j] < 0.0 {
                        // Both units are certainly off: the integer accumulator is negative,
                        // so R(max(acc, 0)) = 0 exactly, and the float ReLU gives 0 too.
                        return 0.0;
                    }
                    let clamp = (z.max(0.0) - q.act_max * unit).max(0.0);
                    ez[j] + 0.5 * unit + clamp
                })
                .collect();
        } else {
            return ez
                .iter()
                .zip(&q.s[3])
                .map(|(v, unit)| v + 0.5 * unit)
                .collect();
        }
    }
    unreachable!()
}
