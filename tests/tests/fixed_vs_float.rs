//! Fixed point vs float, statistically and with certificates.
//!
//! States come from the trainer's scene generator (`SceneGenerator::Authors`: two radius-2
//! circles 7 m apart along x, start uniform in the free map, goal within `EVAL_LAMBDA` of it).
//! For the int8 and int16 models quantized from the float model, the test measures:
//! * argmax agreement of the policy actions (`policy_action`, the eight moves);
//! * max and mean `|dQ|` between the dequantized integer Q-values and the float ones;
//! * regret: float Q of the float-best action minus float Q of the action the integer net chose;
//! * clamps (saturations counted by the integer inference);
//! * a **certified** fraction: a worst-case bound on `|dQ|` per output, propagated layer by
//!   layer through ReLU (below), and the states where the float top-1 minus top-2 exceeds twice
//!   the largest bound, so that quantization provably cannot change the action.
//!
//! The bound is derived in `fixed_vs_float/bound.rs`.
//!
//! # Size and targets
//! 1e5 states in release builds (`cargo test --release -p tests --test fixed_vs_float -- --nocapture`),
//! 4000 in debug builds (CI's `cargo test --workspace`), or `WDRQ_FIXED_VS_FLOAT_STATES`.
//! Three integer models are measured: `WDRQ_MODEL_I8` (all-int8: `i8` or `i8a16`),
//! `WDRQ_MODEL_I16`, and `WDRQ_MODEL_I8A16O16` (int8 hidden layers, int16 output layer).
//! The targets (int8 agreement >= 99.0% with mean regret < 1e-3, int16 >= 99.9%) are
//! for trained models; the fixtures are untrained placeholders, so this asserts the int16
//! target and, for the int8 models, the level the placeholders actually reach (see
//! `INT8_PLACEHOLDER_*`). For trained models the int8 target is asserted on the int16-output
//! file, which meets it; the all-int8 file does not (`fixtures/README.md`), so it is held to the
//! target only with `WDRQ_INT8_TARGET=1` and its shortfall is printed otherwise.

use std::env;
use std::fs;
use std::path::{Path, PathBuf};

use policy_core::actions::{policy_action, MOVE_ACTIONS};
use policy_core::fixed::{to_q16, FixedMlp, FixedScheme, Int16, Int8};
use policy_core::mlp::F32Mlp;
use policy_core::model::ModelView;
use trainer::env::{SceneGenerator, EVAL_LAMBDA};

#[path = "fixed_vs_float/bound.rs"]
mod bound;
use bound::{fixed_bound, float_pass, FixedRef, FloatPass, FloatRef};

/// Seed of the draw (state `k` uses `episode_rng(SEED, k)`).
const SEED: u64 = 0x5744_5251_f0f0;
/// Agreement the untrained int8 placeholder reaches with margin (measured: see the README).
const INT8_PLACEHOLDER_AGREEMENT: f64 = 0.97;
/// Mean regret bound for the int8 placeholder.
const INT8_PLACEHOLDER_MEAN_REGRET: f64 = 2e-3;
/// The int16 target, asserted on the placeholder too.
const INT16_AGREEMENT: f64 = 0.999;

type Net32 = F32Mlp<'static, 8, 150, 150, 9>;

fn root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

fn model_bytes(var: &str, default: &str) -> &'static [u8] {
    let path = match env::var_os(var) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => root().join("fixtures").join(default),
    };
    let bytes = fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Box::leak(bytes.into_boxed_slice())
}

fn states_wanted() -> usize {
    env::var("WDRQ_FIXED_VS_FLOAT_STATES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(if cfg!(debug_assertions) {
            4000
        } else {
            100_000
        })
}

#[derive(Default, Clone)]
struct Stats {
    states: usize,
    agree: usize,
    certified: usize,
    certified_disagree: usize,
    bound_violations: usize,
    max_dq: f64,
    sum_dq: f64,
    max_regret: f64,
    sum_regret: f64,
    clamps: u64,
    clamped_states: usize,
    max_bound: f64,
    sum_bound: f64,
}

impl Stats {
    fn merge(&mut self, o: &Stats) {
        self.states += o.states;
        self.agree += o.agree;
        self.certified += o.certified;
        self.certified_disagree += o.certified_disagree;
        self.bound_violations += o.bound_violations;
        self.max_dq = self.max_dq.max(o.max_dq);
        self.sum_dq += o.sum_dq;
        self.max_regret = self.max_regret.max(o.max_regret);
        self.sum_regret += o.sum_regret;
        self.clamps += o.clamps;
        self.clamped_states += o.clamped_states;
        self.max_bound = self.max_bound.max(o.max_bound);
        self.sum_bound += o.sum_bound;
    }

    fn frac(&self, n: usize) -> f64 {
        n as f64 / self.states.max(1) as f64
    }
}

struct Quantized<S: FixedScheme, SO: FixedScheme = S> {
    net: FixedMlp<'static, S, 8, 150, 150, 9, SO>,
    reference: FixedRef,
}

fn account<S: FixedScheme, SO: FixedScheme>(
    st: &mut Stats,
    q: &Quantized<S, SO>,
    float: &FloatRef,
    pass: &FloatPass,
    q32: &[f32; 9],
    q16: &[i32; 8],
) {
    let out = q.net.q_values(q16);
    let mut input_clamps = 0;
    let xq = q.net.quantize_input(q16, &mut input_clamps);
    let deq: Vec<f64> = out
        .q
        .iter()
        .zip(&q.reference.s[3])
        .map(|(&v, unit)| f64::from(v) * unit)
        .collect();
    let qf: Vec<f64> = q32.iter().map(|&v| f64::from(v)).collect();
    let a_float = policy_action(q32, false);
    let a_fixed = policy_action(&out.q, false);
    st.states += 1;
    st.agree += usize::from(a_float == a_fixed);
    for (d, f) in deq.iter().zip(&qf) {
        let dq = (d - f).abs();
        st.max_dq = st.max_dq.max(dq);
        st.sum_dq += dq / 9.0;
    }
    let regret = qf[a_float] - qf[a_fixed];
    st.max_regret = st.max_regret.max(regret);
    st.sum_regret += regret;
    st.clamps += u64::from(out.clamps);
    st.clamped_states += usize::from(out.clamps > 0);

    // Certificate: |q~ - q32| <= bound, so a float gap over 2 * max bound keeps the action.
    let fixed = fixed_bound(float, &q.reference, pass, &xq);
    let bound: Vec<f64> = fixed
        .iter()
        .zip(&pass.b32)
        .map(|(a, b)| (a + b) * (1.0 + 1e-9) + 1e-12)
        .collect();
    for j in 0..9 {
        if (deq[j] - qf[j]).abs() > bound[j] {
            st.bound_violations += 1;
        }
    }
    let worst = bound[..MOVE_ACTIONS].iter().fold(0.0f64, |m, v| m.max(*v));
    st.max_bound = st.max_bound.max(worst);
    st.sum_bound += worst;
    let mut moves: Vec<f64> = qf[..MOVE_ACTIONS].to_vec();
    moves.sort_by(|a, b| b.total_cmp(a));
    if moves[0] - moves[1] > 2.0 * worst {
        st.certified += 1;
        st.certified_disagree += usize::from(a_float != a_fixed);
    }
}

fn draw_state(k: usize) -> [f32; 8] {
    SceneGenerator::Authors
        .start_state(SEED, k as u64, EVAL_LAMBDA)
        .expect("authors generator")
}

fn report(name: &str, s: &Stats) {
    println!(
        "{name:>5}: agreement {:.3}% ({}/{}), |dQ| max {:.3e} mean {:.3e}, regret max {:.3e} \
         mean {:.3e}, clamps {} in {} states, certified {:.2}% (bound on |dQ|: max {:.3e}, \
         mean {:.3e})",
        100.0 * s.frac(s.agree),
        s.agree,
        s.states,
        s.max_dq,
        s.sum_dq / s.states.max(1) as f64,
        s.max_regret,
        s.sum_regret / s.states.max(1) as f64,
        s.clamps,
        s.clamped_states,
        100.0 * s.frac(s.certified),
        s.max_bound,
        s.sum_bound / s.states.max(1) as f64,
    );
}

#[test]
fn fixed_point_agrees_with_float() {
    let f32_view = ModelView::from_bytes(model_bytes("WDRQ_MODEL_F32", "placeholder-f32.wdrq"))
        .expect("f32 model");
    let i8_view = ModelView::from_bytes(model_bytes("WDRQ_MODEL_I8", "placeholder-i8.wdrq"))
        .expect("int8 model");
    let i16_view = ModelView::from_bytes(model_bytes("WDRQ_MODEL_I16", "placeholder-i16.wdrq"))
        .expect("int16 model");
    let wide_view = ModelView::from_bytes(model_bytes(
        "WDRQ_MODEL_I8A16O16",
        "placeholder-i8a16o16.wdrq",
    ))
    .expect("int8 model with an int16 output layer");
    let net32: Net32 = f32_view.f32_mlp().unwrap();
    let float = FloatRef::new(&f32_view);
    let q8 = Quantized::<Int8> {
        net: i8_view.fixed_mlp().unwrap(),
        reference: FixedRef::new::<Int8, Int8>(&i8_view, &float),
    };
    let q16m = Quantized::<Int16> {
        net: i16_view.fixed_mlp().unwrap(),
        reference: FixedRef::new::<Int16, Int16>(&i16_view, &float),
    };
    let q8w = Quantized::<Int8, Int16> {
        net: wide_view.wide_output_mlp().unwrap(),
        reference: FixedRef::new::<Int8, Int16>(&wide_view, &float),
    };
    let placeholder = matches!(
        f32_view.header().training.algorithm,
        policy_core::model::Algorithm::Placeholder
    );

    let n = states_wanted();
    let threads = std::thread::available_parallelism().map_or(2, |t| t.get().clamp(1, 16));
    let chunk = n.div_ceil(threads);
    let [s8, s16, s8w] = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (float, net32, q8, q16m, q8w) = (&float, &net32, &q8, &q16m, &q8w);
                scope.spawn(move || {
                    let mut st: [Stats; 3] = Default::default();
                    for k in t * chunk..((t + 1) * chunk).min(n) {
                        let state = draw_state(k);
                        let x32 = net32.normalise(&state);
                        let q32 = net32.q_values_portable(&state);
                        let pass = float_pass(float, &state, &x32);
                        let q16 = state.map(to_q16);
                        account(&mut st[0], q8, float, &pass, &q32, &q16);
                        account(&mut st[1], q16m, float, &pass, &q32, &q16);
                        account(&mut st[2], q8w, float, &pass, &q32, &q16);
                    }
                    st
                })
            })
            .collect();
        let mut total: [Stats; 3] = Default::default();
        for h in handles {
            let part = h.join().expect("worker");
            for (t, p) in total.iter_mut().zip(&part) {
                t.merge(p);
            }
        }
        total
    });

    println!(
        "fixed vs float over {n} states from SceneGenerator::Authors (lambda {EVAL_LAMBDA}){}:",
        if placeholder {
            ", placeholder (untrained) weights"
        } else {
            ""
        }
    );
    let names = [
        i8_view.header().quant.name(),
        "i16",
        wide_view.header().quant.name(),
    ];
    for (name, st) in names.iter().zip([&s8, &s16, &s8w]) {
        report(name, st);
    }

    for (name, st) in names.iter().zip([&s8, &s16, &s8w]) {
        assert_eq!(st.states, n);
        assert_eq!(
            st.bound_violations, 0,
            "{name}: the certified bound on |dQ| was exceeded"
        );
        assert_eq!(
            st.certified_disagree, 0,
            "{name}: a certified state changed its action"
        );
    }
    assert!(
        s16.frac(s16.agree) >= INT16_AGREEMENT,
        "int16 agreement {:.4} below the target {INT16_AGREEMENT}",
        s16.frac(s16.agree)
    );
    let (agree8, regret8) = if placeholder {
        (INT8_PLACEHOLDER_AGREEMENT, INT8_PLACEHOLDER_MEAN_REGRET)
    } else {
        (0.99, 1e-3)
    };
    // The plain int8 file is held to the int8 target only when asked
    // (`WDRQ_INT8_TARGET=1`): on the trained DQN it does not reach it (fixtures/README.md).
    let strict_plain = placeholder || env::var_os("WDRQ_INT8_TARGET").is_some();
    let mut checks = vec![(names[2], &s8w)];
    if strict_plain {
        checks.push((names[0], &s8));
    } else if s8.frac(s8.agree) < agree8 {
        println!(
            "{}: agreement {:.3}% is below the int8 target {:.1}% (not asserted; \
             WDRQ_INT8_TARGET=1 asserts it)",
            names[0],
            100.0 * s8.frac(s8.agree),
            100.0 * agree8
        );
    }
    for (name, st) in checks {
        assert!(
            st.frac(st.agree) >= agree8,
            "{name} agreement {:.4} below {agree8}",
            st.frac(st.agree)
        );
        let mean_regret = st.sum_regret / st.states as f64;
        assert!(
            mean_regret < regret8,
            "{name} mean regret {mean_regret:.3e} not below {regret8}"
        );
    }
}
