//! The `wdrq` subcommands: each reads its flags, calls the library module that does the work
//! (`training`, `reproduce`, `bench`, `calibration`, `interchange`, ...) and prints the result.

pub mod bench;
pub mod eval;
pub mod import;
pub mod model_tools;
pub mod oracle;
pub mod plot;
pub mod q_values;
pub mod train;

use crate::cli::{Cli, Command};

/// Runs the parsed command line.
pub fn run(cli: &Cli) -> Result<(), String> {
    match &cli.command {
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Export(a) => model_tools::export(a),
        Command::Inspect(a) => model_tools::inspect(a),
        Command::Import(a) => import::run(a),
        Command::QValues(a) => q_values::run(a),
        Command::Lipschitz(a) => model_tools::lipschitz(a),
        Command::Bench(a) => bench::run(a),
        Command::Reproduce(a) => crate::reproduce::jobs::run(a),
        Command::Report(a) => crate::reproduce::study::report(a),
        Command::Oracle(a) => oracle::run(a),
        Command::Plot(a) => plot::run(a),
        Command::PlotCurves(a) => plot::run_curves(a),
    }
}
