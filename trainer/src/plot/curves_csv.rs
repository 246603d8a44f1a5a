//! Reads a run's training log back from the CSV files `wdrq train` writes next to the model
//! (`<out>.curves/`); the summary JSON holds only final figures, so the CSVs are the log.

use crate::fitted::ValidationRecord;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::train::log::{DrRecord, EpisodeWindow, LossRecord};
use crate::train::{LipschitzState, TrainLog};

use super::PlotError;

/// One parsed CSV: rows as column-name lookups, for errors that name the line.
struct Table {
    file: PathBuf,
    columns: HashMap<String, usize>,
    rows: Vec<(usize, Vec<String>)>,
}

impl Table {
    fn read(file: PathBuf) -> Result<Self, PlotError> {
        let text = crate::files::read_regular_to_string(&file).map_err(|source| PlotError::Io {
            file: file.clone(),
            source,
        })?;
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let header = lines.next().map(|(_, h)| h).ok_or_else(|| PlotError::Csv {
            file: file.clone(),
            line: 1,
            message: "empty file: expected a header line".into(),
        })?;
        let columns = header
            .split(',')
            .enumerate()
            .map(|(i, c)| (c.trim().to_string(), i))
            .collect();
        let rows = lines
            .map(|(i, l)| (i + 1, l.split(',').map(|c| c.trim().to_string()).collect()))
            .collect();
        Ok(Self {
            file,
            columns,
            rows,
        })
    }

    fn problem(&self, line: usize, message: String) -> PlotError {
        PlotError::Csv {
            file: self.file.clone(),
            line,
            message,
        }
    }

    fn cell<'r>(&self, line: usize, row: &'r [String], name: &str) -> Result<&'r str, PlotError> {
        let index = *self
            .columns
            .get(name)
            .ok_or_else(|| self.problem(1, format!("no column {name:?} in the header")))?;
        row.get(index)
            .map(String::as_str)
            .ok_or_else(|| self.problem(line, format!("missing value for column {name:?}")))
    }

    /// A float cell; `NaN` and `inf` are accepted because the trainer writes them.
    fn f64(&self, line: usize, row: &[String], name: &str) -> Result<f64, PlotError> {
        let v = self.cell(line, row, name)?;
        v.parse()
            .map_err(|e| self.problem(line, format!("{name} = {v:?}: {e}")))
    }

    fn u64(&self, line: usize, row: &[String], name: &str) -> Result<u64, PlotError> {
        let v = self.cell(line, row, name)?;
        v.parse()
            .map_err(|e| self.problem(line, format!("{name} = {v:?}: {e}")))
    }
}

/// Reads `episodes.csv` and `loss.csv` (required) and `lipschitz.csv` and `dr_target.csv`
/// (optional: runs that never synced may lack them) from a `.curves` directory.
pub fn read_curves_dir(dir: &Path) -> Result<TrainLog, PlotError> {
    let mut log = TrainLog::default();
    let episodes = Table::read(dir.join("episodes.csv"))?;
    for (line, row) in &episodes.rows {
        log.episodes.push(EpisodeWindow {
            step: episodes.u64(*line, row, "step")?,
            episodes: episodes.u64(*line, row, "episodes")?,
            mean_return: episodes.f64(*line, row, "mean_return")?,
            goal_rate: episodes.f64(*line, row, "goal_rate")?,
        });
    }
    let losses = Table::read(dir.join("loss.csv"))?;
    for (line, row) in &losses.rows {
        log.losses.push(LossRecord {
            step: losses.u64(*line, row, "step")?,
            loss: losses.f64(*line, row, "loss")?,
            epsilon: losses.f64(*line, row, "epsilon")? as f32,
        });
    }
    if let Some(syncs) = optional(dir.join("lipschitz.csv"))? {
        let k_columns: Vec<String> = (0..)
            .map(|a| format!("k_{a}"))
            .take_while(|c| syncs.columns.contains_key(c))
            .collect();
        for (line, row) in &syncs.rows {
            let l = *line;
            log.syncs.push(LipschitzState {
                step: syncs.u64(l, row, "step")?,
                method: syncs.cell(l, row, "method")?.to_string(),
                l_r: syncs.f64(l, row, "l_r")?,
                k: k_columns
                    .iter()
                    .map(|c| syncs.f64(l, row, c))
                    .collect::<Result<_, _>>()?,
                k_max: syncs.f64(l, row, "k_max")?,
                l_h: syncs.f64(l, row, "l_h")?,
                epsilon: syncs.f64(l, row, "epsilon")?,
                transport: syncs.f64(l, row, "transport")?,
                penalty: syncs.f64(l, row, "penalty")?,
            });
        }
    }
    if let Some(dr) = optional(dir.join("dr_target.csv"))? {
        // Files written before the dual target have no gap or multiplier columns.
        let newer = |line: usize, row: &_, name: &str| {
            if dr.columns.contains_key(name) {
                dr.f64(line, row, name)
            } else {
                Ok(0.0)
            }
        };
        for (line, row) in &dr.rows {
            log.dr.push(DrRecord {
                step: dr.u64(*line, row, "step")?,
                nominal_mean: dr.f64(*line, row, "nominal_mean")?,
                terminal_fraction: dr.f64(*line, row, "terminal_fraction")?,
                robust_gap: newer(*line, row, "robust_gap")?,
                robust_gap_max: newer(*line, row, "robust_gap_max")?,
                mean_lambda: newer(*line, row, "mean_lambda")?,
            });
        }
    }
    Ok(log)
}

fn optional(file: PathBuf) -> Result<Option<Table>, PlotError> {
    if file.exists() {
        Table::read(file).map(Some)
    } else {
        Ok(None)
    }
}

/// Reads `validation.csv` of a fitted-recipe run (`wdrq train --recipe fitted`).
pub fn read_validation_dir(dir: &Path) -> Result<Vec<ValidationRecord>, PlotError> {
    let table = Table::read(dir.join("validation.csv"))?;
    let mut out = Vec::with_capacity(table.rows.len());
    for (line, row) in &table.rows {
        let l = *line;
        out.push(ValidationRecord {
            step: table.u64(l, row, "step")?,
            seconds: table.f64(l, row, "seconds")?,
            net: table.cell(l, row, "net")?.to_string(),
            reached: table.f64(l, row, "reached")?,
            collided: table.f64(l, row, "collided")?,
            wandered: table.f64(l, row, "wandered")?,
            score: table.f64(l, row, "score")?,
        });
    }
    Ok(out)
}
