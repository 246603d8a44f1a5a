//! `cargo xtask python`: the Python package installed the way a user installs it
//! (`pip install ./python` into a fresh virtual environment) and its pytest suite run there.
//!
//! The venv is thrown away and rebuilt on every run, so nothing a previous run installed can
//! hide a missing dependency. The native module is built with Cargo's `dev` profile, which
//! reuses what the `test` step compiled (a release build of the trainer takes minutes more);
//! `--release` builds it as `pip install` does by default. Stable-Baselines3 (and with it
//! torch) is installed for its smoke test unless `--no-sb3` is given; without it that test
//! skips with a message. `--bench` runs `python/bench/bench.py` on a release build instead,
//! with onnxruntime (and torch) as the peers.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::steps::{debug_wdrq, run_command, DebugCli, StepResult};

/// Where the throwaway virtual environment goes, under the workspace root.
pub const VENV: &str = "target/python-venv";

/// What to install and how to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    /// Install stable-baselines3 for the SB3 smoke test.
    pub sb3: bool,
    /// Build the native module in release (as a user's `pip install` does).
    pub release: bool,
    /// Run `python/bench/bench.py` against its peers (onnxruntime, and torch with `sb3`)
    /// instead of the tests; implies `release`.
    pub bench: bool,
    /// Which debug `wdrq` the tests run.
    pub cli: DebugCli,
}

impl Options {
    /// What `cargo xtask ci` runs: the SB3 smoke test, a dev build.
    pub const CI: Self = Self {
        sb3: true,
        release: false,
        bench: false,
        cli: DebugCli::AfterTests,
    };
}

/// Builds the venv, installs the package and its test dependencies, and runs pytest.
///
/// The peers' download (stable-baselines3 brings torch, about 2 minutes) runs while the
/// package's wheel is built, so the two overlap; the wheel is installed once both are done.
pub fn check(root: &Path, options: Options) -> StepResult {
    let python = fresh_venv(root)?;
    let pip = |args: &[&str]| {
        let mut cmd = Command::new(&python);
        cmd.args(["-m", "pip", "--disable-pip-version-check"])
            .args(args)
            .current_dir(root)
            // The dev build shares the `test` step's artifacts, which were built this way.
            .env("CARGO_INCREMENTAL", "0");
        if !(options.release || options.bench) {
            cmd.env("MATURIN_PEP517_ARGS", "--profile dev");
        }
        cmd
    };
    let mut peers: Vec<&str> = vec!["install", "--quiet", "numpy", "gymnasium", "pytest"];
    if options.sb3 {
        peers.push("stable-baselines3");
    }
    if options.bench {
        peers.extend(["onnx", "onnxruntime"]);
    }
    println!("$ (in the background) pip {}", peers.join(" "));
    let mut download = pip(&peers)
        .spawn()
        .map_err(|e| format!("could not start pip: {e}"))?;
    let wheels = root.join("target/python-wheel");
    if wheels.exists() {
        std::fs::remove_dir_all(&wheels).map_err(|e| format!("{}: {e}", wheels.display()))?;
    }
    let built = run_command(
        pip(&["wheel", "--quiet", "--no-deps", "--wheel-dir"])
            .arg(&wheels)
            .arg("./python"),
    );
    let downloaded = download
        .wait()
        .map_err(|e| format!("pip: {e}"))
        .and_then(|s| {
            s.success()
                .then_some(())
                .ok_or_else(|| format!("pip {} exited with {s}", peers.join(" ")))
        });
    built?;
    downloaded?;
    let wheel = std::fs::read_dir(&wheels)
        .map_err(|e| format!("{}: {e}", wheels.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "whl"))
        .ok_or_else(|| format!("no wheel in {}", wheels.display()))?;
    // The wheel's own dependencies (numpy, gymnasium) are installed by now: this checks them.
    run_command(pip(&["install", "--quiet"]).arg(&wheel))?;
    if options.bench {
        let mut bench = Command::new(&python);
        bench
            .args(["python/bench/bench.py", "--json"])
            .current_dir(root);
        return run_command(&mut bench);
    }
    let cli = debug_wdrq(root, options.cli)?;
    // From the workspace root, so `import wdrq` finds the installed package, not python/wdrq.
    let mut pytest = Command::new(&python);
    pytest
        .args(["-m", "pytest", "-q", "-rs", "python/tests"])
        .current_dir(root)
        .env("WDRQ_CLI", &cli);
    run_command(&mut pytest)
}

/// Deletes and recreates [`VENV`]; returns its interpreter.
fn fresh_venv(root: &Path) -> Result<PathBuf, String> {
    let venv = root.join(VENV);
    if venv.exists() {
        std::fs::remove_dir_all(&venv).map_err(|e| format!("{}: {e}", venv.display()))?;
    }
    let python = crate::tools::find_on_path("python3")
        .ok_or("python3 is not on PATH (the Python package's tests need CPython 3.9 or newer)")?;
    run_command(Command::new(python).args(["-m", "venv"]).arg(&venv))?;
    Ok(venv.join("bin/python"))
}
