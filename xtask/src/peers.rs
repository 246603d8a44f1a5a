//! `cargo xtask bench --peer`: `wdrq bench` beside its PyTorch and Stable-Baselines3 peers, in
//! one run on one machine, and the ratios the GEMM issue's targets are stated in.
//!
//! The peers are `bench/peers/torch_peers.py` (single-thread sgemm on the trainer's shapes, the
//! DR target on two threads) and `bench/peers/sb3_dqn.py` (SB3 DQN with the same network and
//! batch). They run under `--python PY`, or the throwaway virtual environment
//! `target/peer-venv` that `--install` creates from PyPI (torch, stable-baselines3, gymnasium,
//! numpy); without either the peers are skipped with a note and only our figures print.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

use crate::steps::{self, StepResult};

/// Where `--install` puts the peers' virtual environment, under the workspace root.
const VENV: &str = "target/peer-venv";

/// Runs our bench, then the peers if a Python with them is at hand, and prints the ratios.
pub fn run(root: &Path, python: Option<PathBuf>, install: bool) -> StepResult {
    let python = match (python, install) {
        (Some(p), _) => Some(p),
        (None, true) => Some(install_venv(root)?),
        (None, false) => {
            let venv = root.join(VENV).join("bin/python");
            venv.is_file().then_some(venv)
        }
    };
    let wdrq = steps::build_wdrq(root)?;
    let ours = json_of(Command::new(&wdrq).args(["bench", "--json"]))?;
    let Some(python) = python else {
        println!(
            "{}",
            serde_json::to_string_pretty(&ours).unwrap_or_default()
        );
        println!(
            "note: no peers run (give --python PY with torch and stable-baselines3, or --install \
             to create {VENV} from PyPI)"
        );
        return Ok(());
    };
    let peers = root.join("bench/peers");
    let torch = json_of(Command::new(&python).arg(peers.join("torch_peers.py")))?;
    let sb3 = json_of(Command::new(&python).arg(peers.join("sb3_dqn.py")))?;
    // The machine as `wdrq bench` described it: the peers ran on the same one.
    let machine = format!(
        "{}, {} cores",
        ours["machine"]["cpu_model"]
            .as_str()
            .unwrap_or("unknown CPU"),
        ours["machine"]["cores"]
    );
    println!("\nmachine: {machine}; torch {}", torch["torch"]);
    println!(
        "{:<44} {:>12} {:>12} {:>8}",
        "figure", "wdrq", "peer", "ratio"
    );
    let row = |what: &str, us: Option<f64>, peer: Option<f64>, target: &str| {
        let (Some(us), Some(peer)) = (us, peer) else {
            println!("{what:<44} (missing from a report)");
            return;
        };
        println!(
            "{what:<44} {us:>12.4e} {peer:>12.4e} {:>7.2}x  {target}",
            us / peer
        );
    };
    let torch_gemm = |shape: &str| torch["sgemm_gflops_1_thread"][shape].as_f64();
    row(
        "sgemm 1024^3, GFLOP/s, 1 thread",
        ours["gemm"]["peak_gflops"].as_f64(),
        torch_gemm("1024x1024x1024"),
        "",
    );
    for (label, mkn, shape) in [
        (
            "sgemm 32x150x150 (forward), GFLOP/s",
            [32, 150, 150],
            "32x150x150",
        ),
        (
            "sgemm 2048x150x150 (forward), GFLOP/s",
            [2048, 150, 150],
            "2048x150x150",
        ),
        (
            "sgemm 10000x150x150 (DR target), GFLOP/s",
            [10000, 150, 150],
            "10000x150x150",
        ),
        (
            "sgemm 32x150x9 (output layer), GFLOP/s",
            [32, 150, 9],
            "32x150x9",
        ),
    ] {
        row(
            label,
            our_gemm(&ours, mkn),
            torch_gemm(shape),
            "target >= 1x",
        );
    }
    row(
        "DQN env steps/s (SB3 peer), 1 thread",
        ours["dqn_steps_per_second"].as_f64(),
        sb3["sb3_dqn_env_steps_per_second"].as_f64(),
        "target >= 14x",
    );
    row(
        "DR target evals/s, N = 1e4 (PyTorch), 2 thr.",
        ours["dr_target_evals_per_second"].as_f64(),
        torch["dr_target_evals_per_second_2_threads"].as_f64(),
        "target >= 4x",
    );
    Ok(())
}

/// Our forward product of shape `mkn` (the first listed: forward products come first).
fn our_gemm(ours: &Value, mkn: [u64; 3]) -> Option<f64> {
    ours["gemm"]["shapes"].as_array()?.iter().find(|s| {
        let got: Vec<u64> = s["mkn"]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_u64).collect())
            .unwrap_or_default();
        got == mkn && s["what"].as_str().is_some_and(|w| w.contains("forward"))
    })?["gflops"]
        .as_f64()
}

/// Creates the virtual environment and installs the peers' packages into it.
fn install_venv(root: &Path) -> Result<PathBuf, String> {
    let venv = root.join(VENV);
    steps::run_command(Command::new("python3").args(["-m", "venv"]).arg(&venv))?;
    let python = venv.join("bin/python");
    steps::run_command(Command::new(&python).args([
        "-m",
        "pip",
        "install",
        "--quiet",
        "torch",
        "stable-baselines3",
        "gymnasium",
        "numpy",
    ]))?;
    Ok(python)
}

/// Runs `cmd` and parses the last line of its stdout as JSON (or the whole of it).
fn json_of(cmd: &mut Command) -> Result<Value, String> {
    let shown = format!("{cmd:?}");
    println!("$ {shown}");
    let out = cmd
        .output()
        .map_err(|e| format!("could not start {shown}: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "{shown} exited with {}: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(&text)
        .or_else(|_| serde_json::from_str(text.lines().last().unwrap_or("")))
        .map_err(|e| format!("{shown}: output is not JSON ({e})"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn our_figure_is_the_forward_product_of_the_shape() {
        let ours: Value = serde_json::from_str(
            r#"{"gemm": {"shapes": [
                {"what": "input gradient, 32 rows, 150 -> 150", "mkn": [32, 150, 150], "gflops": 1.0},
                {"what": "forward, 32 rows, 150 -> 150", "mkn": [32, 150, 150], "gflops": 2.0}
            ]}}"#,
        )
        .unwrap();
        assert_eq!(our_gemm(&ours, [32, 150, 150]), Some(2.0));
        assert_eq!(our_gemm(&ours, [32, 150, 9]), None);
    }

    #[test]
    fn a_report_is_the_json_a_command_prints() {
        let v = json_of(Command::new("echo").arg(r#"{"a": 1}"#)).unwrap();
        assert_eq!(v["a"], 1);
        let err = json_of(Command::new("echo").arg("not json")).unwrap_err();
        assert!(err.contains("output is not JSON"), "{err}");
        let err = json_of(&mut Command::new("false")).unwrap_err();
        assert!(err.contains("exited with"), "{err}");
    }
}
