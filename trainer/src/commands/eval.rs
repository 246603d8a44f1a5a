//! `wdrq eval`: the paper's Table I and II figures for one model and one noise.

use policy_core::model::{ModelView, Quantization};

use crate::calibration::quantize_model;
use crate::cli::EvalArgs;
use crate::env::eval::EvalOutput;
use crate::env::{evaluate, EvalReport};
use crate::model_file::{read_model, with_policy};
use crate::pool::in_pool;
use crate::settings::{eval_noise, scene_generator};
use crate::CliResult;

/// Prints a report the way the paper's tables read.
pub fn print_report(r: &EvalReport) {
    println!(
        "  {} episodes: reached {:.2}%  collided {:.2}%  wandered {:.2}%  reward {:.3} +- {:.3}",
        r.episodes,
        100.0 * r.reached,
        100.0 * r.collided,
        100.0 * r.wandered,
        r.reward_mean,
        r.reward_std
    );
}

/// Runs `wdrq eval`.
pub fn run(a: &EvalArgs) -> CliResult<()> {
    let file = read_model(&a.model)?;
    let view = ModelView::from_bytes(&file).map_err(|e| e.to_string())?;
    let header = view.header().clone();
    let (generator, scene_dynamics) = scene_generator(&a.scenes)?;
    let dynamics = scene_dynamics.unwrap_or(header.dynamics);
    let noise = eval_noise(&a.noise)?;
    let file_quant = header.quant;
    let wanted = a.quant.unwrap_or(file_quant);
    let matches_file = wanted == file_quant;
    let bytes = if matches_file {
        file.clone()
    } else if file_quant == Quantization::F32 {
        let (model, _, _) = quantize_model(
            &view,
            wanted,
            a.channel_scales.into(),
            &generator,
            a.calibration_states,
            a.seed,
        )
        .map_err(|e| e.to_string())?;
        model.encode().map_err(|e| e.to_string())?
    } else {
        return Err(format!(
            "{}: holds {} weights; only a float model can be evaluated as {:?}",
            a.model.display(),
            file_quant.name(),
            wanted
        ));
    };
    let report = with_policy(&bytes, |policy| {
        in_pool(a.threads, || {
            evaluate(
                policy,
                a.episodes,
                &generator,
                &noise,
                &header.reward,
                &dynamics,
                a.seed,
            )
        })
    })??
    .map_err(|e| e.to_string())?;
    let quant = wanted.name();
    if a.json {
        let out = EvalOutput {
            model: a.model.display().to_string(),
            quant,
            quantized_on_the_fly: !matches_file,
            report,
        };
        println!(
            "{}",
            serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?
        );
    } else {
        println!("{} ({quant}):", a.model.display());
        print_report(&report);
    }
    Ok(())
}
