//! Noise sample files (CSV/JSON) and the covariance-matched noise families.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use trainer::env::SimRng;
use trainer::noise::{FieldProblem, NoiseDist, NoiseError, NoiseSamples, NoiseSource};

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// Writes `text` to a fresh file in the temp dir with the given extension.
fn temp(ext: &str, text: &str) -> PathBuf {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = format!("wdrq-env-noise-{}-{n}.{ext}", std::process::id());
    let path = std::env::temp_dir().join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn load_err(ext: &str, text: &str) -> NoiseError {
    let path = temp(ext, text);
    let err = NoiseSamples::load(&path).unwrap_err();
    std::fs::remove_file(&path).unwrap();
    err
}

#[test]
fn csv_with_header_comments_and_blank_lines() {
    let path = temp(
        "csv",
        "# noise for the paper\nw_x,w_y\n\n0.5, -0.25\n  # indented comment\n1e-3,2 # trailing\n",
    );
    let s = NoiseSamples::load(&path).unwrap();
    assert_eq!(s.samples, vec![[0.5, -0.25], [1e-3, 2.0]]);
    std::fs::remove_file(&path).unwrap();
    // No header is fine too, and the CSV writer round-trips exactly.
    let path = temp("csv", &s.to_csv());
    assert_eq!(NoiseSamples::load(&path).unwrap(), s);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn quoted_csv_fields_are_numbers_and_a_quoted_header_is_a_header() {
    let path = temp("csv", "\"0.5\",\"-0.25\"\n\"1\", 2\n");
    let s = NoiseSamples::load(&path).unwrap();
    assert_eq!(s.samples, vec![[0.5, -0.25], [1.0, 2.0]]);
    std::fs::remove_file(&path).unwrap();
    let path = temp("csv", "\"w_x\",\"w_y\"\n\"0.5\",\"-0.25\"\n");
    assert_eq!(
        NoiseSamples::load(&path).unwrap().samples,
        vec![[0.5, -0.25]]
    );
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn csv_errors_name_line_and_field() {
    match load_err("csv", "w_x,w_y\n0.1,0.2\n0.3,abc\n") {
        NoiseError::Field {
            line,
            field,
            problem,
            file,
        } => {
            assert_eq!((line, field), (3, "w_y"));
            assert_eq!(problem, FieldProblem::Unparseable("abc".into()));
            assert!(file.to_string_lossy().ends_with(".csv"));
        }
        e => panic!("unexpected {e:?}"),
    }
    let e = load_err("csv", "# c\n\n0.1,0.2\nNaN,0.2\n");
    assert!(matches!(
        e,
        NoiseError::Field {
            line: 4,
            field: "w_x",
            problem: FieldProblem::NotANumber,
            ..
        }
    ));
    let msg = e.to_string();
    assert!(
        msg.contains("line 4") && msg.contains("w_x") && msg.contains("NaN"),
        "{msg}"
    );
    assert!(matches!(
        load_err("csv", "0.1,inf\n"),
        NoiseError::Field {
            line: 1,
            field: "w_y",
            problem: FieldProblem::Infinite,
            ..
        }
    ));
    // Beyond the f32 range is infinite, not silently clamped.
    assert!(matches!(
        load_err("csv", "0.1,0.1\n1e39,0\n"),
        NoiseError::Field {
            line: 2,
            problem: FieldProblem::Infinite,
            ..
        }
    ));
    assert!(matches!(
        load_err("csv", "0.1,0.2\n0.1,0.2,0.3\n"),
        NoiseError::Columns {
            line: 2,
            found: 3,
            ..
        }
    ));
    assert!(matches!(
        load_err("csv", "0.1\n"),
        NoiseError::Columns {
            line: 1,
            found: 1,
            ..
        }
    ));
    // A header is only accepted as the first content line.
    assert!(matches!(
        load_err("csv", "0.1,0.2\nw_x,w_y\n"),
        NoiseError::Field {
            line: 2,
            field: "w_x",
            ..
        }
    ));
    assert!(matches!(
        load_err("csv", "# only comments\nw_x,w_y\n\n"),
        NoiseError::Empty { .. }
    ));
    assert!(matches!(load_err("csv", ""), NoiseError::Empty { .. }));
    let missing = std::env::temp_dir().join("wdrq-env-noise-does-not-exist.csv");
    assert!(matches!(
        NoiseSamples::load(missing),
        Err(NoiseError::Io { .. })
    ));
}

#[test]
fn json_layouts_and_sniffing() {
    let bare = temp("json", "[[0.5, -0.25], [1, 2]]");
    let wrapped = temp("json", "{\"samples\": [[0.5, -0.25], [1, 2]]}");
    let sniffed = temp("txt", "\n  [[0.5, -0.25], [1, 2]]");
    let csv_sniffed = temp("dat", "0.5,-0.25\n1,2\n");
    for p in [&bare, &wrapped, &sniffed, &csv_sniffed] {
        let s = NoiseSamples::load(p).unwrap();
        assert_eq!(s.samples, vec![[0.5, -0.25], [1.0, 2.0]], "{}", p.display());
        std::fs::remove_file(p).unwrap();
    }
}

#[test]
fn json_errors_name_line_sample_and_field() {
    let e = load_err("json", "[\n  [0.1, 0.2],\n  [0.3, 1e39]\n]\n");
    match &e {
        NoiseError::Json {
            line,
            field,
            sample,
            ..
        } => {
            assert_eq!((*line, *field, *sample), (3, Some("w_y"), Some(1)));
        }
        e => panic!("unexpected {e:?}"),
    }
    let msg = e.to_string();
    assert!(msg.contains("line 3") && msg.contains("w_y"), "{msg}");
    let e = load_err("json", "{\"samples\": [\n[0.1, 0.2],\n[\"x\", 0.2]]}");
    assert!(
        matches!(
            e,
            NoiseError::Json {
                line: 3,
                field: Some("w_x"),
                sample: Some(1),
                ..
            }
        ),
        "{e:?}"
    );
    // JSON has no NaN literal: a syntax error, still located.
    assert!(matches!(
        load_err("json", "[[0.1, 0.2],\n[NaN, 0.2]]"),
        NoiseError::Json { line: 2, .. }
    ));
    let e = load_err("json", "[[0.1, 0.2],\n[0.3]]");
    assert!(
        matches!(
            e,
            NoiseError::Json {
                line: 2,
                sample: Some(1),
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("found 1"), "{e}");
    assert!(matches!(
        load_err("json", "{\"samples\": [], \"extra\": 1}"),
        NoiseError::Json { .. }
    ));
    assert!(matches!(load_err("json", "[]"), NoiseError::Empty { .. }));
    assert!(matches!(
        load_err("json", "[[0.1, 0.2]] trailing"),
        NoiseError::Json { line: 1, .. }
    ));
}

/// Sample mean and covariance matrix `[[xx, xy], [xy, yy]]`.
fn moments(s: &[[f32; 2]]) -> ([f64; 2], [f64; 3]) {
    let n = s.len() as f64;
    let mx = s.iter().map(|w| f64::from(w[0])).sum::<f64>() / n;
    let my = s.iter().map(|w| f64::from(w[1])).sum::<f64>() / n;
    let mut c = [0.0; 3];
    for w in s {
        let (dx, dy) = (f64::from(w[0]) - mx, f64::from(w[1]) - my);
        c[0] += dx * dx / n;
        c[1] += dx * dy / n;
        c[2] += dy * dy / n;
    }
    ([mx, my], c)
}

#[test]
fn every_family_has_covariance_cov_identity() {
    let cov = 0.15_f32;
    let families = [
        NoiseDist::Gaussian { cov },
        NoiseDist::Laplace { cov },
        NoiseDist::Uniform { cov },
        NoiseDist::Mixture { cov },
        NoiseDist::Drift {
            cov,
            bias: [0.1, -0.05],
        },
    ];
    for d in families {
        let s = d.generate(100_000, 7).unwrap();
        assert_eq!(s.len(), 100_000);
        let (m, c) = moments(&s.samples);
        let want = d.mean();
        // Standard error of a mean is sqrt(0.15 / 1e5) = 0.0012; of a variance about
        // 0.15 * sqrt(2 / 1e5) = 0.0007 (more for Laplace's heavier tails).
        for k in 0..2 {
            assert!((m[k] - f64::from(want[k])).abs() < 0.006, "{d}: mean {m:?}");
        }
        assert!((c[0] - 0.15).abs() < 0.006, "{d}: var x {}", c[0]);
        assert!((c[2] - 0.15).abs() < 0.006, "{d}: var y {}", c[2]);
        assert!(c[1].abs() < 0.006, "{d}: cov xy {}", c[1]);
        assert!(s.samples.iter().flatten().all(|v| v.is_finite()));
    }
    let z = NoiseDist::Zero.generate(10, 1).unwrap();
    assert!(z.samples.iter().all(|w| *w == [0.0, 0.0]));
}

#[test]
fn family_shapes_differ_as_documented() {
    let cov = 0.15_f32;
    // Uniform is bounded by sqrt(3 cov).
    let a = (3.0 * cov).sqrt();
    let u = NoiseDist::Uniform { cov }.generate(20_000, 3).unwrap();
    assert!(u.samples.iter().flatten().all(|v| v.abs() <= a));
    // The mixture is bimodal along the diagonal: few samples near the centre there.
    let mix = NoiseDist::Mixture { cov }.generate(50_000, 3).unwrap();
    let along = |w: &[f32; 2]| (w[0] + w[1]) / 2f32.sqrt();
    let m = (0.8 * cov).sqrt();
    let near = |c: f32| {
        mix.samples
            .iter()
            .filter(|w| (along(w) - c).abs() < 0.05)
            .count()
    };
    assert!(near(0.0) * 3 < near(m), "{} vs {}", near(0.0), near(m));
    // Laplace: E[x^4] = 24 b^4 = 6 cov^2, so E[x^4] / var^2 = 6 (Gaussian: 3).
    let lap = NoiseDist::Laplace { cov }.generate(100_000, 5).unwrap();
    let k = lap
        .samples
        .iter()
        .map(|w| f64::from(w[0]).powi(4))
        .sum::<f64>()
        / 1e5;
    let kurt = k / (0.15 * 0.15);
    assert!((5.0..7.0).contains(&kurt), "kurtosis {kurt}");
}

#[test]
fn generation_is_reproducible() {
    let d = NoiseDist::Gaussian { cov: 0.15 };
    assert_eq!(d.generate(100, 42).unwrap(), d.generate(100, 42).unwrap());
    assert_ne!(d.generate(100, 42).unwrap(), d.generate(100, 43).unwrap());
}

#[test]
fn spec_parsing() {
    let ok = [
        ("gaussian:0.15", NoiseDist::Gaussian { cov: 0.15 }),
        ("laplace:0.15", NoiseDist::Laplace { cov: 0.15 }),
        ("uniform:0.3", NoiseDist::Uniform { cov: 0.3 }),
        ("Mixture:0.15", NoiseDist::Mixture { cov: 0.15 }),
        (
            "drift:0.15:0.1,0.0",
            NoiseDist::Drift {
                cov: 0.15,
                bias: [0.1, 0.0],
            },
        ),
        ("zero", NoiseDist::Zero),
    ];
    for (spec, want) in ok {
        let got: NoiseDist = spec.parse().unwrap();
        assert_eq!(got, want, "{spec}");
        // Display is the inverse of parsing.
        assert_eq!(got.to_string().parse::<NoiseDist>().unwrap(), got);
    }
    for bad in [
        "gaussian",
        "gaussian:x",
        "gaussian:-0.1",
        "gaussian:nan",
        "laplace:0.1:2",
        "drift:0.1",
        "drift:0.1:1",
        "drift:0.1:1,inf",
        "cauchy:1",
        "zero:1",
        "",
    ] {
        let e = bad.parse::<NoiseDist>().unwrap_err();
        assert!(matches!(e, NoiseError::InvalidSpec { .. }), "{bad}: {e:?}");
    }
}

#[test]
fn sources_sample_from_their_origin() {
    use rand::SeedableRng;
    let set = NoiseSamples {
        samples: vec![[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]],
    };
    let src = NoiseSource::Samples(set.clone());
    assert!(src.validate().is_ok());
    let mut rng = SimRng::seed_from_u64(1);
    let mut hits = [0usize; 3];
    for _ in 0..30_000 {
        let w = src.sample(&mut rng);
        let i = set.samples.iter().position(|s| *s == w).unwrap();
        hits[i] += 1;
    }
    assert!(
        hits.iter().all(|&h| (9_000..11_000).contains(&h)),
        "{hits:?}"
    );
    let empty = NoiseSource::Samples(NoiseSamples::default());
    assert!(matches!(
        empty.validate(),
        Err(NoiseError::InvalidParameter {
            name: "samples",
            value: 0.0
        })
    ));
    let nan = NoiseSource::Samples(NoiseSamples {
        samples: vec![[f32::NAN, 0.0]],
    });
    assert!(matches!(
        nan.validate(),
        Err(NoiseError::InvalidParameter { name: "samples", value }) if value.is_nan()
    ));
    assert!(matches!(
        NoiseSource::Dist(NoiseDist::Gaussian { cov: -1.0 }).validate(),
        Err(NoiseError::InvalidParameter {
            name: "cov",
            value: -1.0
        })
    ));
}
