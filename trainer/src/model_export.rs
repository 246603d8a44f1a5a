//! A float model file exported as another weight format (calibrated, optionally selected and
//! fine-tuned), as safetensors, or as a C array: the work of `wdrq export`, which the command
//! and the Python package share.

use std::path::PathBuf;

use policy_core::model::{ModelView, Quantization};
use serde::Serialize;
use serde_json::json;

use crate::c_array::{c_array, check_symbol};
use crate::calibration::{
    calibration_states, check_select_episodes, quantize_model, select_calibration, QuantPlan,
    Selection, Validation, MAX_CALIBRATION_STATES,
};
use crate::cli::{ExportArgs, ExportFormatArg, EVAL_DEFAULT_SEED};
use crate::env::SceneGenerator;
use crate::files::{check_output, write_atomic, OutputKind, StagedFiles};
use crate::interchange::to_safetensors;
use crate::model_file::load_network;
use crate::qat::{fine_tune, Agreement, QatConfig, QatReport};
use crate::settings::{eval_noise_cov, scene_generator};
use crate::CliResult;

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

/// Exports the model `file` (named `a.model` in errors) as `a` asks and writes `a.out`.
pub fn export_model(file: &[u8], a: &ExportArgs) -> CliResult<Written> {
    let view = ModelView::from_bytes(file).map_err(|e| e.to_string())?;
    let own = view.header().quant;
    check_outputs(a)?;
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
        if n > MAX_CALIBRATION_STATES {
            return Err(format!("{flag} {n} is more than {MAX_CALIBRATION_STATES}"));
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
        // The selection's flags are checked even when one draw leaves them unread.
        let select_noise =
            eval_noise_cov(a.select_noise_cov).map_err(|e| format!("--select-noise-cov: {e}"))?;
        check_select_episodes(a.select_episodes)?;
        let (model, q, calib, selection) = if a.calibration_draws == 1 {
            let (model, q, calib) = quantize_model(
                &view,
                quant,
                a.channel_scales.into(),
                &generator,
                a.calibration_states,
                a.seed,
            )
            .map_err(|e| e.to_string())?;
            (model, q, calib, None)
        } else {
            let header = view.header();
            let validation = Validation {
                episodes: a.select_episodes,
                seed: a.select_seed,
                noise: &select_noise,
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
    if report.calibration_selection.is_some() && a.select_seed == EVAL_DEFAULT_SEED {
        lines.push(format!(
            "note: --select-seed {EVAL_DEFAULT_SEED} is `wdrq eval`'s default episode seed; \
             evaluate this export on other episodes"
        ));
    }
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

/// Refuses, before any work, outputs that cannot be written: an `--out` (and for C, its
/// header) that something else stands in, a C source named like its header, or a
/// `--c-symbol` C cannot declare.
fn check_outputs(a: &ExportArgs) -> CliResult<()> {
    check_output(&a.out, OutputKind::File)?;
    if a.format == ExportFormatArg::C {
        check_symbol(&a.c_symbol).map_err(|e| format!("--c-symbol: {e}"))?;
        let header_path = c_header_path(a)?;
        check_output(&header_path, OutputKind::File)?;
    }
    Ok(())
}

/// The header `--format c` writes beside `--out`: its name with the extension `.h`.
fn c_header_path(a: &ExportArgs) -> CliResult<PathBuf> {
    let header_path = a.out.with_extension("h");
    if header_path == a.out {
        return Err(format!(
            "--out {}: the C source needs another name than its header (model.c writes model.h)",
            a.out.display()
        ));
    }
    Ok(header_path)
}

/// Writes `bytes` (a valid model file) as `--out` (C source) and the header beside it.
fn write_c(a: &ExportArgs, bytes: &[u8]) -> CliResult<Written> {
    let header_path = c_header_path(a)?;
    let header_name = header_path
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| format!("--out {}: not a file name", a.out.display()))?;
    let c = c_array(bytes, &a.c_symbol, header_name).map_err(|e| format!("--c-symbol: {e}"))?;
    // Both or neither: the source, which includes the header, goes into place last.
    let mut staged = StagedFiles::default();
    staged.write(&header_path, c.header.as_bytes())?;
    staged.write(&a.out, c.source.as_bytes())?;
    staged.commit()?;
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
    let train = calibration_states(generator, a.fine_tune_states.max(1), a.seed ^ 0x5154_0001)
        .map_err(|e| e.to_string())?;
    let validation = calibration_states(
        generator,
        (a.fine_tune_states / 4).max(1),
        a.seed ^ 0x5154_0002,
    )
    .map_err(|e| e.to_string())?;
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
