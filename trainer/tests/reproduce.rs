//! `wdrq reproduce --preset tiny` end to end: every table cell is there, outcome fractions sum
//! to one, figures are real PNGs of the stated size, a rerun reuses the trained models, and
//! `wdrq report` builds the results page from results.json alone.

mod common;

use common::{run, wdrq};

use std::path::{Path, PathBuf};
use std::process::Command;

use trainer::reproduce::results::gaussian_label;
use trainer::reproduce::Results;

/// Runs `cmd`, which must succeed: (stdout, stderr).
fn run_ok(cmd: &mut Command) -> (String, String) {
    let (ok, stdout, stderr) = run(cmd);
    assert!(ok, "stdout:\n{stdout}\nstderr:\n{stderr}");
    (stdout, stderr)
}

/// Width and height from a PNG's IHDR chunk, after checking the signature.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

fn study_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("wdrq-reproduce-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn tiny_study_is_complete_consistent_and_resumable() {
    let dir = study_dir();
    let noise_file = dir.with_extension("noise.csv");
    std::fs::write(
        &noise_file,
        "w_x,w_y\n0.2,-0.1\n-0.3,0.25\n0.05,0.4\n-0.1,-0.35\n",
    )
    .unwrap();
    // The authors' networks are not ours to check in: their rows are tested where the
    // shared directory is there, and the note that replaces them everywhere else.
    let weights = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/authors-weights");
    let mut cmd = wdrq();
    cmd.args(["reproduce", "--preset", "tiny", "--out"])
        .arg(&dir)
        .arg("--eval-noise-file")
        .arg(&noise_file);
    if weights.is_dir() {
        cmd.arg("--authors-weights").arg(&weights);
    }
    run_ok(&mut cmd);

    let text = std::fs::read_to_string(dir.join("results.json")).unwrap();
    let results: Results = serde_json::from_str(&text).unwrap();
    let spec = &results.spec;
    let imported: Vec<&trainer::reproduce::ModelResult> = results
        .models
        .iter()
        .filter(|m| m.algo.starts_with("authors"))
        .collect();
    if weights.is_dir() {
        assert_eq!(imported.len(), 3);
        for m in &imported {
            assert!(
                m.train_command.starts_with("wdrq import "),
                "{}",
                m.train_command
            );
        }
    } else {
        assert!(imported.is_empty());
        assert!(
            results.notes.iter().any(|n| n.contains("authors")),
            "{:?}",
            results.notes
        );
    }
    assert_eq!(results.models.len(), spec.models.len() + imported.len());
    let mut columns: Vec<String> = spec.paper_covs.iter().map(|&c| gaussian_label(c)).collect();
    columns.extend(spec.robustness.iter().map(|n| n.label.clone()));
    assert!(
        columns.iter().any(|c| c.starts_with("file ")),
        "{columns:?}"
    );
    for m in &results.models {
        if !m.algo.starts_with("authors") {
            assert!(m.steps > 0 && m.train_seconds > 0.0, "{}", m.id);
            assert!(
                m.train_command.starts_with("wdrq train "),
                "{}",
                m.train_command
            );
        }
        for c in &columns {
            let e = m
                .eval(c)
                .unwrap_or_else(|| panic!("{}: no {c} column", m.id));
            assert_eq!(e.episodes, spec.eval_episodes);
            let sum = e.reached + e.collided + e.wandered;
            assert!(
                (sum - 1.0).abs() < 1e-9,
                "{} {c}: fractions sum to {sum}",
                m.id
            );
            assert_eq!(
                e.reached_count + e.collided_count + e.wandered_count,
                e.episodes
            );
        }
        if m.algo == "drdqn" {
            assert!(m.lipschitz_method.is_some() && m.radius_rule.is_some());
            assert!(m.final_penalty.is_some() && m.late_robust_gap.is_some());
        }
    }
    let dual = results
        .models
        .iter()
        .find(|m| m.id == "drdqn-dual")
        .unwrap();
    assert_eq!(dual.dr_target.as_deref(), Some("dual"));

    let oracle = results.oracle.as_ref().expect("oracle results");
    assert_eq!(oracle.rows.len(), results.models.len() + 1);
    assert_eq!(oracle.flat_cost.len(), 4);
    for row in &oracle.rows {
        let sum = row.reached + row.collided + row.wandered;
        assert!((sum - 1.0).abs() < 1e-9, "{}: {sum}", row.label);
    }

    let tables = std::fs::read_to_string(dir.join("tables.md")).unwrap();
    for m in &results.models {
        assert!(tables.contains(&m.label), "tables.md lacks {}", m.label);
    }
    for line in tables
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| Model"))
    {
        assert!(!line.contains("| - |"), "empty cell in tables.md: {line}");
    }
    assert!(tables.contains("*paper: drdqn-0.067*"));

    assert!(!results.figures.is_empty());
    for f in results.figures.iter().filter(|f| f.ends_with(".png")) {
        let (w, h) = png_size(&dir.join(f));
        assert!(
            (w, h) == trainer::reproduce::study::POLICY_FIGURE_SIZE
                || (w, h) == trainer::reproduce::study::CURVES_FIGURE_SIZE,
            "{f}: {w} x {h}"
        );
    }
    for f in results.figures.iter().filter(|f| f.ends_with(".svg")) {
        let svg = std::fs::read_to_string(dir.join(f)).unwrap();
        assert!(svg.contains("<svg"), "{f}");
    }
    for m in results
        .models
        .iter()
        .filter(|m| !m.algo.starts_with("authors"))
    {
        // The paper recipe logs training episodes; the fitted recipe logs validations.
        let curve = if m.algo == "fitted" {
            "validation.csv"
        } else {
            "episodes.csv"
        };
        assert!(
            dir.join("models")
                .join(format!("{}.curves/{curve}", m.id))
                .exists(),
            "{}",
            m.id
        );
    }
    assert!(results.models.iter().any(|m| m.id == "fitted"));

    // A second run finds every model trained and only re-evaluates.
    let mut again = wdrq();
    again
        .args(["reproduce", "--preset", "tiny", "--no-oracle", "--out"])
        .arg(&dir)
        .arg("--eval-noise-file")
        .arg(&noise_file);
    let (_, stderr) = run_ok(&mut again);
    assert_eq!(
        stderr.matches("already trained").count(),
        spec.models.len(),
        "{stderr}"
    );
    let again: Results =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    assert_eq!(again.models[0].evals, results.models[0].evals);

    // Models left by another seed are refused, not passed off as this run's.
    let (ok, _, stderr) = run(wdrq()
        .args([
            "reproduce",
            "--preset",
            "tiny",
            "--no-oracle",
            "--seed",
            "1",
            "--out",
        ])
        .arg(&dir));
    assert!(!ok);
    assert!(
        stderr.contains("dqn.json") && stderr.contains("other settings"),
        "{stderr}"
    );

    // The results page comes from results.json alone.
    std::fs::write(dir.join("results.json"), &text).unwrap();
    let page = dir.join("docs/RESULTS.md");
    run_ok(
        wdrq()
            .args(["report", "--results"])
            .arg(dir.join("results.json"))
            .arg("--out")
            .arg(&page),
    );
    let md = std::fs::read_to_string(&page).unwrap();
    assert!(md.contains("Do not edit by hand"));
    assert!(md.contains(&results.machine.cpu_model));
    assert!(md.contains("Table II"));
    // The provenance names no machine path: the study directory is the page's parent, the
    // noise file (beside it) only by name.
    let command = md.lines().find(|l| l.starts_with("- Command: ")).unwrap();
    assert!(!command.contains(&*dir.to_string_lossy()), "{command}");
    assert!(command.contains(" --out .. "), "{command}");
    let noise_name = noise_file.file_name().unwrap().to_string_lossy();
    assert!(
        command.contains(&format!("`{noise_name}`")) && command.contains("lay outside it: only"),
        "{command}"
    );
    for f in results.figures.iter().filter(|f| f.ends_with(".png")) {
        let name = Path::new(f).file_name().unwrap().to_string_lossy();
        assert!(md.contains(&format!("results-figures/{name}")));
        assert!(dir.join("docs/results-figures").join(&*name).exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&noise_file);
}
