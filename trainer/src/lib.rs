//! wdrq trainer library: networks, optimiser, replay memory and Lipschitz estimators for
//! Lipschitz-approximated Wasserstein distributionally robust DQN (and the DQN baseline).

#![deny(missing_docs)]

pub mod bench;
pub mod c_array;
pub mod calibration;
pub mod cli;
pub mod commands;
pub mod env;
pub mod export;
pub mod files;
pub mod fitted;
pub mod fuzz_harness;
pub mod import;
pub mod interchange;
pub mod lipschitz;
pub mod model_export;
pub mod model_file;
pub mod nn;
pub mod noise;
pub mod oracle;
pub mod plot;
pub mod pool;
pub mod progress;
pub mod qat;
pub mod replay;
pub mod reproduce;
pub mod rng;
pub mod scene_file;
pub mod settings;
pub mod train;
pub mod training;

/// A failure as the message a user reads: the CLI prints it as `error: ...` and exits with 1,
/// the Python package raises it.
pub type CliResult<T> = Result<T, String>;
