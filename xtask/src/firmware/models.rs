//! `cargo xtask firmware --model F`: the firmware images built around any float model, checked
//! against the host like the fixtures.
//!
//! The checked-in runs embed the placeholder fixtures. A user who imported or trained a network
//! wants the same proof for it: this exports `F` to every integer format with `wdrq export`,
//! has the golden test (`tests/tests/fixed_vs_float_golden.rs`, `WDRQ_GOLDEN_OUT`) compute what
//! each image must print for the checked-in golden states, builds the firmware with the
//! `WDRQ_MODEL_*` variables naming the exports, and diffs every QEMU run of
//! `firmware/qemu-runs.txt` against those outputs. The size snapshot and the corrupted-model
//! build check belong to the fixtures and are skipped.

use std::fs;
use std::path::Path;
use std::process::Command;

use super::{build_targets, check_run, load_runs, Run};
use crate::steps::{self, StepResult};

/// The firmware's model variables and the `wdrq export --quant` that fills each.
const EXPORTS: [(&str, &str); 5] = [
    ("WDRQ_MODEL_F32", "f32"),
    ("WDRQ_MODEL_I8", "i8"),
    ("WDRQ_MODEL_I8A16", "i8a16"),
    ("WDRQ_MODEL_I16", "i16"),
    ("WDRQ_MODEL_I8A16O16", "i8a16o16"),
];

/// Exports `model`, generates the expected outputs, builds and runs every image.
pub fn check_model(root: &Path, firmware: &Path, model: &Path) -> StepResult {
    let model = fs::canonicalize(model).map_err(|e| format!("--model {}: {e}", model.display()))?;
    let runs = load_runs(firmware)?;
    if runs.is_empty() {
        return Err(format!("no runs in firmware/{}", super::RUNS_FILE));
    }
    let work = root.join("target/xtask-firmware-model");
    let golden = work.join("golden");
    fs::create_dir_all(&golden).map_err(|e| format!("{}: {e}", golden.display()))?;
    let exe = steps::build_wdrq(root)?;
    let mut vars = Vec::new();
    for (var, quant) in EXPORTS {
        let out = work.join(format!("model-{quant}.wdrq"));
        steps::run_command(
            Command::new(&exe)
                .args(["export", "--quant", quant, "--model"])
                .arg(&model)
                .arg("--out")
                .arg(&out),
        )?;
        vars.push((var, out));
    }
    let mut golden_test = Command::new("cargo");
    golden_test
        .args([
            "test",
            "-q",
            "-p",
            "tests",
            "--test",
            "fixed_vs_float_golden",
        ])
        .args(["golden_states_and_expected_firmware_output"])
        .current_dir(root)
        .env("WDRQ_GOLDEN_OUT", &golden)
        .env_remove("WDRQ_BLESS");
    for (var, path) in &vars {
        golden_test.env(var, path);
    }
    steps::run_command(&mut golden_test)?;
    build_targets(firmware, &runs, &vars)?;
    let target_dir = steps::target_dir(firmware);
    let mut failed = Vec::new();
    for run in &runs {
        let run = with_expected_in(run, &golden)?;
        match check_run(firmware, &target_dir, &run) {
            Ok(_) => println!("ok   {}", run.name()),
            Err(msg) => {
                println!("FAIL {}: {msg}", run.name());
                failed.push(run.name());
            }
        }
    }
    // The next plain `cargo xtask firmware` must not find images built around this model:
    // build.rs reruns when the variables change, so one rebuild without them restores the
    // fixtures' images.
    println!(
        "note: the firmware in {} now embeds {}; `cargo xtask firmware` rebuilds the fixtures'",
        target_dir.display(),
        model.display()
    );
    if failed.is_empty() {
        println!(
            "firmware: {} QEMU run(s) around {} matched the host",
            runs.len(),
            model.display()
        );
        Ok(())
    } else {
        Err(format!(
            "{} run(s) differ from the host: {}",
            failed.len(),
            failed.join(", ")
        ))
    }
}

/// `run` with its expected file replaced by the generated one of the same name.
fn with_expected_in(run: &Run, golden: &Path) -> Result<Run, String> {
    let name = run
        .expected
        .file_name()
        .ok_or_else(|| format!("line {}: expected file has no name", run.line))?;
    let generated = golden.join(name);
    if !generated.is_file() {
        return Err(format!(
            "line {}: the golden test wrote no {} (it writes the fixtures' file names)",
            run.line,
            generated.display()
        ));
    }
    Ok(Run {
        expected: generated,
        ..run.clone()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_is_pointed_at_the_generated_file_of_its_name_or_refused() {
        let dir = std::env::temp_dir().join(format!("xtask-models-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        fs::write(dir.join("policy-i8.txt"), "x").unwrap();
        let runs = super::super::parse_runs(
            "lm3s6965evb thumbv7m-none-eabi policy-i8 ../fixtures/golden/policy-i8.txt exit=0 max-stack=4096\n\
             lm3s6965evb thumbv7m-none-eabi policy-i16 ../fixtures/golden/policy-i16.txt\n",
        )
        .unwrap();
        let moved = with_expected_in(&runs[0], &dir).unwrap();
        assert_eq!(moved.expected, dir.join("policy-i8.txt"));
        assert_eq!(
            (moved.bin.as_str(), moved.max_stack),
            ("policy-i8", Some(4096))
        );
        let missing = with_expected_in(&runs[1], &dir).unwrap_err();
        assert!(missing.contains("policy-i16.txt"), "{missing}");
        fs::remove_dir_all(&dir).unwrap();
    }
}
