//! The `deploy` CI step: the cluster files in `deploy/` are checked as far as this machine
//! can check them without a cluster.
//!
//! Every shell script parses (`sh -n`), and the Kubernetes manifests, rendered with sample
//! values for their `${...}` placeholders, pass `kubernetes-validate --strict` against the
//! Kubernetes 1.31 schemas (installed from PyPI into `target/deploy-venv`). Neither submits
//! anything: the Slurm scripts were run end to end once on a single-node Slurm
//! (`docs/CLUSTER.md`), the manifests never ran on a cluster.

use std::path::Path;
use std::process::Command;

use crate::steps::{run_command, StepResult};

/// The virtual environment holding the validator.
const VENV: &str = "target/deploy-venv";

/// Kubernetes version the manifests are validated against.
const KUBERNETES: &str = "1.31.0";

/// Sample values for the manifests' placeholders (the paper preset, 5 seeds).
const SAMPLE: [(&str, &str); 8] = [
    ("WDRQ_IMAGE", "registry.example/wdrq:test"),
    ("PRESET", "paper"),
    ("SEEDS", "5"),
    ("STAGE", "train"),
    ("COMPLETIONS", "35"),
    ("PARALLELISM", "64"),
    ("CPUS", "32"),
    ("MAX_CPUS", "32"),
];

/// Runs the checks.
pub fn check(root: &Path) -> StepResult {
    let deploy = root.join("deploy");
    for dir in ["slurm", "k8s"] {
        for entry in std::fs::read_dir(deploy.join(dir)).map_err(|e| format!("{dir}: {e}"))? {
            let path = entry.map_err(|e| e.to_string())?.path();
            let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
            if ext == "sh" || ext == "sbatch" {
                run_command(Command::new("sh").arg("-n").arg(&path))?;
            }
        }
    }
    let venv = root.join(VENV);
    let python = venv.join("bin/python");
    if !python.is_file() {
        run_command(Command::new("python3").args(["-m", "venv"]).arg(&venv))?;
    }
    run_command(Command::new(&python).args([
        "-m",
        "pip",
        "install",
        "--quiet",
        "--disable-pip-version-check",
        "kubernetes-validate",
    ]))?;
    let rendered = root.join("target/deploy-rendered");
    std::fs::create_dir_all(&rendered).map_err(|e| format!("{}: {e}", rendered.display()))?;
    let mut files = Vec::new();
    for name in ["pvc.yaml", "plan.yaml", "stage.yaml"] {
        let text = std::fs::read_to_string(deploy.join("k8s").join(name))
            .map_err(|e| format!("deploy/k8s/{name}: {e}"))?;
        let filled = render(&text);
        if let Some(at) = filled.find("${") {
            let rest: String = filled[at..].chars().take(24).collect();
            return Err(format!("deploy/k8s/{name}: no sample value for {rest}..."));
        }
        let out = rendered.join(name);
        std::fs::write(&out, filled).map_err(|e| format!("{}: {e}", out.display()))?;
        files.push(out);
    }
    run_command(
        Command::new(venv.join("bin/kubernetes-validate"))
            .args(["--strict", "-k", KUBERNETES])
            .args(&files),
    )
}

/// `cargo xtask slurm`: starts a single-node Slurm (`deploy/slurm/single-node.sh`, needs
/// root and Debian's packages), submits the `tiny` study with `deploy/slurm/submit.sh` and
/// waits for its `results.json`, printing how long it took.
pub fn slurm(root: &Path) -> StepResult {
    run_command(
        Command::new("sh")
            .arg(root.join("deploy/slurm/single-node.sh"))
            .arg("start"),
    )?;
    let wdrq = crate::steps::debug_wdrq(root, crate::steps::DebugCli::Own)?;
    let dir = root.join("target/slurm-study");
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let started = std::time::Instant::now();
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    run_command(
        Command::new("sh")
            .arg(root.join("deploy/slurm/submit.sh"))
            .arg(&dir)
            .args(["--preset", "tiny"])
            .env("WDRQ", &wdrq)
            .env("MAX_CPUS", cpus.to_string()),
    )?;
    let results = dir.join("results.json");
    while !results.exists() {
        if started.elapsed() > std::time::Duration::from_secs(30 * 60) {
            return Err(format!(
                "no {} after 30 minutes; see {}/slurm-logs and squeue",
                results.display(),
                dir.display()
            ));
        }
        std::thread::sleep(std::time::Duration::from_secs(2));
    }
    println!(
        "slurm: the tiny study finished in {:.0} s ({})",
        started.elapsed().as_secs_f64(),
        results.display()
    );
    Ok(())
}

/// `text` with every `${NAME}` of [`SAMPLE`] replaced.
fn render(text: &str) -> String {
    SAMPLE.iter().fold(text.to_string(), |t, (k, v)| {
        t.replace(&format!("${{{k}}}"), v)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn render_fills_every_known_placeholder() {
        assert_eq!(
            render("a ${STAGE} b ${CPUS} ${UNKNOWN}"),
            "a train b 32 ${UNKNOWN}"
        );
    }
}
