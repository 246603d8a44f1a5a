//! Quantization-aware fine-tuning (`trainer::qat`, `wdrq export --fine-tune-rounds`).

mod common;

use policy_core::actions::policy_action;
use policy_core::fixed::Int8;
use policy_core::model::Quantization;
use policy_core::model::{ModelView, OwnedModel};
use trainer::calibration::{calibration_states, quantize_model};
use trainer::cli::ChannelScalesArg;
use trainer::env::SceneGenerator;
use trainer::model_file::load_network;
use trainer::qat::{fine_tune, QatConfig, QatError};

/// The trained DQN, quantized as `wdrq export --quant <quant>` does.
fn dqn_pair(quant: Quantization) -> (Vec<u8>, Vec<u8>) {
    let teacher = std::fs::read(common::fixture("dqn-f32.wdrq")).expect("dqn-f32 fixture");
    let view = ModelView::from_bytes(&teacher).expect("f32 model");
    let (student, _, _) = quantize_model(
        &view,
        quant,
        ChannelScalesArg::Wide.into(),
        &SceneGenerator::Authors,
        4096,
        7,
    )
    .expect("quantize");
    (teacher, student.encode().expect("encode"))
}

/// Fraction of `states` where the integer `student` picks the float `teacher`'s move.
fn agreement(teacher: &[u8], student: &[u8], states: &[[f32; 8]]) -> f64 {
    let t = ModelView::from_bytes(teacher).expect("teacher");
    let t = t.f32_mlp::<8, 150, 150, 9>().expect("f32");
    let s = load_network(student).expect("student");
    let same = states
        .iter()
        .filter(|st| policy_action(&t.q_values(st), false) == s.action(st))
        .count();
    same as f64 / states.len() as f64
}

/// Fine-tuning moves only weights and bias mantissas, reports what the real integer inference
/// measures, and returns a model at least as good as the quantizer's on validation states.
#[test]
fn fine_tuning_keeps_the_format_and_never_loses_agreement() {
    fine_tune_checks(Quantization::Int8 { activation_bits: 8 });
}

/// The same with an int16 output layer, which stays byte for byte as the quantizer wrote it.
#[test]
fn fine_tuning_a_wide_output_model_leaves_its_output_layer() {
    let tuned = fine_tune_checks(Quantization::Int8WideOutput {
        activation_bits: 16,
    });
    let (_, student) = dqn_pair(Quantization::Int8WideOutput {
        activation_bits: 16,
    });
    let (a, b) = (
        ModelView::from_bytes(&student).unwrap(),
        ModelView::from_bytes(&tuned).unwrap(),
    );
    assert_eq!(a.body().layers[2], b.body().layers[2]);
    assert_ne!(a.body().layers[1].weights, b.body().layers[1].weights);
}

/// Runs a short fine-tuning of the DQN quantized as `quant`, checks it, returns the file.
fn fine_tune_checks(quant: Quantization) -> Vec<u8> {
    let (teacher, student) = dqn_pair(quant);
    let generator = SceneGenerator::Authors;
    let train = calibration_states(&generator, 8192, 11).expect("train states");
    let validation = calibration_states(&generator, 4000, 12).expect("validation states");
    let config = QatConfig {
        rounds: 24,
        batch: 1024,
        eval_every: 8,
        ..QatConfig::default()
    };
    let mut checkpoints = Vec::new();
    let (tuned, report) = fine_tune(
        &ModelView::from_bytes(&teacher).unwrap(),
        &ModelView::from_bytes(&student).unwrap(),
        &train,
        &validation,
        &config,
        |round, a| checkpoints.push((round, a.agreement)),
    )
    .expect("fine-tune");
    let tuned = tuned.encode().expect("encode");
    assert_eq!(
        checkpoints.iter().map(|c| c.0).collect::<Vec<_>>(),
        [0, 8, 16, 24]
    );

    // Same file layout: header, input records and requantization untouched; weights moved.
    let (a, b) = (
        ModelView::from_bytes(&student).unwrap(),
        ModelView::from_bytes(&tuned).unwrap(),
    );
    assert_eq!(tuned.len(), student.len());
    assert_eq!(a.header(), b.header());
    assert_eq!(a.body().input_quant, b.body().input_quant);
    let mut changed = 0;
    for (la, lb) in a.body().layers.iter().zip(&b.body().layers) {
        assert_eq!(la.requant, lb.requant);
        assert_eq!(la.bias.last(), lb.bias.last(), "bias exponent moved");
        changed += la
            .weights
            .iter()
            .zip(lb.weights)
            .filter(|(x, y)| x != y)
            .count();
    }
    assert_eq!(changed, report.weights_changed);

    // The report is the real integer inference's, and never worse than the start.
    let before = agreement(&teacher, &student, &validation);
    let after = agreement(&teacher, &tuned, &validation);
    assert!((report.before.agreement - before).abs() < 1e-12);
    assert!((report.after.agreement - after).abs() < 1e-12);
    assert!(after >= before, "{after} < {before}");
    if report.best_round > 0 {
        assert!(changed > 0 && after > before);
    }
    println!(
        "{quant:?}: validation agreement {:.3}% -> {:.3}% (best round {}, {changed} weights \
         changed)",
        100.0 * before,
        100.0 * after,
        report.best_round
    );
    tuned
}

#[test]
fn fine_tuning_refuses_what_it_cannot_tune() {
    let (teacher, student) = dqn_pair(Quantization::Int8 { activation_bits: 8 });
    let (t, s) = (
        ModelView::from_bytes(&teacher).unwrap(),
        ModelView::from_bytes(&student).unwrap(),
    );
    let states = calibration_states(&SceneGenerator::Authors, 16, 1).unwrap();
    let config = QatConfig {
        rounds: 1,
        ..QatConfig::default()
    };
    let run = |t: &ModelView<'_>, s: &ModelView<'_>, train: &[[f32; 8]]| {
        fine_tune(t, s, train, &states, &config, |_, _| {}).unwrap_err()
    };
    assert_eq!(run(&t, &s, &[]), QatError::Empty("training states"));
    assert_eq!(
        run(&t, &s, &[]).to_string(),
        "fine-tuning needs training states"
    );
    // A float student, and an int16 one, are not int8 models.
    assert!(matches!(run(&t, &t, &states), QatError::Student(_)));
    let i16 = std::fs::read(common::fixture("dqn-i16.wdrq")).unwrap();
    let i16 = ModelView::from_bytes(&i16).unwrap();
    let err = run(&t, &i16, &states);
    assert!(matches!(err, QatError::Student(_)), "{err}");
    // The teacher must be the float model.
    assert!(matches!(run(&s, &s, &states), QatError::Teacher(_)));
    // A student whose inputs are normalised otherwise cannot come from this teacher.
    let mut moved = OwnedModel::from_view(&s);
    moved.header.norm_offset[0] += 1.0;
    let moved = moved.encode().unwrap();
    let moved = ModelView::from_bytes(&moved).unwrap();
    let err = run(&t, &moved, &states);
    assert_eq!(err, QatError::Mismatch("the input normalisation"), "{err}");
}

#[test]
fn export_fine_tune_rejects_non_int8_targets() {
    let out = std::env::temp_dir().join(format!("wdrq-qat-{}.wdrq", std::process::id()));
    let (ok, _, err) = common::run(common::wdrq().args([
        "export",
        "--model",
        common::fixture("placeholder-f32.wdrq").to_str().unwrap(),
        "--quant",
        "i16",
        "--fine-tune-rounds",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(!ok);
    assert!(
        err.contains("--fine-tune-rounds needs int8 hidden weights"),
        "{err}"
    );
    assert!(!out.exists(), "nothing is written on error");
}

#[test]
fn export_fine_tunes_and_reports() {
    let out = std::env::temp_dir().join(format!("wdrq-qat-ok-{}.wdrq", std::process::id()));
    let (ok, stdout, err) = common::run(common::wdrq().args([
        "export",
        "--model",
        common::fixture("placeholder-f32.wdrq").to_str().unwrap(),
        "--quant",
        "i8",
        "--fine-tune-rounds",
        "4",
        "--fine-tune-states",
        "2048",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(ok, "{err}");
    assert!(err.contains("fine-tune round      4"), "{err}");
    let report: serde_json::Value = serde_json::from_str(&stdout).expect("json");
    let t = &report["fine_tune"];
    assert_eq!(t["train_states"], 2048);
    assert_eq!(t["validation_states"], 512);
    let (before, after) = (
        t["before"]["agreement"].as_f64().unwrap(),
        t["after"]["agreement"].as_f64().unwrap(),
    );
    assert!(after >= before && before > 0.5, "{before} -> {after}");
    let bytes = std::fs::read(&out).unwrap();
    ModelView::from_bytes(&bytes)
        .unwrap()
        .fixed_mlp::<Int8, 8, 150, 150, 9>()
        .expect("a valid int8 model");
    std::fs::remove_file(&out).ok();
}
