//! `cargo xtask`: wdrq's CI pipeline and developer tasks.
//!
//! * `cargo xtask ci [--skip STEP]... [--list]` runs the CI steps (see [`ci::steps`]).
//! * `cargo xtask firmware [--model F]` builds `firmware/` and checks its QEMU output (for
//!   the fixtures, or for images built around the float model `F`).
//! * `cargo xtask bench [ARGS]...` runs `cargo bench -p policy-core [ARGS]...`;
//!   `cargo xtask bench --peer [--python PY | --install]` runs `wdrq bench` beside its PyTorch
//!   and Stable-Baselines3 peers and prints the ratios.
//! * `cargo xtask slurm` runs the tiny study through `deploy/slurm/submit.sh` on a single-node
//!   Slurm it starts here.
//! * `cargo xtask python [--no-sb3] [--release | --bench]` installs the Python package into a
//!   fresh venv and runs its pytest suite (or its benchmarks against onnxruntime and torch).
//!
//! Each command first installs the tools it needs and lacks ([`tools::needs`]; `ci` in its
//! `ensure-tools` step), or says in one line what to run.

mod ci;
mod deploy;
mod firmware;
mod peers;
mod python;
mod steps;
mod tools;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use steps::Context;

/// wdrq developer tasks.
#[derive(Parser)]
#[command(name = "cargo xtask", bin_name = "cargo xtask")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the CI pipeline (what `.ci/run` does), failing fast.
    Ci {
        /// Skip a step by name (repeatable); see --list.
        #[arg(long, value_name = "STEP")]
        skip: Vec<String>,
        /// Print the steps in run order and exit.
        #[arg(long)]
        list: bool,
    },
    /// Build firmware/ and check each image's QEMU output against its expected file.
    Firmware {
        /// Check the images built around this float model instead of the fixtures: it is
        /// exported to every integer format and each image's output is diffed against what
        /// the host computes for it.
        #[arg(long, value_name = "F32_MODEL")]
        model: Option<PathBuf>,
    },
    /// Install the Python package into a fresh venv (target/python-venv) and run its tests.
    Python {
        /// Leave out stable-baselines3 (and torch); its smoke test then skips.
        #[arg(long)]
        no_sb3: bool,
        /// Build the native module in release, as a user's `pip install ./python` does.
        #[arg(long)]
        release: bool,
        /// Run the benchmarks against onnxruntime and torch (release build) instead of tests.
        #[arg(long)]
        bench: bool,
    },
    /// Start a single-node Slurm here (root, Debian) and run the tiny study through
    /// deploy/slurm/submit.sh.
    Slurm,
    /// Run policy-core's benchmarks (`cargo bench -p policy-core`), passing extra args through;
    /// with --peer, `wdrq bench` beside its PyTorch and Stable-Baselines3 peers instead.
    Bench {
        /// Run `wdrq bench` and the Python peers in one run and print the ratios.
        #[arg(long)]
        peer: bool,
        /// Python with torch, stable-baselines3 and gymnasium (default: target/peer-venv).
        #[arg(long, requires = "peer")]
        python: Option<PathBuf>,
        /// Create target/peer-venv and install the peers' packages from PyPI first.
        #[arg(long, requires = "peer")]
        install: bool,
        /// Extra arguments for `cargo bench`, e.g. `-- --save-baseline main`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("\nerror: {msg}");
            ExitCode::FAILURE
        }
    }
}

/// What `command` needs installed, for [`tools::needs`]; `ci` ensures its tools in its own
/// `ensure-tools` step (which `--skip` can leave out), so it is `None` here.
fn task_of(command: &Cmd) -> Option<tools::Task> {
    use tools::Task;
    match command {
        Cmd::Ci { .. } => None,
        Cmd::Firmware { .. } => Some(Task::Firmware),
        Cmd::Python { .. } => Some(Task::Python),
        Cmd::Slurm => Some(Task::Slurm),
        Cmd::Bench { peer: false, .. } => Some(Task::Bench),
        Cmd::Bench { install: true, .. } => Some(Task::BenchPeerInstall),
        Cmd::Bench { .. } => Some(Task::BenchPeer),
    }
}

fn run(command: Cmd) -> Result<(), String> {
    let ctx = Context {
        root: workspace_root(),
    };
    if let Some(task) = task_of(&command) {
        tools::ensure_for(task, &tools::Host::current())?;
    }
    match command {
        Cmd::Ci { skip, list } => {
            let steps = ci::steps();
            steps::validate_skips(&steps, &skip)?;
            if list {
                steps::list(&steps);
                Ok(())
            } else {
                steps::run_all(&ctx, &steps, &skip)
            }
        }
        Cmd::Firmware { model } => match firmware::crate_dir(&ctx.root) {
            Some(dir) => match model {
                Some(model) => firmware::check_model(&ctx.root, &dir, &model),
                None => firmware::check(&dir, steps::DebugCli::Own),
            },
            None => Err(format!(
                "no firmware crate: {} does not exist",
                ctx.root.join("firmware/Cargo.toml").display()
            )),
        },
        Cmd::Slurm => deploy::slurm(&ctx.root),
        Cmd::Python {
            no_sb3,
            release,
            bench,
        } => python::check(
            &ctx.root,
            python::Options {
                sb3: !no_sb3,
                release,
                bench,
                cli: steps::DebugCli::Own,
            },
        ),
        Cmd::Bench {
            peer: true,
            python,
            install,
            ..
        } => peers::run(&ctx.root, python, install),
        Cmd::Bench { args, .. } => {
            let mut full = vec!["bench".to_owned(), "-p".into(), "policy-core".into()];
            full.extend(args);
            steps::cargo(&ctx.root, &full)
        }
    }
}

/// The workspace root: the parent of this crate's manifest directory.
fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tools::Task;

    fn task(args: &[&str]) -> Option<Task> {
        let cli = Cli::try_parse_from([&["cargo xtask"], args].concat())
            .unwrap_or_else(|e| panic!("{}: {e}", args.join(" ")));
        task_of(&cli.command)
    }

    #[test]
    fn every_command_names_its_tools() {
        assert_eq!(task(&["ci"]), None);
        assert_eq!(task(&["firmware"]), Some(Task::Firmware));
        assert_eq!(
            task(&["firmware", "--model", "m.wdrq"]),
            Some(Task::Firmware)
        );
        assert_eq!(task(&["python", "--bench"]), Some(Task::Python));
        assert_eq!(task(&["slurm"]), Some(Task::Slurm));
        assert_eq!(
            task(&["bench", "--", "--save-baseline", "x"]),
            Some(Task::Bench)
        );
        assert_eq!(task(&["bench", "--peer"]), Some(Task::BenchPeer));
        assert_eq!(
            task(&["bench", "--peer", "--install"]),
            Some(Task::BenchPeerInstall)
        );
    }
}
