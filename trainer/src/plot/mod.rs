//! Figures: the policy figure (the paper's Figure 1: greedy actions, greedy value, noisy
//! rollouts) and training curves, each written as a PNG and an SVG beside it.
//!
//! Text is rendered with plotters' ab_glyph path and the DejaVu Sans font compiled into the
//! binary, so figures need no system fonts or font libraries.

mod canvas;
mod curves;
mod curves_csv;
mod error;
mod font;
pub mod geometry;
mod policy;
pub mod policy_data;
mod style;

pub use canvas::{svg_path, FigureFiles, ImageSize, MAX_SIDE, MIN_SIDE};
pub use curves::{training_curves, validation_curves, NamedLog, NamedValidations};
pub use curves_csv::{read_curves_dir, read_validation_dir};
pub use error::PlotError;
pub use policy::{policy_figure, PlotModel, PolicyFigureOptions};
pub use policy_data::{QFunction, Rollout, RolloutSpec, ValueGrid};
