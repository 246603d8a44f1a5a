//! `wdrq export`, `wdrq inspect` and `wdrq lipschitz`: working with model files.

use policy_core::model::{ModelView, Quantization};
use serde_json::json;

use crate::cli::{ExportArgs, InspectArgs, LipschitzArgs};
use crate::export::{from_model, plain_layers};
use crate::lipschitz::{estimate, LayerWeights, LipschitzMethod};
use crate::model_export::export_model;
use crate::model_file::read_model;
use crate::CliResult;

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
