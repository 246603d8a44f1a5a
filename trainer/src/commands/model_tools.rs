//! `wdrq export`, `wdrq inspect` and `wdrq lipschitz`: working with model files.

use policy_core::model::{ModelView, Quantization};
use serde::Serialize;
use serde_json::json;

use super::common::{eval_noise_cov, scene_generator, CliResult};
use crate::c_array::c_array;
use crate::calibration::{
    calibration_states, quantize_model, select_calibration, QuantPlan, Selection, Validation,
};
use crate::cli::{ExportArgs, ExportFormatArg, InspectArgs, LipschitzArgs};
use crate::env::SceneGenerator;
use crate::export::{from_model, plain_layers};
use crate::files::write_atomic;
use crate::interchange::to_safetensors;
use crate::lipschitz::{estimate, LayerWeights, LipschitzMethod};
use crate::model_file::{load_network, read_model};
use crate::qat::{fine_tune, Agreement, QatConfig, QatReport};

/// Most quantization-aware fine-tuning rounds `wdrq export` accepts.
pub const MAX_FINE_TUNE_ROUNDS: usize = 1_000_000;

/// `wdrq export` report.
#[derive(Debug, Serialize)]
pub struct ExportReport {
    /// Output file.
    pub out: String,
    /// Format written.
    pub quant: &'static str,
    /// Bytes written.
    pub bytes: usize,
    /// Calibration states used.
    pub calibration_states: usize,
    /// Weights clamped while quantizing.
    pub weight_clamps: usize,
    /// Biases clamped to keep the accumulator bound.
    pub bias_clamps: usize,
    /// Activation and output saturations over the calibration states at inference.
    pub inference_clamps: u64,
    /// Calibration states whose integer inference saturated anything.
    pub states_with_clamps: usize,
    /// Quantization-aware fine-tuning, when asked for.
    pub fine_tune: Option<QatReport>,
    /// The calibration draws compared on validation episodes, with `--calibration-draws`.
    pub calibration_selection: Option<Selection>,
}

/// What `wdrq export` wrote: its `--json` report and its text lines.
#[derive(Debug, Clone)]
pub struct Written {
    /// The `--json` output.
    pub report: serde_json::Value,
    /// The text output, a line each.
    pub lines: Vec<String>,
}

/// Runs `wdrq export`.
pub fn export(a: &ExportArgs) -> CliResult<()> {
    let file = read_model(&a.model)?;
    let written = export_model(&file, a)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&written.report).map_err(|e| e.to_string())?
        );
    } else {
        for line in &written.lines {
            println!("{line}");
        }
    }
    Ok(())
}

/// Exports the model `file` (named `a.model` in errors) as `a` asks and writes `a.out`.
pub fn export_model(file: &[u8], a: &ExportArgs) -> CliResult<Written> {
    let view = ModelView::from_bytes(file).map_err(|e| e.to_string())?;
    let own = view.header().quant;
    if a.format == ExportFormatArg::C && a.quant.is_none_or(|q| q == own) {
        return write_c(a, file);
    }
    if own != Quantization::F32 {
        return Err(format!(
            "{}: holds {} weights; export quantizes float models",
            a.model.display(),
            view.header().quant.name()
        ));
    }
    let quant = match (a.format, a.quant) {
        (ExportFormatArg::Safetensors, None | Some(Quantization::F32)) => {
            let bytes = to_safetensors(file).map_err(|e| format!("{}: {e}", a.model.display()))?;
            write_atomic(&a.out, &bytes)?;
            return Ok(Written {
                report: json!({"out": a.out.display().to_string(), "format": "safetensors", "bytes": bytes.len()}),
                lines: vec![format!(
                    "wrote {} (safetensors, f32, {} bytes)",
                    a.out.display(),
                    bytes.len()
                )],
            });
        }
        (ExportFormatArg::Safetensors, Some(q)) => {
            return Err(format!(
                "--format safetensors writes float weights; --quant {} is not possible",
                q.name()
            ));
        }
        (ExportFormatArg::Wdrq, None) => {
            return Err("--quant is required for a .wdrq export (f32, i16, i8, ...)".into());
        }
        (ExportFormatArg::Wdrq | ExportFormatArg::C, Some(q)) => q,
        // Handled above: the file as it is.
        (ExportFormatArg::C, None) => own,
    };
    if a.fine_tune_rounds > MAX_FINE_TUNE_ROUNDS {
        return Err(format!(
            "--fine-tune-rounds {} is more than {MAX_FINE_TUNE_ROUNDS}",
            a.fine_tune_rounds
        ));
    }
    for (flag, n) in [
        ("--calibration-states", a.calibration_states),
        ("--fine-tune-states", a.fine_tune_states),
    ] {
        if n > crate::calibration::MAX_CALIBRATION_STATES {
            return Err(format!(
                "{flag} {n} is more than {}",
                crate::calibration::MAX_CALIBRATION_STATES
            ));
        }
    }
    if a.fine_tune_rounds > 0 && matches!(quant, Quantization::F32 | Quantization::Int16) {
        return Err("--fine-tune-rounds needs int8 hidden weights \
             (--quant i8, i8a16, i8o16 or i8a16o16)"
            .into());
    }
    let (generator, scene_dynamics) = scene_generator(&a.scenes)?;
    let (bytes, report) = if quant == Quantization::F32 {
        let report = ExportReport {
            out: a.out.display().to_string(),
            quant: "f32",
            bytes: file.len(),
            calibration_states: 0,
            weight_clamps: 0,
            bias_clamps: 0,
            inference_clamps: 0,
            states_with_clamps: 0,
            fine_tune: None,
            calibration_selection: None,
        };
        (file.to_vec(), report)
    } else {
        let (model, q, calib, selection) = if a.calibration_draws == 1 {
            let (model, q, calib) = quantize_model(
                &view,
                quant,
                a.channel_scales.into(),
                &generator,
                a.calibration_states,
                a.seed,
            )?;
            (model, q, calib, None)
        } else {
            let noise = eval_noise_cov(a.select_noise_cov)
                .map_err(|e| format!("--select-noise-cov: {e}"))?;
            let header = view.header();
            let validation = Validation {
                episodes: a.select_episodes,
                seed: a.select_seed,
                noise: &noise,
                generator: &generator,
                reward: &header.reward,
                dynamics: &scene_dynamics.unwrap_or(header.dynamics),
            };
            let plan = QuantPlan {
                quant,
                channel_scales: a.channel_scales.into(),
                generator: &generator,
                states: a.calibration_states,
            };
            let kept = select_calibration(file, &plan, a.seed, a.calibration_draws, &validation)?;
            (
                kept.model,
                kept.report,
                kept.calibration,
                Some(kept.selection),
            )
        };
        let mut bytes = model.encode().map_err(|e| e.to_string())?;
        let fine_tune = if a.fine_tune_rounds > 0 {
            let (tuned, r) = fine_tune_export(a, &view, &bytes, &generator)?;
            bytes = tuned;
            Some(r)
        } else {
            None
        };
        let net = load_network(&bytes)?;
        let clamps: Vec<u32> = calib.iter().map(|s| net.answer(s, false).clamps).collect();
        let report = ExportReport {
            out: a.out.display().to_string(),
            quant: quant.name(),
            bytes: bytes.len(),
            calibration_states: q.calibration_states,
            weight_clamps: q.weight_clamps,
            bias_clamps: q.bias_clamps,
            inference_clamps: clamps.iter().map(|&c| c as u64).sum(),
            states_with_clamps: clamps.iter().filter(|&&c| c > 0).count(),
            fine_tune,
            calibration_selection: selection,
        };
        (bytes, report)
    };
    if a.format == ExportFormatArg::C {
        return write_c(a, &bytes);
    }
    write_atomic(&a.out, &bytes)?;
    let mut lines = vec![format!(
        "wrote {} ({}, {} bytes); calibration {} states: {} weight / {} bias clamps, \
         {} saturations in {} states at inference",
        report.out,
        report.quant,
        report.bytes,
        report.calibration_states,
        report.weight_clamps,
        report.bias_clamps,
        report.inference_clamps,
        report.states_with_clamps
    )];
    if let Some(sel) = &report.calibration_selection {
        let draws: Vec<String> = sel
            .draws
            .iter()
            .map(|d| format!("{} {:.2}%", d.seed, 100.0 * d.reached))
            .collect();
        lines.push(format!(
            "calibration draw {} kept of {} (seed and goal rate on {} validation episodes, \
             seed {}): {}; float {:.2}%",
            sel.chosen_seed,
            sel.draws.len(),
            sel.episodes,
            sel.seed,
            draws.join(", "),
            100.0 * sel.float_reached
        ));
    }
    if let Some(t) = &report.fine_tune {
        lines.push(format!(
            "fine-tuned {} rounds (best at {}, {} weights changed): validation agreement \
             {:.3}% -> {:.3}%, mean regret {:.2e} -> {:.2e} on {} states",
            a.fine_tune_rounds,
            t.best_round,
            t.weights_changed,
            100.0 * t.before.agreement,
            100.0 * t.after.agreement,
            t.before.mean_regret,
            t.after.mean_regret,
            t.validation_states
        ));
    }
    let report = serde_json::to_value(&report).map_err(|e| e.to_string())?;
    Ok(Written { report, lines })
}

/// Writes `bytes` (a valid model file) as `--out` (C source) and the header beside it.
fn write_c(a: &ExportArgs, bytes: &[u8]) -> CliResult<Written> {
    let header_path = a.out.with_extension("h");
    if header_path == a.out {
        return Err(format!(
            "--out {}: the C source needs another name than its header (model.c writes model.h)",
            a.out.display()
        ));
    }
    let header_name = header_path
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| format!("--out {}: not a file name", a.out.display()))?;
    let c = c_array(bytes, &a.c_symbol, header_name).map_err(|e| format!("--c-symbol: {e}"))?;
    write_atomic(&header_path, c.header.as_bytes())?;
    write_atomic(&a.out, c.source.as_bytes())?;
    let view = ModelView::from_bytes(bytes).map_err(|e| e.to_string())?;
    Ok(Written {
        report: json!({
            "out": a.out.display().to_string(),
            "header": header_path.display().to_string(),
            "format": "c",
            "quant": view.header().quant.name(),
            "model_id": format!("{:08x}", view.model_id()),
            "bytes": bytes.len(),
        }),
        lines: vec![format!(
            "wrote {} and {} ({} model {:08x}, {} bytes as `{}`)",
            a.out.display(),
            header_path.display(),
            view.header().quant.name(),
            view.model_id(),
            bytes.len(),
            a.c_symbol
        )],
    })
}

/// Runs `--fine-tune-rounds` on the quantized `bytes`, printing validation progress to stderr.
fn fine_tune_export(
    a: &ExportArgs,
    teacher: &ModelView<'_>,
    bytes: &[u8],
    generator: &SceneGenerator,
) -> CliResult<(Vec<u8>, QatReport)> {
    let student = ModelView::from_bytes(bytes).map_err(|e| e.to_string())?;
    // Seeds apart from the calibration draw, so neither set is the other.
    let train = calibration_states(generator, a.fine_tune_states.max(1), a.seed ^ 0x5154_0001)?;
    let validation = calibration_states(
        generator,
        (a.fine_tune_states / 4).max(1),
        a.seed ^ 0x5154_0002,
    )?;
    let config = QatConfig {
        rounds: a.fine_tune_rounds,
        seed: a.seed,
        ..QatConfig::default()
    };
    let show = |round: usize, s: &Agreement| {
        eprintln!(
            "fine-tune round {round:>6}: validation agreement {:.3}%, mean regret {:.2e}, \
             mean |dQ| {:.2e}",
            100.0 * s.agreement,
            s.mean_regret,
            s.mean_abs_dq
        )
    };
    let (model, report) = fine_tune(teacher, &student, &train, &validation, &config, show)
        .map_err(|e| e.to_string())?;
    Ok((model.encode().map_err(|e| e.to_string())?, report))
}

/// How one layer's blobs are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LayerStorage {
    F32,
    /// int8 weights, `i16` bias mantissas and the layer's exponent.
    Int8,
    /// int16 weights, `i64` biases.
    Int16,
}

fn layer_storage(quant: Quantization, layer: usize) -> LayerStorage {
    match quant.weight_bytes(layer) {
        4 => LayerStorage::F32,
        1 => LayerStorage::Int8,
        _ => LayerStorage::Int16,
    }
}

fn blob_values(storage: LayerStorage, bytes: &[u8], kind: &str) -> serde_json::Value {
    let i16s = |b: &[u8]| {
        b.chunks_exact(2)
            .map(|c| i16::from_le_bytes([c[0], c[1]]))
            .collect::<Vec<_>>()
    };
    match (storage, kind) {
        (LayerStorage::F32, _) => json!(bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect::<Vec<_>>()),
        (LayerStorage::Int8, "weights") => {
            json!(bytes.iter().map(|&b| b as i8).collect::<Vec<_>>())
        }
        (LayerStorage::Int16, "weights") => json!(i16s(bytes)),
        (LayerStorage::Int16, "bias") => json!(bytes
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect::<Vec<_>>()),
        // `bias = mantissa << exponent`.
        (LayerStorage::Int8, "bias") => match bytes.split_last() {
            Some((&exponent, mantissas)) => json!({
                "mantissas": i16s(mantissas),
                "exponent": exponent,
            }),
            None => json!(null),
        },
        // One 15-bit multiplier per channel, then the layer's shift (format version 2).
        _ => match bytes.split_last() {
            Some((&shift, multipliers)) => json!({
                "multipliers": i16s(multipliers),
                "shift": shift,
            }),
            None => json!(null),
        },
    }
}

/// Runs `wdrq inspect`.
pub fn inspect(a: &InspectArgs) -> CliResult<()> {
    let file = read_model(&a.model)?;
    let view = ModelView::from_bytes(&file).map_err(|e| e.to_string())?;
    let h = view.header();
    let mut doc = json!({
        "file": a.model.display().to_string(),
        "bytes": file.len(),
        "model_id": format!("{:08x}", view.model_id()),
        "header": serde_json::to_value(h).map_err(|e| e.to_string())?,
        "macs": h.arch.macs(),
    });
    if a.weights {
        let layers: Vec<_> = view
            .body()
            .layers
            .iter()
            .zip(h.arch.layer_dims())
            .enumerate()
            .map(|(k, (l, (n_in, n_out)))| {
                let storage = layer_storage(h.quant, k);
                json!({
                    "inputs": n_in,
                    "outputs": n_out,
                    "layout": if h.quant == Quantization::F32 { "input-major" } else { "output-major" },
                    "weights": blob_values(storage, l.weights, "weights"),
                    "bias": blob_values(storage, l.bias, "bias"),
                    "requant": blob_values(storage, l.requant, "requant"),
                })
            })
            .collect();
        doc["layers"] = json!(layers);
        doc["conventions"] = json!({
            "input": "x = (s - header.norm_offset) * header.norm_scale, element-wise, s the 8 raw \
                      state values in metres (robot x, y, goal x, y, obstacle-1 x, y, obstacle-2 x, y)",
            "layers": "y = W x + b; ReLU after layers 0 and 1, none after layer 2",
            "input-major": "weights[i * outputs + o] is W[o][i] (row i holds input i's weights \
                            to every output); output-major is weights[o * inputs + i]",
            "dueling": "a dueling head is already folded into layer 2 (Q = V + A - mean A); \
                        files hold plain Q-values",
            "outputs": "Q-values of action k = 0..7, the unit move at k * 45 degrees \
                        counter-clockwise from +x, and k = 8 the null action",
            "integer": "integer layers store integers in units of header.scales; see \
                        policy-core's quantize module for the requantization records",
        });
    }
    if a.json || a.weights {
        println!(
            "{}",
            serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?
        );
    } else {
        println!(
            "{}: {} bytes, model id {:08x}",
            a.model.display(),
            file.len(),
            view.model_id()
        );
        println!(
            "  network {}-{}-{}-{} ({} MACs), weights {}",
            h.arch.inputs,
            h.arch.hidden1,
            h.arch.hidden2,
            h.arch.outputs,
            h.arch.macs(),
            h.quant.name()
        );
        println!(
            "  trained: {:?}, epsilon {}, gamma {}, seed {}, {} steps, label {:?}",
            h.training.algorithm,
            h.training.epsilon,
            h.training.gamma,
            h.training.seed,
            h.training.steps,
            h.training.label.as_str()
        );
        println!(
            "  reward: travel {} goal {} obs {} delta {} scale {}",
            h.reward.r_travel, h.reward.r_goal, h.reward.r_obs, h.reward.delta, h.reward.scale
        );
        println!(
            "  input normalisation: offset {:?} scale {:?}",
            h.norm_offset, h.norm_scale
        );
    }
    Ok(())
}

/// Runs `wdrq lipschitz`.
pub fn lipschitz(a: &LipschitzArgs) -> CliResult<()> {
    let file = read_model(&a.model)?;
    let view = ModelView::from_bytes(&file).map_err(|e| e.to_string())?;
    let net = from_model(&view).map_err(|e| e.to_string())?;
    let layers = plain_layers(&net).map_err(|e| e.to_string())?;
    // Fold the input normalisation in so the bounds are per metre of robot position.
    let scale = &view.header().norm_scale;
    let mut first = layers[0].w.clone();
    for row in first.chunks_exact_mut(layers[0].inputs) {
        for (w, s) in row.iter_mut().zip(scale.iter()) {
            *w *= s;
        }
    }
    let mut weights: Vec<LayerWeights<'_>> = layers
        .iter()
        .map(|l| LayerWeights {
            w: &l.w,
            rows: l.outputs,
            cols: l.inputs,
        })
        .collect();
    weights[0].w = &first;
    let methods: Vec<LipschitzMethod> = if a.method.is_empty() {
        vec![
            LipschitzMethod::Naive,
            LipschitzMethod::NaivePosition,
            LipschitzMethod::LipSdpLayer,
        ]
    } else {
        a.method.clone()
    };
    let mut out = Vec::new();
    for m in methods {
        let started = std::time::Instant::now();
        let report = estimate(m, &weights, &[0, 1]).map_err(|e| e.to_string())?;
        out.push(json!({
            "method": m.to_string(),
            "per_action": report.per_action,
            "max": report.max,
            "seconds": started.elapsed().as_secs_f64(),
        }));
        if !a.json {
            println!(
                "{:<15} max K_a = {:.4}  ({:.2} s)  per action {:?}",
                m.to_string(),
                report.max,
                started.elapsed().as_secs_f64(),
                report
                    .per_action
                    .iter()
                    .map(|k| (k * 1e4).round() / 1e4)
                    .collect::<Vec<_>>()
            );
        }
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?
        );
    }
    Ok(())
}
