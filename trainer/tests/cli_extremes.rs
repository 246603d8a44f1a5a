//! Every numeric flag of `wdrq train`, `eval`, `export`, `import`, `plot`, `oracle`, `bench`
//! and `reproduce` driven with extreme
//! values (NaN, infinities, 1e300, u64::MAX, negatives, zero): the binary answers with a clear
//! error or does the (tiny) work, and never panics. Model files whose header holds finite but
//! absurd values are refused by every command that reads them, naming the field and limit.
//!
//! The runner and the checks are shared with `wdrq-host`'s test (tests/support/cli_extremes.rs).

mod common;
#[path = "../../tests/support/cli_extremes.rs"]
mod extremes;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{fixture, temp_dir, wdrq};
use extremes::{check_outcome, run_each_capped, with_flag, EXTREMES};
use policy_core::model::{encode_unvalidated, ModelView, OwnedModel};

/// `args` with the value after `flag` (a path) made this run's own: `m.wdrq` becomes
/// `m-<k>.wdrq` and `study` `study-<k>`, so that runs side by side never share an output.
pub fn own_output(args: &mut [String], flag: &str, k: usize) {
    let Some(i) = args.iter().position(|a| a == flag) else {
        return;
    };
    let Some(value) = args.get(i + 1) else {
        return;
    };
    let path = Path::new(value);
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
    let name = match (stem, path.extension()) {
        (Some(stem), Some(ext)) => format!("{stem}-{k}.{}", ext.to_string_lossy()),
        (Some(stem), None) => format!("{stem}-{k}"),
        (None, _) => return,
    };
    args[i + 1] = path.with_file_name(name).to_string_lossy().into_owned();
}

/// Drives `flag` of the command line `base` with every extreme value, the runs side by side,
/// each writing its own `--out`.
fn drive(base: &[&str], flag: &str, tried: &mut usize) {
    let base: Vec<String> = base.iter().map(|s| s.to_string()).collect();
    let runs: Vec<Vec<String>> = EXTREMES
        .iter()
        .enumerate()
        .map(|(k, value)| {
            let mut args = with_flag(&base, flag, value);
            own_output(&mut args, "--out", k);
            args
        })
        .collect();
    let command = |args: &[String]| {
        let mut cmd = wdrq();
        cmd.args(args);
        cmd
    };
    for (args, code, err) in run_each_capped(&runs, command, Duration::from_secs(8)) {
        check_outcome(&args, code, &err);
        *tried += 1;
    }
}

#[test]
fn extreme_numbers_on_every_numeric_flag_never_panic() {
    let dir = temp_dir("extremes");
    let out = dir.join("m.wdrq");
    let out = out.to_str().unwrap();
    let mut tried = 0;
    let train = [
        "train",
        "--steps",
        "2",
        "--batch",
        "8",
        "--walkers",
        "4",
        "--noise-atoms",
        "4",
        "--validate-every",
        "1",
        "--validate-episodes",
        "4",
        "--eval-episodes",
        "0",
        "--threads",
        "1",
        "--quiet",
        "--out",
        out,
    ];
    for flag in [
        "--epsilon",
        "--steps",
        "--seed",
        "--threads",
        "--noise-atoms",
        "--lr",
        "--lr-end",
        "--batch",
        "--updates",
        "--memory-batches",
        "--walkers",
        "--walker-epsilon",
        "--near-obstacle-fraction",
        "--fresh-lambda",
        "--tau",
        "--scale-floor",
        "--bootstrap-cap",
        "--gap-weight",
        "--validate-every",
        "--validate-episodes",
        "--collision-weight",
        "--checkpoint-minutes",
        "--eval-episodes",
        "--eval-noise-cov",
        "--noise-cov",
        "--shaping-margin",
    ] {
        drive(&train, flag, &mut tried);
    }
    let paper = [
        "train",
        "--recipe",
        "paper",
        "--algo",
        "drdqn",
        "--steps",
        "2",
        "--warmup",
        "1",
        "--eval-episodes",
        "0",
        "--threads",
        "1",
        "--quiet",
        "--out",
        out,
    ];
    for flag in [
        "--beta",
        "--dual-grid",
        "--dual-grid-spacing",
        "--dr-samples",
        "--sync-every",
        "--replay",
        "--warmup",
        "--batch",
    ] {
        drive(&paper, flag, &mut tried);
    }
    let model = fixture("dqn-f32.wdrq");
    let model = model.to_str().unwrap();
    let eval = [
        "eval",
        "--model",
        model,
        "--episodes",
        "10",
        "--threads",
        "1",
    ];
    for flag in [
        "--episodes",
        "--seed",
        "--threads",
        "--noise-cov",
        "--noise-count",
    ] {
        drive(&eval, flag, &mut tried);
    }
    let eval_quantized = [
        "eval",
        "--model",
        model,
        "--episodes",
        "10",
        "--quant",
        "i8",
        "--threads",
        "1",
    ];
    drive(&eval_quantized, "--calibration-states", &mut tried);
    let export = [
        "export",
        "--model",
        model,
        "--quant",
        "i8",
        "--calibration-states",
        "64",
        "--out",
        out,
    ];
    for flag in [
        "--calibration-states",
        "--seed",
        "--fine-tune-rounds",
        "--fine-tune-states",
    ] {
        drive(&export, flag, &mut tried);
    }
    let export_selected = [
        "export",
        "--model",
        model,
        "--quant",
        "i8",
        "--calibration-states",
        "64",
        "--calibration-draws",
        "2",
        "--select-episodes",
        "20",
        "--out",
        out,
    ];
    for flag in [
        "--calibration-draws",
        "--select-episodes",
        "--select-seed",
        "--select-noise-cov",
    ] {
        drive(&export_selected, flag, &mut tried);
    }
    assert_eq!(tried, 8 * 48);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn extreme_numbers_on_the_other_commands_never_panic() {
    let dir = temp_dir("extremes-other");
    let model = fixture("dqn-f32.wdrq");
    let model = model.to_str().unwrap();
    let exported = dir.join("m.safetensors");
    let (ok, _, err) = common::run(wdrq().args(["export", "--model", model, "--format"]).args([
        "safetensors",
        "--out",
        exported.to_str().unwrap(),
    ]));
    assert!(ok, "{err}");
    let imported = dir.join("imported.wdrq");
    let import = [
        "import",
        exported.to_str().unwrap(),
        "--preset",
        "wdrq",
        "--out",
        imported.to_str().unwrap(),
    ];
    let mut tried = 0;
    for flag in ["--epsilon", "--gamma"] {
        drive(&import, flag, &mut tried);
    }
    let png = dir.join("p.png");
    let plot = [
        "plot",
        "--model",
        model,
        "--rollouts",
        "2",
        "--arrows",
        "4",
        "--heat-cells",
        "4",
        "--noise-count",
        "16",
        "--out",
        png.to_str().unwrap(),
    ];
    for flag in [
        "--rollouts",
        "--max-steps",
        "--seed",
        "--arrows",
        "--heat-cells",
        "--noise-count",
        "--noise-cov",
    ] {
        drive(&plot, flag, &mut tried);
    }
    let oracle_args = [
        "--grid",
        "1",
        "--samples",
        "16",
        "--max-iterations",
        "20",
        "--threads",
        "1",
    ];
    let mut flat_cost = vec!["oracle", "flat-cost", "--episodes", "4"];
    flat_cost.extend(oracle_args);
    for flag in [
        "--grid",
        "--episodes",
        "--samples",
        "--gamma",
        "--tolerance",
        "--max-iterations",
        "--seed",
        "--threads",
    ] {
        drive(&flat_cost, flag, &mut tried);
    }
    let mut compare = vec![
        "oracle",
        "compare",
        "--model",
        model,
        "--scenes",
        "1",
        "--episodes-per-scene",
        "2",
    ];
    compare.extend(oracle_args);
    for flag in ["--scenes", "--episodes-per-scene", "--grid", "--gamma"] {
        drive(&compare, flag, &mut tried);
    }
    drive(&["bench", "--scale", "0.001"], "--scale", &mut tried);
    let study = dir.join("study");
    let reproduce = [
        "reproduce",
        "--preset",
        "tiny",
        "--threads",
        "1",
        "--out",
        study.to_str().unwrap(),
    ];
    for flag in ["--seed", "--threads"] {
        drive(&reproduce, flag, &mut tried);
    }
    assert_eq!(tried, 8 * 24);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A header edit, the case's name and the words its refusal must contain.
type AbsurdCase<'a> = (&'a str, &'a dyn Fn(&mut OwnedModel), &'a [&'a str]);

/// A fixture with one header value set to a finite but absurd number, written with a valid
/// checksum but without the writer's checks (which would refuse it).
fn absurd_model(dir: &Path, name: &str, edit: impl FnOnce(&mut OwnedModel)) -> PathBuf {
    let bytes = std::fs::read(fixture("dqn-f32.wdrq")).unwrap();
    let mut m = OwnedModel::from_view(&ModelView::from_bytes(&bytes).unwrap());
    edit(&mut m);
    let path = dir.join(format!("{name}.wdrq"));
    std::fs::write(&path, encode_unvalidated(&m.body()).unwrap()).unwrap();
    path
}

#[test]
fn finite_but_absurd_header_values_are_refused_by_every_command() {
    let dir = temp_dir("extremes-header");
    let states = dir.join("states.csv");
    std::fs::write(&states, "1, 2, 6, 5, -3.5, 0, 3.5, 0\n").unwrap();
    let cases: [AbsurdCase; 6] = [
        (
            "norm-scale",
            &|m| m.header.norm_scale[3] = 3e38,
            &["norm_scale[3] = 3e38", "must not exceed 1e6"],
        ),
        (
            "norm-offset",
            &|m| m.header.norm_offset[0] = -1e30,
            &["norm_offset[0] = -1e30", "must not exceed 1e6"],
        ),
        (
            "dynamics",
            &|m| m.header.dynamics.a[(0, 0)] = 1e30,
            &["dynamics", "`a` entry (0, 0) = 1e30 exceeds 1e6"],
        ),
        (
            "reward",
            &|m| m.header.reward.r_goal = 3e38,
            &["reward", "`r_goal` = 3e38 exceeds 1e6"],
        ),
        (
            "delta",
            &|m| m.header.reward.delta = 1e-30,
            &["tanh slope delta", "at least 1e-6"],
        ),
        (
            "scales",
            &|m| m.header.scales.output = f32::NAN,
            &["scale output = NaN", "unit scales"],
        ),
    ];
    let mut tried = 0;
    for (name, edit, words) in cases {
        let model = absurd_model(&dir, name, edit);
        let model = model.to_str().unwrap();
        let out = dir.join(format!("{name}-out.wdrq"));
        let out = out.to_str().unwrap();
        let runs: [Vec<&str>; 5] = [
            vec![
                "q-values",
                "--model",
                model,
                "--states",
                states.to_str().unwrap(),
            ],
            vec![
                "eval",
                "--model",
                model,
                "--episodes",
                "4",
                "--threads",
                "1",
            ],
            vec!["export", "--model", model, "--quant", "f32", "--out", out],
            vec![
                "export",
                "--model",
                model,
                "--quant",
                "i8",
                "--calibration-states",
                "64",
                "--out",
                out,
            ],
            vec!["inspect", model],
        ];
        for args in runs {
            let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
            let (code, err) = extremes::run_capped(wdrq().args(&args), Duration::from_secs(60));
            check_outcome(&args, code, &err);
            assert!(code.is_some_and(|c| c != 0), "{args:?} succeeded: {err}");
            for w in words {
                assert!(err.contains(w), "{args:?}: {w:?} missing from {err}");
            }
            assert!(!err.contains("bytes needed"), "{args:?}: {err}");
            assert!(!Path::new(out).exists(), "{args:?} wrote {out}");
            tried += 1;
        }
    }
    assert_eq!(tried, 6 * 5);
    let _ = std::fs::remove_dir_all(&dir);
}
