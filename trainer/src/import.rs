//! A network trained elsewhere (safetensors) as a float model file, under `wdrq import`'s
//! options: what the command, the Python package and the study's authors' rows share.

use std::path::Path;

use policy_core::model::{Algorithm, ModelHeader};
use policy_core::reward::RewardParams;
use policy_core::scene::{Bounds, Scene};
use policy_core::state::InputNorm;

use crate::cli::{ImportArgs, ImportInputArg, ImportPresetArg, RewardArg};
use crate::export::ExportMeta;
use crate::interchange::{exported_header, import_model, parse_output_order, ImportSpec};
use crate::settings::scene_generator;
use crate::train::Algo;
use crate::CliResult;

/// A network read from safetensors under `wdrq import`'s options.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The float model file.
    pub model: Vec<u8>,
    /// The conventions the file was read with.
    pub spec: ImportSpec,
    /// What the model's header records.
    pub meta: ExportMeta,
}

/// The model `wdrq import` makes of safetensors `bytes` (named `a.file` in errors) under `a`'s
/// options; nothing is read or written.
pub fn import_bytes(bytes: &[u8], a: &ImportArgs) -> CliResult<Imported> {
    let at = |e: &dyn std::fmt::Display| format!("{}: {e}", a.file.display());
    let exported = match a.preset {
        Some(ImportPresetArg::Authors) => None,
        _ => exported_header(bytes).map_err(|e| at(&e))?,
    };
    if a.preset == Some(ImportPresetArg::Wdrq) && exported.is_none() {
        return Err(at(
            &"--preset wdrq needs a file written by `wdrq export --format \
             safetensors` (its metadata has no wdrq header)",
        ));
    }
    let (mut spec, preset_reward) = match (a.preset, &exported) {
        (Some(ImportPresetArg::Authors), _) => {
            let dueling = a.dueling.is_some() || names_tensor(bytes, "value.weight");
            (ImportSpec::authors(dueling), Some(RewardParams::authors()))
        }
        (_, Some(_)) => (ImportSpec::wdrq(), None),
        (_, None) => {
            if a.output_order.is_none() && a.output_angles.is_none() || a.input.is_none() {
                return Err(at(&"the file does not say its conventions: pass --preset \
                     authors, or --output-order/--output-angles and --input"));
            }
            (ImportSpec::wdrq(), None)
        }
    };
    if let Some(l) = &a.layers {
        let [l1, l2, l3] = l.as_slice() else {
            return Err(format!("--layers needs three names, got {l:?}"));
        };
        spec.layers = [l1.clone(), l2.clone(), l3.clone()];
    }
    if let Some(d) = &a.dueling {
        let [value, adv] = d.as_slice() else {
            return Err(format!("--dueling needs two names (value,adv), got {d:?}"));
        };
        spec.dueling = Some([value.clone(), adv.clone()]);
        if spec.output_order.len() == policy_core::actions::ACTION_COUNT
            && a.output_order.is_none()
            && a.output_angles.is_none()
        {
            spec.output_order
                .truncate(policy_core::actions::MOVE_ACTIONS);
        }
    }
    if let Some(o) = &a.output_order {
        spec.output_order = parse_output_order(o, false).map_err(|e| e.to_string())?;
    }
    if let Some(o) = &a.output_angles {
        spec.output_order = parse_output_order(o, true).map_err(|e| e.to_string())?;
    }
    if let Some(i) = a.input {
        spec.raw_inputs = i == ImportInputArg::Raw;
    }
    let (meta, norm) = match &exported {
        Some(h) if a.reward.is_none() && a.algo.is_none() => header_meta(h).map_err(|e| at(&e))?,
        _ => {
            let (generator, dynamics) = scene_generator(&a.scenes)?;
            let reward = a
                .reward
                .map(RewardArg::params)
                .or(preset_reward)
                .unwrap_or_default();
            let algorithm = match a.algo {
                Some(Algo::Dqn) => Algorithm::Dqn,
                Some(Algo::DrDqn) => Algorithm::DrDqn,
                None if spec.dueling.is_some() => Algorithm::Dqn,
                None => Algorithm::DrDqn,
            };
            if !(a.epsilon.is_finite() && a.epsilon >= 0.0) {
                return Err(format!("--epsilon {} must be finite and >= 0", a.epsilon));
            }
            if !(a.gamma.is_finite() && (0.0..1.0).contains(&a.gamma)) {
                return Err(format!("--gamma {} must be in [0, 1)", a.gamma));
            }
            let meta = ExportMeta {
                scene: generator.header_scene(),
                dynamics: dynamics.unwrap_or_default(),
                ..import_meta(&a.file, algorithm, a.epsilon, a.gamma, reward)
            };
            let norm = InputNorm::<8>::for_bounds(&Bounds::default()).map_err(|e| e.to_string())?;
            (meta, norm)
        }
    };
    let model = import_model(bytes, &spec, &norm, &meta).map_err(|e| at(&e))?;
    Ok(Imported { model, spec, meta })
}

/// What an imported file's header records: untrained (seed 0, 0 steps), labelled
/// `import <file stem>` cut to the header's 32 bytes, on the paper's scene and dynamics.
fn import_meta(
    file: &Path,
    algorithm: Algorithm,
    epsilon: f32,
    gamma: f32,
    reward: RewardParams,
) -> ExportMeta {
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut label = format!("import {stem}");
    while label.len() > 32 {
        label.pop();
    }
    ExportMeta {
        algorithm,
        epsilon,
        gamma,
        seed: 0,
        steps: 0,
        label,
        scene: Scene::<2>::paper_default().to_spec(),
        reward,
        dynamics: Default::default(),
    }
}

/// What `wdrq import --preset authors --epsilon E` records for one of the authors' files.
pub fn authors_meta(file: &Path, dueling: bool, epsilon: f32) -> ExportMeta {
    let algorithm = if dueling {
        Algorithm::Dqn
    } else {
        Algorithm::DrDqn
    };
    import_meta(file, algorithm, epsilon, 0.9, RewardParams::authors())
}

/// Whether the file holds a tensor named `name` (an unreadable file answers no; the import
/// itself reports why).
fn names_tensor(bytes: &[u8], name: &str) -> bool {
    safetensors::SafeTensors::deserialize(bytes)
        .map(|t| t.names().contains(&name))
        .unwrap_or(false)
}

/// The export metadata and normalisation an exported file's header describes.
fn header_meta(h: &ModelHeader) -> Result<(ExportMeta, InputNorm<8>), String> {
    let norm = InputNorm::<8>::from_slices(&h.norm_offset, &h.norm_scale)
        .map_err(|e| format!("wdrq header normalisation: {e}"))?;
    let meta = ExportMeta {
        algorithm: h.training.algorithm,
        epsilon: h.training.epsilon,
        gamma: h.training.gamma,
        seed: h.training.seed,
        steps: h.training.steps,
        label: h.training.label.to_string(),
        scene: h.scene.clone(),
        reward: h.reward,
        dynamics: h.dynamics,
    };
    Ok((meta, norm))
}
