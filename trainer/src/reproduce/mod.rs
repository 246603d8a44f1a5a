//! The paper's study as one command: presets, the results file, and the Markdown made from it.
//!
//! `wdrq reproduce` trains the models a [`PresetSpec`] lists, evaluates them on the same
//! episodes, runs the value-iteration oracle and writes [`Results`] as `results.json`
//! ([`study`]), as one process or as the independent jobs of a [`Plan`] ([`jobs`]); the
//! authors' published networks join as extra rows ([`authors`]), the oracle and figures come
//! from [`extras`]; [`render`] turns that file, and only that file, into `tables.md` and
//! `docs/RESULTS.md`.

pub mod authors;
pub mod extras;
pub mod intervals;
pub mod jobs;
pub mod plan;
pub mod preset;
pub mod provenance;
pub mod render;
pub mod results;
pub mod stats;
pub mod study;

pub use plan::{Job, JobKind, Plan};
pub use preset::{EvalNoise, ModelSpec, Preset, PresetSpec};
pub use results::{EvalRow, FlatCostRow, Machine, ModelResult, OracleResults, OracleRow, Results};
