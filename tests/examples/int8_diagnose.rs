//! Where does int8 lose the greedy action? Numbers for the quantization diagnosis.
//!
//! `cargo run --release -p tests --example int8_diagnose [-- STATES]` (default 20000 held-out
//! states, drawn like `tests/fixed_vs_float.rs`; calibration states come from the exporter's
//! own draw, `calibration_states(authors, 4096, seed 7)`, so nothing is tuned on these).
//!
//! Prints the float top-1 minus top-2 gap distribution, agreement per gap bucket for the
//! real integer nets (`quantize` output), and an f64 fake-quantization ablation that turns
//! one source of error on at a time: weight rounding per layer, activation rounding/clamping.

use policy_core::actions::policy_action;
use policy_core::fixed::{to_q16, Int16, Int8};
use policy_core::mlp::F32Mlp;
use policy_core::model::{ModelView, Quantization};
use policy_core::quantize::{quantize_with, QuantOptions, Target};
use trainer::calibration::calibration_states;
use trainer::env::{SceneGenerator, EVAL_LAMBDA};

const SEED: u64 = 0x5744_5251_f0f0;

/// One ablation: name, weights per layer, activation (scale, max) per tensor.
type Config = (String, [Vec<f64>; 3], [Option<(f64, f64)>; 3]);

fn draw_state(k: usize) -> [f32; 8] {
    SceneGenerator::Authors
        .start_state(SEED, k as u64, EVAL_LAMBDA)
        .expect("authors generator")
}

fn words(b: &[u8]) -> Vec<f64> {
    b.chunks_exact(4)
        .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
        .collect()
}

/// Float net in f64, output-major.
struct Net {
    dims: [(usize, usize); 3],
    w: [Vec<f64>; 3],
    b: [Vec<f64>; 3],
    off: Vec<f64>,
    sc: Vec<f64>,
}

impl Net {
    fn new(v: &ModelView<'_>) -> Self {
        let h = v.header();
        let dims = h.arch.layer_dims();
        let body = v.body();
        let w = std::array::from_fn(|k| {
            let (n_in, n_out) = dims[k];
            let im = words(body.layers[k].weights);
            let mut w = vec![0.0; n_in * n_out];
            for i in 0..n_in {
                for j in 0..n_out {
                    w[j * n_in + i] = im[i * n_out + j];
                }
            }
            w
        });
        Self {
            dims,
            w,
            b: std::array::from_fn(|k| words(body.layers[k].bias)),
            off: h.norm_offset.iter().map(|&v| f64::from(v)).collect(),
            sc: h.norm_scale.iter().map(|&v| f64::from(v)).collect(),
        }
    }

    /// Forward pass with optional fake quantization: `wq[k]` replaces layer k's weights,
    /// `act[k]` = (scale, max) rounds and clamps activation k (0 = input, 1, 2 hidden).
    fn forward(&self, s: &[f32; 8], w: &[Vec<f64>; 3], act: &[Option<(f64, f64)>; 3]) -> Vec<f64> {
        let mut a: Vec<f64> = (0..8)
            .map(|i| (f64::from(s[i]) - self.off[i]) * self.sc[i])
            .collect();
        for k in 0..3 {
            if let Some((scale, max)) = act[k] {
                a.iter_mut()
                    .for_each(|v| *v = ((*v / scale).round().clamp(-max, max)) * scale);
            }
            let n_in = self.dims[k].0;
            let mut z = self.b[k].clone();
            for (j, zj) in z.iter_mut().enumerate() {
                *zj += w[k][j * n_in..(j + 1) * n_in]
                    .iter()
                    .zip(&a)
                    .map(|(w, x)| w * x)
                    .sum::<f64>();
            }
            if k < 2 {
                z.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            a = z;
        }
        a
    }

    fn acts(&self, s: &[f32; 8]) -> [Vec<f64>; 3] {
        let mut out: [Vec<f64>; 3] = Default::default();
        let mut a: Vec<f64> = (0..8)
            .map(|i| (f64::from(s[i]) - self.off[i]) * self.sc[i])
            .collect();
        for (k, slot) in out.iter_mut().enumerate() {
            *slot = a.clone();
            let (n_in, n_out) = self.dims[k];
            let mut z = self.b[k].clone();
            for (j, zj) in z.iter_mut().enumerate().take(n_out) {
                *zj += self.w[k][j * n_in..(j + 1) * n_in]
                    .iter()
                    .zip(&a)
                    .map(|(w, x)| w * x)
                    .sum::<f64>();
            }
            z.iter_mut().for_each(|v| *v = v.max(0.0));
            a = z;
        }
        out
    }
}

/// Per-output-channel symmetric max-abs rounding to `levels`.
fn fake_weights(w: &[f64], n_in: usize, levels: f64) -> Vec<f64> {
    let mut out = w.to_vec();
    for row in out.chunks_mut(n_in) {
        let m = row.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if m > 0.0 {
            let s = m / levels;
            row.iter_mut().for_each(|v| *v = (*v / s).round() * s);
        }
    }
    out
}

fn gap(q: &[f64]) -> f64 {
    let mut m: Vec<f64> = q[..8].to_vec();
    m.sort_by(|a, b| b.total_cmp(a));
    m[0] - m[1]
}

const EDGES: [f64; 7] = [1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1, f64::INFINITY];

struct Tally {
    agree: [usize; 7],
    total: [usize; 7],
    regret: f64,
    n: usize,
}

impl Tally {
    fn new() -> Self {
        Self {
            agree: [0; 7],
            total: [0; 7],
            regret: 0.0,
            n: 0,
        }
    }
    fn add(&mut self, qf: &[f64], af: usize, aq: usize) {
        let g = gap(qf);
        let b = EDGES.iter().position(|&e| g < e).unwrap_or(6);
        self.total[b] += 1;
        self.agree[b] += usize::from(af == aq);
        self.regret += qf[af] - qf[aq];
        self.n += 1;
    }
    fn line(&self, name: &str) {
        let agree: usize = self.agree.iter().sum();
        let mut s = format!(
            "{name:>22}: agree {:7.3}%  regret {:.2e} | by gap:",
            100.0 * agree as f64 / self.n as f64,
            self.regret / self.n as f64
        );
        for b in 0..7 {
            s += &format!(
                " {:6.2}",
                100.0 * self.agree[b] as f64 / self.total[b].max(1) as f64
            );
        }
        // agreement above gap thresholds
        for t in [1e-3, 1e-2] {
            let first = EDGES.iter().position(|&e| e > t).unwrap();
            let (a, n): (usize, usize) =
                (first..7).fold((0, 0), |(a, n), b| (a + self.agree[b], n + self.total[b]));
            s += &format!(" | gap>{t:.0e}: {:.3}%", 100.0 * a as f64 / n.max(1) as f64);
        }
        println!("{s}");
    }
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf();
    let f32_bytes = std::fs::read(root.join("fixtures/dqn-f32.wdrq")).unwrap();
    let view = ModelView::from_bytes(&f32_bytes).unwrap();
    let net32: F32Mlp<'_, 8, 150, 150, 9> = view.f32_mlp().unwrap();
    let net = Net::new(&view);
    let calib = calibration_states(&SceneGenerator::Authors, 4096, 7).unwrap();
    let refs: Vec<&[f32]> = calib.iter().map(|s| s.as_slice()).collect();
    let states: Vec<[f32; 8]> = (0..n).map(draw_state).collect();
    let qf: Vec<Vec<f64>> = states
        .iter()
        .map(|s| {
            net32
                .q_values_portable(s)
                .iter()
                .map(|&v| f64::from(v))
                .collect()
        })
        .collect();
    let af: Vec<usize> = qf.iter().map(|q| policy_action(q, false)).collect();

    // Gap distribution.
    let mut gaps: Vec<f64> = qf.iter().map(|q| gap(q)).collect();
    gaps.sort_by(|a, b| a.total_cmp(b));
    let pct = |p: f64| gaps[((gaps.len() - 1) as f64 * p) as usize];
    println!("{n} held-out states; float top1-top2 gap over the 8 moves:");
    println!(
        "  p1 {:.2e} p5 {:.2e} p10 {:.2e} p25 {:.2e} p50 {:.2e} p75 {:.2e}",
        pct(0.01),
        pct(0.05),
        pct(0.1),
        pct(0.25),
        pct(0.5),
        pct(0.75)
    );
    let mut s = String::from("  fraction with gap below:");
    for e in &EDGES[..6] {
        s += &format!(
            " {e:.0e}: {:.2}%",
            100.0 * gaps.partition_point(|g| g < e) as f64 / n as f64
        );
    }
    println!("{s}");
    let qmax = qf.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    println!("  max |Q| {qmax:.3}");
    println!("gap buckets (upper edges): {EDGES:?}");

    // Real integer nets from the quantizer (calibrated on the exporter's states).
    let i8t = Target::Int8 { activation_bits: 8 };
    let i8a16 = Target::Int8 {
        activation_bits: 16,
    };
    let full = QuantOptions::FULL;
    let naive = QuantOptions::NAIVE;
    let only = |f: fn(&mut QuantOptions)| {
        let mut o = naive;
        f(&mut o);
        o
    };
    let without = |f: fn(&mut QuantOptions)| {
        let mut o = full;
        f(&mut o);
        o
    };
    let runs = [
        ("i8 naive", i8t, naive),
        ("i8 +bias corr", i8t, only(|o| o.bias_correction = true)),
        ("i8 +rounding", i8t, only(|o| o.optimise_rounding = true)),
        ("i8 +scale search", i8t, only(|o| o.scale_search = true)),
        ("i8 +act search", i8t, only(|o| o.activation_search = true)),
        (
            "i8 full -act search",
            i8t,
            without(|o| o.activation_search = false),
        ),
        (
            "i8 full -rounding",
            i8t,
            without(|o| o.optimise_rounding = false),
        ),
        ("i8 full", i8t, full),
        ("i8a16 naive", i8a16, naive),
        ("i8a16 full", i8a16, full),
        ("i16 naive", Target::Int16, naive),
        ("i16 full", Target::Int16, full),
    ];
    let only_runs: Vec<String> = std::env::var("RUNS")
        .map(|v| v.split(',').map(String::from).collect())
        .unwrap_or_default();
    for (name, target, opts) in runs {
        if !only_runs.is_empty() && !only_runs.iter().any(|r| r == name) {
            continue;
        }
        let t0 = std::time::Instant::now();
        let (model, rep) = quantize_with(&view, target, &refs, opts).unwrap();
        let secs = t0.elapsed().as_secs_f64();
        let bytes = model.encode().unwrap();
        let qv = ModelView::from_bytes(&bytes).unwrap();
        let mut t = Tally::new();
        let mut clamped = 0usize;
        match qv.header().quant {
            Quantization::Int16 => {
                let m = qv.fixed_mlp::<Int16, 8, 150, 150, 9>().unwrap();
                for (k, s) in states.iter().enumerate() {
                    let o = m.q_values(&s.map(to_q16));
                    clamped += usize::from(o.clamps > 0);
                    t.add(&qf[k], af[k], policy_action(&o.q, false));
                }
            }
            _ => {
                let m = qv.fixed_mlp::<Int8, 8, 150, 150, 9>().unwrap();
                for (k, s) in states.iter().enumerate() {
                    let o = m.q_values(&s.map(to_q16));
                    clamped += usize::from(o.clamps > 0);
                    t.add(&qf[k], af[k], policy_action(&o.q, false));
                }
            }
        }
        t.line(name);
        println!("{:>22}  {} bytes, {secs:.1} s to quantize, clamped states {clamped}, scales {:?}, clips {}", "", bytes.len(), qv.header().scales, rep.weight_clamps);
    }

    if std::env::var_os("NO_ABLATION").is_some() {
        return;
    }
    // Fake-quant ablation (f64): which error source costs the action?
    let mut amax = [0.0f64; 3];
    for s in &calib {
        let a = net.acts(s);
        for k in 0..3 {
            amax[k] = amax[k].max(a[k].iter().fold(0.0f64, |m, v| m.max(v.abs())));
        }
    }
    println!("calibration max |activation| (input, h1, h2): {amax:?}");
    let float_w = net.w.clone();
    let q8 = |k: usize| fake_weights(&net.w[k], net.dims[k].0, 127.0);
    let act8 = |k: usize| Some((amax[k] / 127.0, 127.0));
    let none = [None, None, None];
    let mut configs: Vec<Config> = vec![
        ("float (sanity)".into(), float_w.clone(), none),
        ("all weights i8".into(), [q8(0), q8(1), q8(2)], none),
        (
            "all acts i8".into(),
            float_w.clone(),
            [act8(0), act8(1), act8(2)],
        ),
        (
            "all i8 (sim)".into(),
            [q8(0), q8(1), q8(2)],
            [act8(0), act8(1), act8(2)],
        ),
    ];
    // The output layer with its shared (value) component split off: row mean plus
    // mean-free rows, each rounded on its own grid. The mean row's error is common to every
    // action, so it cannot change the argmax.
    let (n_in2, n_out2) = net.dims[2];
    let mean_row: Vec<f64> = (0..n_in2)
        .map(|i| (0..n_out2).map(|j| net.w[2][j * n_in2 + i]).sum::<f64>() / n_out2 as f64)
        .collect();
    let centred: Vec<f64> = (0..n_out2 * n_in2)
        .map(|x| net.w[2][x] - mean_row[x % n_in2])
        .collect();
    let q_mean = fake_weights(&mean_row, n_in2, 127.0);
    let q_centred = fake_weights(&centred, n_in2, 127.0);
    let split2: Vec<f64> = (0..n_out2 * n_in2)
        .map(|x| q_centred[x] + q_mean[x % n_in2])
        .collect();
    let act16 = |k: usize| Some((amax[k] / 32767.0, 32767.0));
    configs.push((
        "weights L2 split only".into(),
        [float_w[0].clone(), float_w[1].clone(), split2.clone()],
        none,
    ));
    configs.push((
        "weights i8, L2 split".into(),
        [q8(0), q8(1), split2.clone()],
        none,
    ));
    configs.push((
        "i8a16 (sim)".into(),
        [q8(0), q8(1), q8(2)],
        [act16(0), act16(1), act16(2)],
    ));
    configs.push((
        "i8a16 L2 split (sim)".into(),
        [q8(0), q8(1), split2.clone()],
        [act16(0), act16(1), act16(2)],
    ));
    configs.push((
        "i8a16, L2 w16 (sim)".into(),
        [q8(0), q8(1), fake_weights(&net.w[2], n_in2, 32767.0)],
        [act16(0), act16(1), act16(2)],
    ));
    configs.push((
        "i8a16, L0 L2 w16 (sim)".into(),
        [
            fake_weights(&net.w[0], net.dims[0].0, 32767.0),
            q8(1),
            fake_weights(&net.w[2], n_in2, 32767.0),
        ],
        [act16(0), act16(1), act16(2)],
    ));
    configs.push((
        "i8 L2 split (sim)".into(),
        [q8(0), q8(1), split2],
        [act8(0), act8(1), act8(2)],
    ));
    for k in 0..3 {
        let mut w = float_w.clone();
        w[k] = q8(k);
        configs.push((format!("weights L{k} only"), w, none));
        let mut a = none;
        a[k] = act8(k);
        configs.push((format!("act {k} only"), float_w.clone(), a));
    }
    for (name, w, act) in &configs {
        let mut t = Tally::new();
        for (k, s) in states.iter().enumerate() {
            let q = net.forward(s, w, act);
            t.add(&qf[k], af[k], policy_action(&q, false));
        }
        t.line(name);
    }
}
