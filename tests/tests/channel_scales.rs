//! Per-unit activation scales (`ChannelScales`) against one scale per tensor, on the trained DQN
//! fixture: the integer inference is the same code, so the choice must only change accuracy, and
//! per-unit scales must be the better fit where they are used.
//!
//! 3000 held-out generator states (another seed than the calibration's); the full figures over
//! 1e5 states are in `fixtures/README.md`.

use policy_core::actions::policy_action;
use policy_core::fixed::{to_q16, Int8};
use policy_core::mlp::F32Mlp;
use policy_core::model::ModelView;
use policy_core::quantize::{quantize_with, ChannelScales, QuantOptions, Target};
use trainer::calibration::calibration_states;
use trainer::env::{SceneGenerator, EVAL_LAMBDA};

const STATES: usize = 3000;

/// Agreement and mean regret of an int8-weight model against the float policy.
fn fidelity(float: &F32Mlp<'_, 8, 150, 150, 9>, bytes: &[u8], states: &[[f32; 8]]) -> (f64, f64) {
    let view = ModelView::from_bytes(bytes).expect("quantized model reads back");
    let net = view
        .fixed_mlp::<Int8, 8, 150, 150, 9>()
        .expect("int8 network");
    let (mut agree, mut regret) = (0usize, 0.0f64);
    for s in states {
        let qf = float.q_values_portable(s);
        let out = net.q_values(&s.map(to_q16));
        assert_eq!(
            out,
            net.q_values_portable(&s.map(to_q16)),
            "dispatch differs"
        );
        let (af, aq) = (policy_action(&qf, false), policy_action(&out.q, false));
        agree += usize::from(af == aq);
        regret += f64::from(qf[af] - qf[aq]);
    }
    (
        agree as f64 / states.len() as f64,
        regret / states.len() as f64,
    )
}

#[test]
fn per_unit_scales_fit_the_trained_policy_better() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
    let bytes = std::fs::read(root.join("dqn-f32.wdrq")).expect("dqn-f32 fixture");
    let view = ModelView::from_bytes(&bytes).expect("f32 model");
    let float = view.f32_mlp::<8, 150, 150, 9>().expect("f32 network");
    let calib = calibration_states(&SceneGenerator::Authors, 4096, 7).expect("calibration");
    let refs: Vec<&[f32]> = calib.iter().map(|s| s.as_slice()).collect();
    let held_out: Vec<[f32; 8]> = (0..STATES as u64)
        .map(|k| {
            SceneGenerator::Authors
                .start_state(0x00c4_a2e1, k, EVAL_LAMBDA)
                .expect("authors generator")
        })
        .collect();
    let run = |bits: u8, scales: ChannelScales| {
        let options = QuantOptions {
            channel_scales: scales,
            ..QuantOptions::FULL
        };
        let target = Target::Int8 {
            activation_bits: bits,
        };
        let (model, _) = quantize_with(&view, target, &refs, options).expect("quantize");
        let encoded = model.encode().expect("encode");
        fidelity(&float, &encoded, &held_out)
    };
    for bits in [8u8, 16] {
        let tensor = run(bits, ChannelScales::PerTensor);
        let unit = run(bits, ChannelScales::All);
        println!("a{bits}: per tensor {tensor:?}, per unit {unit:?}");
        // Measured over 1e5 states: a8 91.3% -> 94.6%, a16 93.6% -> 96.1%; the margin here is
        // far above the noise of 3000 states (about 0.5 pp).
        assert!(unit.0 > tensor.0 + 0.01, "a{bits}: {unit:?} vs {tensor:?}");
        assert!(unit.1 < tensor.1, "a{bits}: {unit:?} vs {tensor:?}");
    }
    // The default scales 16-bit tensors per unit and leaves 8-bit ones per tensor.
    assert_eq!(run(16, ChannelScales::Wide), run(16, ChannelScales::All));
    assert_eq!(
        run(8, ChannelScales::Wide),
        run(8, ChannelScales::PerTensor)
    );
}
