//! `wdrq eval` goal rates of the quantized policies against the float policy.
//!
//! The check: every int8 and int16 policy's goal rate within 0.5 percentage points of
//! the float policy's, on the same 1e4 episodes (the CLI's defaults: `SceneGenerator::Authors`,
//! Gaussian noise with Sigma = 0.15, seed 1). It runs `trainer::env::evaluate` through the
//! CLI's own policy adapter (`with_policy`) on the trained fixtures `dqn-f32`, `dqn-i16`,
//! `dqn-i8` (or `WDRQ_MODEL_F32/I16/I8`), on i8a16 (int8 weights, 16-bit activations)
//! quantized here exactly as `wdrq export --quant i8a16` does (4096 calibration states,
//! calibration seed 7, so none of them is an evaluation episode), and on the fine-tuned i8a16
//! fixture `dqn-i8a16` (`WDRQ_MODEL_I8A16`; `wdrq export --fine-tune-rounds`, `fixtures/README.md`).
//! `dqn-i8` is fine-tuned too. `dqn-i8a16o16` (`WDRQ_MODEL_I8A16O16`) keeps int8 hidden layers
//! and an int16 output layer.
//!
//! Release only (`cargo test --release -p tests --test quantized_goal_rate -- --nocapture`,
//! a few seconds); `WDRQ_GOAL_RATE_EPISODES` overrides the episode count.
//!
//! Every format's gap is printed, and the 0.5 pp target is asserted for each of them.

use std::env;
use std::path::{Path, PathBuf};

use policy_core::model::{ModelView, Quantization};
use trainer::calibration::quantize_model;
use trainer::cli::ChannelScalesArg;
use trainer::env::{evaluate, SceneGenerator};
use trainer::model_file::with_policy;
use trainer::settings::eval_noise_cov;

/// The tolerance on the goal rate, in percentage points.
const TOLERANCE_PP: f64 = 0.5;
/// Evaluation seed and episode count of `wdrq eval`'s defaults.
const EVAL_SEED: u64 = 1;
/// `wdrq export`'s calibration defaults.
const CALIBRATION_STATES: usize = 4096;
const CALIBRATION_SEED: u64 = 7;

fn model(var: &str, default: &str) -> Vec<u8> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let path = match env::var_os(var) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => root.join("fixtures").join(default),
    };
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "1e4 episodes per format: run with --release"
)]
fn quantized_goal_rates_match_float() {
    let episodes: usize = env::var("WDRQ_GOAL_RATE_EPISODES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let f32_bytes = model("WDRQ_MODEL_F32", "dqn-f32.wdrq");
    let view = ModelView::from_bytes(&f32_bytes).expect("f32 model");
    let header = view.header().clone();
    let generator = SceneGenerator::Authors;
    let (i8a16, _, _) = quantize_model(
        &view,
        Quantization::Int8 {
            activation_bits: 16,
        },
        ChannelScalesArg::Wide.into(),
        &generator,
        CALIBRATION_STATES,
        CALIBRATION_SEED,
    )
    .expect("i8a16 quantization");
    let models = [
        ("f32", f32_bytes.clone()),
        ("i16", model("WDRQ_MODEL_I16", "dqn-i16.wdrq")),
        ("i8", model("WDRQ_MODEL_I8", "dqn-i8.wdrq")),
        ("i8a16", i8a16.encode().expect("encode")),
        ("i8a16-tuned", model("WDRQ_MODEL_I8A16", "dqn-i8a16.wdrq")),
        (
            "i8a16o16",
            model("WDRQ_MODEL_I8A16O16", "dqn-i8a16o16.wdrq"),
        ),
    ];
    let noise = eval_noise_cov(0.15).expect("noise");
    let mut rates = Vec::new();
    for (name, bytes) in &models {
        let q = ModelView::from_bytes(bytes)
            .expect("model")
            .header()
            .clone();
        assert_eq!(q.arch, header.arch, "{name}: another architecture");
        let report = with_policy(bytes, |policy| {
            evaluate(
                policy,
                episodes,
                &generator,
                &noise,
                &header.reward,
                &header.dynamics,
                EVAL_SEED,
            )
        })
        .expect("policy")
        .expect("evaluation");
        assert_eq!(report.episodes, episodes);
        rates.push((*name, 100.0 * report.reached));
    }
    let float = rates[0].1;
    println!("goal rate over {episodes} episodes (authors, Sigma 0.15, seed {EVAL_SEED}):");
    for &(name, rate) in &rates {
        let gap = rate - float;
        let verdict = if gap.abs() <= TOLERANCE_PP {
            "within"
        } else {
            "MISSES"
        };
        println!("  {name:>11}: {rate:6.2}%  ({gap:+.2} pp, {verdict} +-{TOLERANCE_PP} pp)");
    }
    for &(name, rate) in &rates[1..] {
        assert!(
            (rate - float).abs() <= TOLERANCE_PP,
            "{name}: goal rate {rate:.2}% vs float {float:.2}%, more than {TOLERANCE_PP} pp"
        );
    }
}
