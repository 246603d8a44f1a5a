//! `wdrq plot` and `wdrq plot-curves`: figures of models and of training runs.

use std::path::{Path, PathBuf};

use policy_core::model::ModelView;
use policy_core::scene::{Point, Scene};

use crate::cli::{PlotArgs, PlotCurvesArgs};
use crate::model_file::{load_network, read_model};
use crate::plot::{
    policy_figure, read_curves_dir, training_curves, FigureFiles, ImageSize, NamedLog, PlotModel,
    PolicyFigureOptions,
};
use crate::settings::eval_noise;
use crate::CliResult;

/// Default width per model column and figure height of `wdrq plot`.
const COLUMN_WIDTH: u32 = 520;
const FIGURE_HEIGHT: u32 = 1440;

/// Labels for `paths`: the given ones in order, then file stems.
fn labels(given: &[String], paths: &[PathBuf], what: &str) -> CliResult<Vec<String>> {
    if given.len() > paths.len() {
        return Err(format!(
            "{} --label values for {} {what} values",
            given.len(),
            paths.len()
        ));
    }
    Ok(paths
        .iter()
        .enumerate()
        .map(|(i, p)| {
            given.get(i).cloned().unwrap_or_else(|| {
                p.file_stem().map_or_else(
                    || p.display().to_string(),
                    |s| s.to_string_lossy().into_owned(),
                )
            })
        })
        .collect())
}

fn report(files: &FigureFiles) {
    println!("wrote {} and {}", files.png.display(), files.svg.display());
}

/// Runs `wdrq plot`.
pub fn run(a: &PlotArgs) -> CliResult<()> {
    let names = labels(&a.labels, &a.models, "--model")?;
    let files: Vec<Vec<u8>> = a
        .models
        .iter()
        .map(|p| read_model(p))
        .collect::<CliResult<_>>()?;
    let nets: Vec<policy_core::network::Network<'_>> = files
        .iter()
        .zip(&a.models)
        .map(|(bytes, p)| load_network(bytes).map_err(|e| format!("{}: {e}", p.display())))
        .collect::<CliResult<_>>()?;
    let (first_path, first_bytes) = a
        .models
        .first()
        .zip(files.first())
        .ok_or("wdrq plot needs at least one --model")?;
    let first = ModelView::from_bytes(first_bytes).map_err(|e| e.to_string())?;
    let header = first.header();
    let (scene, dynamics) = match &a.scene {
        Some(path) => crate::scene_file::load_scene2(path).map_err(|e| e.to_string())?,
        None => (
            Scene::<2>::try_from(&header.scene)
                .map_err(|e| format!("{}: training scene: {e}", first_path.display()))?,
            header.dynamics,
        ),
    };
    let qs: Vec<_> = nets
        .iter()
        .map(|n| move |s: &[f32; 8]| n.q_values(s))
        .collect();
    let models: Vec<PlotModel<'_>> = qs
        .iter()
        .zip(&names)
        .map(|(q, label)| PlotModel { label, q })
        .collect();
    let columns = u32::try_from(models.len()).unwrap_or(u32::MAX);
    let options = PolicyFigureOptions {
        size: a.size.unwrap_or(ImageSize::new(
            COLUMN_WIDTH
                .saturating_mul(columns)
                .min(crate::plot::MAX_SIDE),
            FIGURE_HEIGHT,
        )),
        start: Point::new(a.start.0, a.start.1),
        rollouts: a.rollouts,
        noise: eval_noise(&a.noise)?,
        dynamics,
        reward: header.reward,
        max_steps: a.max_steps,
        seed: a.seed,
        arrow_cells: a.arrows,
        heat_cells: a.heat_cells,
        title: a.title.clone(),
    };
    let written = policy_figure(&scene, &models, &options, &a.out).map_err(|e| e.to_string())?;
    report(&written);
    Ok(())
}

/// The `.curves` directory of a run given as the directory or as its model file.
fn curves_dir(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.to_path_buf()
    } else {
        path.with_extension("curves")
    }
}

/// Runs `wdrq plot-curves`.
pub fn run_curves(a: &PlotCurvesArgs) -> CliResult<()> {
    let names = labels(&a.labels, &a.runs, "--curves")?;
    // Fitted-recipe runs log validations instead of training episodes.
    let dirs: Vec<_> = a.runs.iter().map(|p| curves_dir(p)).collect();
    if dirs.iter().all(|d| d.join("validation.csv").exists()) {
        let records = dirs
            .iter()
            .map(|d| crate::plot::read_validation_dir(d).map_err(|e| e.to_string()))
            .collect::<CliResult<Vec<_>>>()?;
        let runs: Vec<_> = records
            .iter()
            .zip(&names)
            .map(|(records, label)| crate::plot::NamedValidations { label, records })
            .collect();
        let written =
            crate::plot::validation_curves(&runs, a.size, &a.out).map_err(|e| e.to_string())?;
        report(&written);
        return Ok(());
    }
    let logs = a
        .runs
        .iter()
        .map(|p| read_curves_dir(&curves_dir(p)).map_err(|e| e.to_string()))
        .collect::<CliResult<Vec<_>>>()?;
    let runs: Vec<NamedLog<'_>> = logs
        .iter()
        .zip(&names)
        .map(|(log, label)| NamedLog { label, log })
        .collect();
    let written = training_curves(&runs, a.size, &a.out).map_err(|e| e.to_string())?;
    report(&written);
    Ok(())
}
