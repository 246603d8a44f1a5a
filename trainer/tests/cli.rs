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
