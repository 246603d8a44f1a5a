//! `wdrq import` and `wdrq export --format safetensors`: conventions applied exactly, bad
//! files refused by name, and a model that round-trips byte for byte.

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use common::{fixture, run, temp_dir, wdrq};
use policy_core::actions::NULL_ACTION;
use policy_core::model::ModelView;
use policy_core::state::InputNorm;
use rand::{RngExt, SeedableRng};
use safetensors::tensor::{Dtype, TensorView};
use trainer::interchange::{import, parse_output_order, ImportSpec, InterchangeError};
use trainer::model_file::load_network;

/// Random `[out, in]` weights and biases of a small PyTorch-style net, by tensor name.
fn torch_tensors(dueling: bool, seed: u64) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut t = |name: &str, shape: Vec<usize>| {
        let n = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random::<f32>() * 0.4 - 0.2).collect();
        (name.to_string(), shape, v)
    };
    let mut out = vec![
        t("fc1.weight", vec![150, 8]),
        t("fc1.bias", vec![150]),
        t("fc2.weight", vec![150, 150]),
        t("fc2.bias", vec![150]),
    ];
    if dueling {
        out.push(t("value.weight", vec![1, 150]));
        out.push(t("value.bias", vec![1]));
        out.push(t("adv.weight", vec![8, 150]));
        out.push(t("adv.bias", vec![8]));
    } else {
        out.push(t("fc3.weight", vec![9, 150]));
        out.push(t("fc3.bias", vec![9]));
    }
    out
}

fn serialize(tensors: &[(String, Vec<usize>, Vec<f32>)]) -> Vec<u8> {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|(_, _, v)| v.iter().flat_map(|x| x.to_le_bytes()).collect())
        .collect();
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .zip(&bytes)
        .map(|((n, s, _), b)| {
            (
                n.clone(),
                TensorView::new(Dtype::F32, s.clone(), b).unwrap(),
            )
        })
        .collect();
    safetensors::serialize(views, None::<HashMap<String, String>>).unwrap()
}

fn get<'a>(t: &'a [(String, Vec<usize>, Vec<f32>)], name: &str) -> &'a [f32] {
    &t.iter().find(|(n, _, _)| n == name).unwrap().2
}

/// The torch network on raw metres, computed directly from the tensors.
fn torch_forward(t: &[(String, Vec<usize>, Vec<f32>)], x: &[f32; 8], dueling: bool) -> Vec<f32> {
    let dense = |w: &[f32], b: &[f32], x: &[f32], relu: bool| -> Vec<f32> {
        b.iter()
            .enumerate()
            .map(|(o, &bo)| {
                let v = bo as f64
                    + (0..x.len())
                        .map(|i| w[o * x.len() + i] as f64 * x[i] as f64)
                        .sum::<f64>();
                let v = v as f32;
                if relu {
                    v.max(0.0)
                } else {
                    v
                }
            })
            .collect()
    };
    let h1 = dense(get(t, "fc1.weight"), get(t, "fc1.bias"), x, true);
    let h2 = dense(get(t, "fc2.weight"), get(t, "fc2.bias"), &h1, true);
    if dueling {
        let v = dense(get(t, "value.weight"), get(t, "value.bias"), &h2, false)[0];
        let a = dense(get(t, "adv.weight"), get(t, "adv.bias"), &h2, false);
        let mean = a.iter().sum::<f32>() / a.len() as f32;
        a.iter().map(|ak| v + ak - mean).collect()
    } else {
        dense(get(t, "fc3.weight"), get(t, "fc3.bias"), &h2, false)
    }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn a_permuted_dueling_net_on_raw_metres_imports_to_the_same_q_values() {
    let dir = temp_dir("import-dueling");
    for dueling in [true, false] {
        let t = torch_tensors(dueling, 5 + dueling as u64);
        let file = write(&dir, "net.safetensors", &serialize(&t));
        // Output i is the move at 90 + 45 i degrees; the plain net's last output is null.
        let angles = if dueling {
            "90,135,180,225,270,315,0,45"
        } else {
            "90,135,180,225,270,315,0,45,null"
        };
        let out = dir.join("net.wdrq");
        let mut cmd = wdrq();
        cmd.arg("import")
            .arg(&file)
            .args(["--output-angles", angles, "--input", "raw"])
            .arg("--out")
            .arg(&out);
        if dueling {
            cmd.args(["--dueling", "value,adv"]);
        }
        let (ok, _, err) = run(&mut cmd);
        assert!(ok, "{err}");
        let bytes = std::fs::read(&out).unwrap();
        let net = load_network(&bytes).unwrap();
        let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(9);
        for _ in 0..50 {
            let s: [f32; 8] = std::array::from_fn(|_| rng.random::<f32>() * 20.0 - 10.0);
            let want = torch_forward(&t, &s, dueling);
            let got = net.q_values(&s);
            for (i, w) in want.iter().enumerate() {
                let ours = if i < 8 { (i + 2) % 8 } else { NULL_ACTION };
                assert!(
                    (got[ours] - w).abs() < 1e-4 * (1.0 + w.abs()),
                    "output {i} -> action {ours}: {} vs {w}",
                    got[ours]
                );
            }
            if dueling {
                assert_eq!(got[NULL_ACTION], 0.0, "an 8-output net leaves null at zero");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn export_to_safetensors_and_back_is_byte_identical() {
    let dir = temp_dir("import-roundtrip");
    let torch = write(&dir, "t.safetensors", &serialize(&torch_tensors(false, 2)));
    let model = dir.join("m.wdrq");
    let (ok, _, err) = run(wdrq()
        .arg("import")
        .arg(&torch)
        .args(["--preset", "authors", "--epsilon", "0.067", "--out"])
        .arg(&model));
    assert!(ok, "{err}");
    let st = dir.join("m.safetensors");
    let (ok, _, err) = run(wdrq()
        .args(["export", "--format", "safetensors", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(&st));
    assert!(ok, "{err}");
    let back = dir.join("back.wdrq");
    let (ok, _, err) = run(wdrq().arg("import").arg(&st).arg("--out").arg(&back));
    assert!(ok, "{err}");
    assert!(
        std::fs::read(&back).unwrap() == std::fs::read(&model).unwrap(),
        "the re-imported model differs from the exported one"
    );
    // The exported layout is PyTorch's [out, in].
    let bytes = std::fs::read(&st).unwrap();
    let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(file.tensor("fc1.weight").unwrap().shape(), &[150, 8]);
    assert_eq!(file.tensor("fc3.weight").unwrap().shape(), &[9, 150]);
    // Quantized weights cannot be written as safetensors, and say so.
    let (ok, _, err) = run(wdrq()
        .args([
            "export",
            "--format",
            "safetensors",
            "--quant",
            "i8",
            "--model",
        ])
        .arg(fixture("dqn-f32.wdrq"))
        .arg("--out")
        .arg(dir.join("q.safetensors")));
    assert!(!ok && err.contains("--quant i8"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_files_and_conventions_are_refused_by_name() {
    let norm = InputNorm::<8>::for_bounds(&Default::default()).unwrap();
    let spec = ImportSpec::authors(false);
    let good = torch_tensors(false, 1);
    let check = |t: &[(String, Vec<usize>, Vec<f32>)], spec: &ImportSpec, want: &str| {
        let e = import(&serialize(t), spec, &norm).unwrap_err();
        assert!(e.to_string().contains(want), "{e} should mention {want}");
    };
    assert!(import(&serialize(&good), &spec, &norm).is_ok());
    check(&good[..5], &spec, "fc3.bias");
    let mut extra = good.clone();
    extra.push(("fc4.weight".into(), vec![1], vec![0.0]));
    check(&extra, &spec, "fc4.weight");
    let mut shape = good.clone();
    shape[0] = ("fc1.weight".into(), vec![150, 7], vec![0.0; 1050]);
    check(&shape, &spec, "[150, 7]");
    let mut nan = good.clone();
    nan[3].2[17] = f32::NAN;
    check(&nan, &spec, "fc2.bias");
    check(&good, &ImportSpec::authors(true), "value.weight");
    assert!(matches!(
        import(b"not a tensor file", &spec, &norm),
        Err(InterchangeError::NotSafetensors(_))
    ));
    for (order, angles) in [
        ("0,1,2,3,4,5,6,6,8", false),
        ("0,1,2", false),
        ("0,45,90,100", true),
    ] {
        assert!(matches!(
            parse_output_order(order, angles),
            Err(InterchangeError::OutputOrder(_))
        ));
    }
    assert_eq!(
        parse_output_order("90,135,180,225,270,315,0,45,null", true).unwrap(),
        vec![2, 3, 4, 5, 6, 7, 0, 1, 8]
    );
    // The CLI names the file and refuses to guess conventions.
    let dir = temp_dir("import-bad");
    let file = write(&dir, "net.safetensors", &serialize(&good));
    let out = dir.join("m.wdrq");
    let (ok, _, err) = run(wdrq().arg("import").arg(&file).arg("--out").arg(&out));
    assert!(
        !ok && err.contains("net.safetensors") && err.contains("--preset"),
        "{err}"
    );
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `wdrq eval --episodes 20000 --noise-cov 0.15` of `model`: (reached, collided).
fn reached_collided(model: &Path) -> (f64, f64) {
    let (ok, stdout, err) = run(wdrq()
        .args([
            "eval",
            "--episodes",
            "20000",
            "--noise-cov",
            "0.15",
            "--json",
            "--model",
        ])
        .arg(model));
    assert!(ok, "{err}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let r = &report["report"];
    (
        r["reached"].as_f64().unwrap(),
        r["collided"].as_f64().unwrap(),
    )
}

/// The authors' published networks under our evaluator (issue 15's targets); skipped with a
/// message when `../shared/authors-weights` is not there (their weights are not ours to
/// check in).
#[test]
fn the_authors_networks_import_and_reach_their_published_goal_rates() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/authors-weights");
    if !dir.is_dir() {
        eprintln!("skipped: {} is missing", dir.display());
        return;
    }
    let scratch = temp_dir("import-authors");
    for (name, reached, collided) in [
        ("drdqn-eps0.067", 0.955, 0.025),
        ("drdqn-eps0", 0.965, 0.031),
        ("dqn", 0.828, 0.033),
    ] {
        let out = scratch.join(format!("{name}.wdrq"));
        let (ok, _, err) = run(wdrq()
            .arg("import")
            .arg(dir.join(format!("{name}.safetensors")))
            .args(["--preset", "authors", "--out"])
            .arg(&out));
        assert!(ok, "{err}");
        let view_bytes = std::fs::read(&out).unwrap();
        assert!(ModelView::from_bytes(&view_bytes).is_ok());
        let (r, c) = reached_collided(&out);
        assert!((r - reached).abs() <= 0.01, "{name}: reached {r}");
        assert!((c - collided).abs() <= 0.007, "{name}: collided {c}");
        // The robust nets keep their goal rate through the firmware's int8 format.
        if name.starts_with("drdqn") {
            let q = scratch.join(format!("{name}-q.wdrq"));
            let (ok, _, err) = run(wdrq()
                .args(["export", "--quant", "i8a16o16", "--model"])
                .arg(&out)
                .arg("--out")
                .arg(&q));
            assert!(ok, "{err}");
            let (rq, _) = reached_collided(&q);
            assert!(
                (rq - r).abs() <= 0.005,
                "{name}: i8a16o16 {rq} against float {r}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
}
