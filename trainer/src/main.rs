//! `wdrq`: train, evaluate, export and inspect DQN and DRDQN path-planning policies.

use clap::Parser;
use trainer::cli::Cli;

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match trainer::commands::run(&cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
