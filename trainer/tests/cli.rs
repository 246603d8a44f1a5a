//! The `wdrq` binary end to end: bad input gets a clear error, and the commands compose.

mod common;

use common::{fixture, run, temp_dir, wdrq};

#[test]
fn malformed_noise_file_names_file_line_and_field() {
    let dir = temp_dir("noise");
    let path = dir.join("noise.csv");
    std::fs::write(&path, "w_x,w_y\n0.1,0.2\n0.3,abc\n").unwrap();
    let (ok, _, err) = run(wdrq()
        .args(["train", "--steps", "10", "--eval-episodes", "0", "--quiet"])
        .arg("--noise-file")
        .arg(&path)
        .arg("--out")
        .arg(dir.join("m.wdrq")));
    assert!(!ok);
    assert!(
        err.contains("noise.csv") && err.contains('3') && err.contains("w_y"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nan_noise_is_rejected_before_training() {
    let dir = temp_dir("nan");
    let path = dir.join("noise.csv");
    std::fs::write(&path, "0.1,0.2\nNaN,0.0\n").unwrap();
    let out = dir.join("m.wdrq");
    let (ok, _, err) = run(wdrq()
        .args(["train", "--steps", "10", "--eval-episodes", "0", "--quiet"])
        .arg("--noise-file")
        .arg(&path)
        .arg("--out")
        .arg(&out));
    assert!(!ok);
    assert!(err.contains("noise.csv") && err.contains('2'), "{err}");
    assert!(!out.exists(), "nothing may be written for rejected input");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn conflicting_flags_get_a_clap_error() {
    let (ok, _, err) = run(wdrq().args(["train", "--epsilon", "0.1", "--beta", "0.1"]));
    assert!(!ok);
    assert!(err.contains("cannot be used with"), "{err}");
    let (ok, _, err) = run(wdrq().args(["train", "--noise-cov", "0.1", "--noise-file", "x.csv"]));
    assert!(!ok);
    assert!(err.contains("cannot be used with"), "{err}");
}

#[test]
fn the_fitted_recipe_trains_exports_and_refuses_what_it_does_not_read() {
    let dir = temp_dir("fitted");
    let model = dir.join("f.wdrq");
    let (ok, out, err) = run(wdrq()
        .args(["train", "--steps", "6", "--batch", "32", "--walkers", "8"])
        .args([
            "--noise-atoms",
            "4",
            "--validate-every",
            "3",
            "--validate-episodes",
            "40",
        ])
        .args(["--eval-episodes", "100", "--json", "--out"])
        .arg(&model));
    assert!(ok, "{err}");
    let summary: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(summary["recipe"], "fitted");
    assert_eq!(summary["steps"], 6);
    assert!(summary["selected"]["score"].is_number());
    assert!(summary["config"]["shaping"].is_object() || summary["config"]["shaping"].is_string());
    assert!(model.exists() && model.with_extension("json").exists());
    assert!(model
        .with_extension("curves")
        .join("validation.csv")
        .exists());
    // The exported file is an ordinary f32 model.
    let (ok, _, err) = run(wdrq().arg("inspect").arg(&model));
    assert!(ok, "{err}");

    // Flags of the paper recipe are refused by name, before any work.
    let (ok, _, err) = run(wdrq()
        .args(["train", "--warmup", "100", "--eval-episodes", "0", "--out"])
        .arg(dir.join("g.wdrq")));
    assert!(!ok);
    assert!(
        err.contains("--warmup") && err.contains("--recipe paper"),
        "{err}"
    );
    assert!(!dir.join("g.wdrq").exists());
    // And the other way round: the paper recipe names the fitted flags it would ignore.
    let (ok, _, err) = run(wdrq()
        .args([
            "train",
            "--recipe",
            "paper",
            "--updates",
            "4",
            "--tau",
            "0.1",
        ])
        .args(["--eval-episodes", "0", "--out"])
        .arg(dir.join("g.wdrq")));
    assert!(!ok);
    assert!(
        err.contains("--updates") && err.contains("--tau") && err.contains("fitted"),
        "{err}"
    );
    assert!(!dir.join("g.wdrq").exists());
    // Flags the paper recipe would ignore or cannot honour are named before any work.
    for (flags, want) in [
        (&["--algo", "dqn", "--epsilon", "0.5"][..], "--epsilon"),
        (
            &["--algo", "drdqn", "--full-samples"][..],
            "--dr-target lipschitz",
        ),
    ] {
        let (ok, _, err) = run(wdrq()
            .args(["train", "--recipe", "paper"])
            .args(flags)
            .args(["--eval-episodes", "0", "--out"])
            .arg(dir.join("g.wdrq")));
        assert!(!ok && err.contains(want), "{flags:?}: {err}");
        assert!(!dir.join("g.wdrq").exists());
    }
    // Out-of-range values name the field; nothing is written.
    for (flag, value, field) in [
        ("--updates", "0", "updates"),
        ("--memory-batches", "0", "memory_batches"),
    ] {
        let (ok, _, err) = run(wdrq()
            .args([
                "train",
                "--updates",
                "2",
                flag,
                value,
                "--eval-episodes",
                "0",
                "--out",
            ])
            .arg(dir.join("h.wdrq")));
        assert!(!ok, "{flag} {value}");
        assert!(err.contains(field), "{flag} {value}: {err}");
    }
    for (flag, value, field) in [
        ("--tau", "0", "tau"),
        ("--gap-weight", "nan", "gap_weight"),
        ("--walkers", "999", "walkers"),
        ("--checkpoint-minutes", "inf", "checkpoint-minutes"),
        ("--checkpoint-minutes", "1e300", "checkpoint-minutes"),
    ] {
        let (ok, _, err) = run(wdrq()
            .args(["train", flag, value, "--eval-episodes", "0", "--out"])
            .arg(dir.join("h.wdrq")));
        assert!(!ok, "{flag} {value}");
        assert!(err.contains(field), "{flag} {value}: {err}");
        assert!(!dir.join("h.wdrq").exists());
    }
    // An output nobody can write is refused before training, naming the model's path.
    let (ok, _, err) = run(wdrq().args([
        "train",
        "--steps",
        "1",
        "--eval-episodes",
        "0",
        "--out",
        "/proc/x.wdrq",
    ]));
    assert!(!ok);
    assert!(err.contains("/proc/x.wdrq"), "{err}");
    // An evaluation too large to hold is refused before training, not after it.
    let (ok, _, err) = run(wdrq()
        .args(["train", "--eval-episodes", "18446744073709551615", "--out"])
        .arg(dir.join("h.wdrq")));
    assert!(!ok);
    assert!(err.contains("--eval-episodes"), "{err}");
    assert!(!dir.join("h.wdrq").exists());
    // An episode count past what an evaluation can hold is an error, not a panic.
    let (ok, _, err) = run(wdrq()
        .args(["eval", "--episodes", "18446744073709551615", "--model"])
        .arg(fixture("placeholder-f32.wdrq")));
    assert!(!ok);
    assert!(
        err.contains("episodes") && !err.contains("panicked"),
        "{err}"
    );
    // A model name a side file would overwrite is refused up front.
    for name in ["m.json", "m.ckpt", "m.tmp", "m.curves"] {
        let (ok, _, err) = run(wdrq()
            .args(["train", "--steps", "1", "--eval-episodes", "0", "--out"])
            .arg(dir.join(name)));
        assert!(!ok, "{name}");
        assert!(err.contains(name), "{name}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn damaged_model_file_is_named_in_the_error() {
    let dir = temp_dir("model");
    let mut bytes = std::fs::read(fixture("placeholder-f32.wdrq")).unwrap();
    bytes[100] ^= 0x10;
    let path = dir.join("bad.wdrq");
    std::fs::write(&path, &bytes).unwrap();
    let (ok, _, err) = run(wdrq().arg("inspect").arg(&path));
    assert!(!ok);
    assert!(
        err.contains("bad.wdrq") && err.contains("checksum"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn malformed_scene_file_names_the_field() {
    let dir = temp_dir("scene");
    let path = dir.join("scene.toml");
    std::fs::write(
        &path,
        "[bounds]\nlo = [-10.0, -10.0]\nhi = [10.0, 10.0]\n\n[goal]\ncenter = [6.0, 5.0]\nradius = \"two\"\n",
    )
    .unwrap();
    let (ok, _, err) = run(wdrq()
        .args(["eval", "--episodes", "10"])
        .arg("--model")
        .arg(fixture("placeholder-f32.wdrq"))
        .arg("--scenes")
        .arg(&path));
    assert!(!ok);
    assert!(
        err.contains("scene.toml") && err.contains("radius"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn train_export_eval_inspect_and_lipschitz_compose() {
    let dir = temp_dir("flow");
    let model = dir.join("tiny.wdrq");
    let (ok, out, err) = run(wdrq()
        .args([
            "train",
            "--recipe",
            "paper",
            "--algo",
            "drdqn",
            "--steps",
            "1500",
            "--warmup",
            "200",
            "--noise-count",
            "500",
        ])
        .args(["--noise-atoms", "8", "--eval-episodes", "200", "--scenes"])
        .arg(fixture("scenes/paper.toml"))
        .args(["--json", "--out"])
        .arg(&model));
    assert!(ok, "{err}");
    let summary: serde_json::Value = serde_json::from_str(&out).unwrap();
    let eval = &summary["eval"];
    let total = eval["reached"].as_f64().unwrap()
        + eval["collided"].as_f64().unwrap()
        + eval["wandered"].as_f64().unwrap();
    assert!((total - 1.0).abs() < 1e-9);
    assert!(summary["final_l_h"].as_f64().unwrap() > 0.0);
    assert!(model
        .with_extension("curves")
        .join("lipschitz.csv")
        .exists());

    let q8 = dir.join("tiny-i8.wdrq");
    let (ok, out, err) = run(wdrq()
        .args([
            "export",
            "--quant",
            "i8",
            "--calibration-states",
            "512",
            "--json",
        ])
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(&q8));
    assert!(ok, "{err}");
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(report["calibration_states"], 512);

    let (ok, out, err) = run(wdrq()
        .args(["eval", "--episodes", "300", "--json", "--noise-cov", "0.15"])
        .arg("--model")
        .arg(&q8));
    assert!(ok, "{err}");
    let e: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(e["quant"], "i8");
    assert_eq!(e["report"]["episodes"], 300);

    let (ok, out, err) = run(wdrq().args(["inspect", "--json"]).arg(&q8));
    assert!(ok, "{err}");
    let h: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(h["header"]["training"]["algorithm"], "DrDqn");

    let (ok, out, err) = run(wdrq().args(["lipschitz", "--json"]).arg(&model));
    assert!(ok, "{err}");
    let l: serde_json::Value = serde_json::from_str(&out).unwrap();
    let by = |m: &str| {
        l.as_array()
            .unwrap()
            .iter()
            .find(|r| r["method"] == m)
            .unwrap()["max"]
            .as_f64()
            .unwrap()
    };
    assert!(by("lipsdp-layer") <= by("naive-position") * (1.0 + 1e-9));
    assert!(by("naive-position") <= by("naive") * (1.0 + 1e-9));
    let _ = std::fs::remove_dir_all(&dir);
}
