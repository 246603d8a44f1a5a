//! Figures from the checked-in models and a synthetic training log: valid PNGs of exactly the
//! requested size, well-formed SVGs, rollouts that follow the simulator's rules, and errors
//! that name the file at fault.

mod common;

use common::{fixture, run, temp_dir, wdrq};

use std::path::Path;

use policy_core::network::Network;
use policy_core::scene::{Point, Region, Scene};
use trainer::env::EnvError;
use trainer::model_file::load_network;
use trainer::noise::{NoiseDist, NoiseSource};
use trainer::plot::policy_data::{greedy_actions, rollouts};
use trainer::plot::{
    policy_figure, read_curves_dir, training_curves, ImageSize, NamedLog, PlotError, PlotModel,
    PolicyFigureOptions, RolloutSpec,
};
use trainer::train::{LipschitzState, TrainLog};

fn model_bytes(name: &str) -> Vec<u8> {
    std::fs::read(fixture(name)).unwrap()
}

fn paper_scene() -> Scene<2> {
    trainer::scene_file::load_scene2(fixture("scenes/paper.toml"))
        .unwrap()
        .0
}

/// Decodes the whole PNG and returns its size and the number of distinct colours.
fn check_png(path: &Path) -> (u32, u32, usize) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let colours: std::collections::HashSet<&[u8]> =
        buf[..info.buffer_size()].chunks_exact(3).collect();
    (info.width, info.height, colours.len())
}

/// Parses the SVG and returns its `width`/`height` attributes and all its text.
fn check_svg(path: &Path) -> (u32, u32, String) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.trim_start().starts_with("<svg"), "{}", &text[..60]);
    let doc = roxmltree::Document::parse(&text).unwrap();
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    assert!(root.children().filter(|n| n.is_element()).count() > 100);
    let attr = |name| root.attribute(name).unwrap().parse::<u32>().unwrap();
    let words: Vec<&str> = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text())
        .collect();
    (attr("width"), attr("height"), words.join("\n"))
}

fn options(width: u32, height: u32) -> PolicyFigureOptions {
    PolicyFigureOptions {
        size: ImageSize::new(width, height),
        arrow_cells: 12,
        heat_cells: 30,
        ..PolicyFigureOptions::default()
    }
}

#[test]
fn policy_figure_of_two_fixture_models_is_a_valid_png_and_svg_of_the_requested_size() {
    let dqn = model_bytes("dqn-f32.wdrq");
    let placeholder = model_bytes("placeholder-f32.wdrq");
    let (a, b) = (
        load_network(&dqn).unwrap(),
        load_network(&placeholder).unwrap(),
    );
    let qa = |s: &[f32; 8]| a.q_values(s);
    let qb = |s: &[f32; 8]| b.q_values(s);
    let models = [
        PlotModel {
            label: "DQN",
            q: &qa,
        },
        PlotModel {
            label: "DRDQN",
            q: &qb,
        },
    ];
    let dir = temp_dir("two");
    let out = dir.join("fig.png");
    let files = policy_figure(&paper_scene(), &models, &options(700, 1000), &out).unwrap();
    assert_eq!(files.png, out);
    assert_eq!(files.svg, dir.join("fig.svg"));
    let (w, h, colours) = check_png(&files.png);
    assert_eq!((w, h), (700, 1000));
    // Heatmap, obstacles, goal, arrows and translucent paths: far more than a blank page.
    assert!(colours > 200, "only {colours} colours");
    let (sw, sh, text) = check_svg(&files.svg);
    assert_eq!((sw, sh), (700, 1000));
    for needle in [
        "DQN: greedy action",
        "DRDQN: max_a Q(s, a)",
        "DQN: 20 noisy rollouts",
        "x [m]",
        "y [m]",
        "start",
        "reached: ",
    ] {
        assert!(text.contains(needle), "no {needle:?} in the SVG text");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fixed_point_models_and_a_stitched_scene_plot_too() {
    let bytes = model_bytes("dqn-i8.wdrq");
    let net = load_network(&bytes).unwrap();
    assert!(matches!(net, Network::Int8(..)));
    let q = |s: &[f32; 8]| net.q_values(s);
    let scene = trainer::scene_file::load_scene2(fixture("scenes/stitched.json"))
        .unwrap()
        .0;
    let dir = temp_dir("i8");
    let files = policy_figure(
        &scene,
        &[PlotModel {
            label: "DQN int8",
            q: &q,
        }],
        &options(400, 900),
        &dir.join("i8.png"),
    )
    .unwrap();
    assert_eq!(check_png(&files.png).0, 400);
    assert_eq!(check_svg(&files.svg).1, 900);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rollouts_follow_the_evaluation_rules_and_share_noise_across_models() {
    let bytes = model_bytes("dqn-f32.wdrq");
    let net = load_network(&bytes).unwrap();
    let q = |s: &[f32; 8]| net.q_values(s);
    let scene = paper_scene();
    let spec = RolloutSpec {
        start: Point::new(-8.0, 8.0),
        count: 25,
        noise: NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 }),
        dynamics: Default::default(),
        reward: Default::default(),
        max_steps: 50,
        seed: 3,
    };
    let runs = rollouts(&scene, &q, &spec).unwrap();
    assert_eq!(runs.len(), 25);
    assert_eq!(
        runs,
        rollouts(&scene, &q, &spec).unwrap(),
        "not deterministic"
    );
    for r in &runs {
        assert_eq!(r.path[0], spec.start);
        let (last, before) = r.path.split_last().unwrap();
        assert!(before.iter().all(|p| scene.classify(p) == Region::Free));
        assert_eq!(scene.classify(last), r.end);
        if r.end == Region::Free {
            assert_eq!(r.path.len(), spec.max_steps + 1);
        }
    }
    // The trained DQN reaches the goal from this corner (the fixture's README figures).
    assert!(runs.iter().filter(|r| r.end == Region::Goal).count() >= 20);
    // A policy that always takes action 0 (+x) sees the same noise: its first step is the
    // start plus (1, 0) plus the same draw as any other model's first step.
    let east = |_: &[f32; 8]| [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let east_runs = rollouts(&scene, &east, &spec).unwrap();
    let west = |_: &[f32; 8]| [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
    let west_runs = rollouts(&scene, &west, &spec).unwrap();
    for (e, w) in east_runs.iter().zip(&west_runs) {
        let d = e.path[1] - w.path[1];
        assert!((d.x - 2.0).abs() < 1e-5 && d.y.abs() < 1e-5, "{d:?}");
    }
    // Greedy actions leave out terminal cells and use the movement actions only.
    let arrows = greedy_actions(&scene, &q, 20);
    assert!(arrows
        .iter()
        .all(|(p, a)| *a < 8 && scene.classify(p) == Region::Free));
    assert!(arrows.len() > 300 && arrows.len() < 400);
}

#[test]
fn rollouts_report_a_bad_start_and_noise() {
    let zero = |_: &[f32; 8]| [0.0; 9];
    let spec = RolloutSpec {
        start: Point::new(f32::NAN, 0.0),
        count: 3,
        noise: NoiseSource::Dist(NoiseDist::Zero),
        dynamics: Default::default(),
        reward: Default::default(),
        max_steps: 50,
        seed: 0,
    };
    assert!(matches!(
        rollouts(&paper_scene(), &zero, &spec),
        Err(EnvError::NonFinite { .. })
    ));
    let bad_noise = RolloutSpec {
        start: Point::new(0.0, -8.0),
        noise: NoiseSource::Dist(NoiseDist::Gaussian { cov: -1.0 }),
        ..spec
    };
    assert!(matches!(
        rollouts(&paper_scene(), &zero, &bad_noise),
        Err(EnvError::Noise(m)) if m.contains("cov")
    ));
}

fn synthetic_log(with_syncs: bool) -> TrainLog {
    let mut log = TrainLog::default();
    for k in 0..40_u64 {
        let step = k * 250;
        log.record_episode(step, -20.0 + k as f32 * 0.5, k % 3 == 0);
        // The loss is NaN before learning starts, as the trainer logs it.
        let loss = if k < 4 {
            f64::NAN
        } else {
            1.0 / (k as f64 * k as f64)
        };
        log.record_loss(step, loss, (1.0 - k as f32 / 40.0).max(0.1));
        if with_syncs && k % 5 == 0 {
            log.syncs.push(LipschitzState {
                step,
                method: "lipsdp-layer".into(),
                l_r: 5.0,
                k: vec![1.0 + k as f64 * 0.01; 8],
                k_max: 1.0 + k as f64 * 0.01,
                l_h: 5.0 + 0.99 * (1.0 + k as f64 * 0.01),
                epsilon: 0.067,
                transport: 0.01,
                penalty: 0.077 * (5.0 + 0.99 * (1.0 + k as f64 * 0.01)),
            });
        }
    }
    log
}

#[test]
fn training_curves_of_dqn_drdqn_and_empty_runs_render() {
    let drdqn = synthetic_log(true);
    let dqn = synthetic_log(false);
    let empty = TrainLog::default();
    let dir = temp_dir("curves");
    let runs = [
        NamedLog {
            label: "DQN",
            log: &dqn,
        },
        NamedLog {
            label: "DRDQN",
            log: &drdqn,
        },
        NamedLog {
            label: "empty",
            log: &empty,
        },
    ];
    let files = training_curves(&runs, ImageSize::new(900, 1000), &dir.join("c.png")).unwrap();
    let (w, h, colours) = check_png(&files.png);
    assert_eq!((w, h), (900, 1000));
    assert!(colours > 20);
    let (_, _, text) = check_svg(&files.svg);
    for needle in [
        "Episode return",
        "Goal rate",
        "TD loss (log scale)",
        "DRDQN L_h",
        "DRDQN max K_a",
        "DRDQN L_r",
        "DR penalty eps * L_h",
        "environment step",
    ] {
        assert!(text.contains(needle), "no {needle:?} in the SVG text");
    }
    // The DQN run logged no Lipschitz syncs: every Lipschitz series is DRDQN's, none DQN's
    // (whose label is a suffix of DRDQN's, so count the two).
    for series in ["L_h", "max K_a", "L_r", "eps*L_h"] {
        let dqn = text.matches(&format!("DQN {series}")).count();
        let drdqn = text.matches(&format!("DRDQN {series}")).count();
        assert_eq!(dqn, drdqn, "a DQN {series:?} series in the SVG text");
    }

    // Only DQN runs and an empty log: the Lipschitz panels say why they are empty.
    let only = [NamedLog {
        label: "DQN",
        log: &empty,
    }];
    let files = training_curves(&only, ImageSize::new(600, 600), &dir.join("e.png")).unwrap();
    assert_eq!(check_png(&files.png).0, 600);
    assert!(check_svg(&files.svg).2.contains("no Lipschitz syncs"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn curves_csv_round_trip_and_bad_csv_names_file_and_line() {
    let log = synthetic_log(true);
    let dir = temp_dir("csv");
    for (name, text) in log.to_csv() {
        std::fs::write(dir.join(name), text).unwrap();
    }
    let back = read_curves_dir(&dir).unwrap();
    // NaN losses make `==` false, so compare what the trainer would write.
    assert_eq!(back.to_csv(), log.to_csv());
    assert_eq!(back.syncs.len(), 8);

    std::fs::write(
        dir.join("loss.csv"),
        "step,loss,epsilon\n1000,0.5,0.7\n2000,oops,0.6\n",
    )
    .unwrap();
    let e = read_curves_dir(&dir).unwrap_err();
    assert!(matches!(e, PlotError::Csv { line: 3, .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains("loss.csv:3") && msg.contains("oops"), "{msg}");

    let missing = read_curves_dir(&dir.join("nope")).unwrap_err();
    assert!(missing.to_string().contains("episodes.csv"), "{missing}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_figure_requests_are_errors_not_panics() {
    let zero = |_: &[f32; 8]| [0.0; 9];
    let nan = |_: &[f32; 8]| [f32::NAN; 9];
    let dir = temp_dir("bad");
    let scene = paper_scene();
    let m = |q| [PlotModel { label: "m", q }];
    let err = |r: Result<_, PlotError>| r.unwrap_err().to_string();

    assert!(err(policy_figure(
        &scene,
        &[],
        &options(400, 400),
        &dir.join("a.png")
    ))
    .contains("nothing to plot"));
    assert!(err(policy_figure(
        &scene,
        &m(&zero),
        &options(50, 400),
        &dir.join("a.png")
    ))
    .contains("size"));
    assert!(err(policy_figure(
        &scene,
        &m(&zero),
        &options(400, 400),
        &dir.join("a.svg")
    ))
    .contains(".png"));
    let mut far = options(400, 400);
    far.start = Point::new(f32::INFINITY, 0.0);
    assert!(err(policy_figure(&scene, &m(&zero), &far, &dir.join("a.png"))).contains("start"));
    // A file where a directory should be: the error names the path.
    std::fs::write(dir.join("file"), "x").unwrap();
    let blocked = dir.join("file").join("a.png");
    let blocked_dir = dir.join("file").display().to_string();
    assert!(err(policy_figure(
        &scene,
        &m(&zero),
        &options(400, 400),
        &blocked
    ))
    .contains(&blocked_dir));
    // A network that gives only NaN still makes a figure (a grey heatmap).
    let files = policy_figure(&scene, &m(&nan), &options(300, 600), &dir.join("nan.png")).unwrap();
    assert_eq!(check_png(&files.png).1, 600);
    // The smallest accepted size with two columns still renders.
    let two = [m(&zero)[0], m(&nan)[0]];
    policy_figure(&scene, &two, &options(120, 120), &dir.join("tiny.png")).unwrap();
    training_curves(
        &[NamedLog {
            label: "x",
            log: &TrainLog::default(),
        }],
        ImageSize::new(120, 120),
        &dir.join("tiny-curves.png"),
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn wdrq_plot_writes_png_and_svg_and_names_bad_files() {
    let dir = temp_dir("cli");
    let out = dir.join("figs").join("policy.png");
    let (ok, stdout, stderr) = run(wdrq()
        .arg("plot")
        .arg("--model")
        .arg(fixture("dqn-f32.wdrq"))
        .arg("--model")
        .arg(fixture("placeholder-f32.wdrq"))
        .args(["--label", "DQN", "--label", "placeholder"])
        .arg("--scene")
        .arg(fixture("scenes/paper.toml"))
        .arg("--out")
        .arg(&out)
        .args([
            "--start",
            "-8,8",
            "--rollouts",
            "20",
            "--noise",
            "gaussian:0.15",
        ])
        .args(["--size", "640x900", "--seed", "4"]));
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("policy.png") && stdout.contains("policy.svg"),
        "{stdout}"
    );
    assert_eq!(check_png(&out).0, 640);
    assert_eq!(check_svg(&out.with_extension("svg")).1, 900);

    let (ok, _, stderr) = run(wdrq()
        .args(["plot", "--model"])
        .arg(dir.join("missing.wdrq"))
        .arg("--out")
        .arg(dir.join("x.png")));
    assert!(!ok);
    assert!(stderr.contains("missing.wdrq"), "{stderr}");

    let scene = dir.join("broken.toml");
    std::fs::write(&scene, "[goal]\ncenter = [6.0, 5.0]\nradius = -2.0\n").unwrap();
    let (ok, _, stderr) = run(wdrq()
        .arg("plot")
        .arg("--model")
        .arg(fixture("dqn-f32.wdrq"))
        .arg("--scene")
        .arg(&scene)
        .arg("--out")
        .arg(dir.join("x.png")));
    assert!(!ok);
    assert!(stderr.contains("broken.toml"), "{stderr}");

    let (ok, _, stderr) = run(wdrq()
        .arg("plot")
        .arg("--model")
        .arg(fixture("dqn-f32.wdrq"))
        .args(["--size", "10by10", "--out"])
        .arg(dir.join("x.png")));
    assert!(!ok);
    assert!(stderr.contains("10by10"), "{stderr}");

    // Curves from a `.curves` directory as `wdrq train` writes it.
    let curves = dir.join("run.curves");
    std::fs::create_dir_all(&curves).unwrap();
    for (name, text) in synthetic_log(true).to_csv() {
        std::fs::write(curves.join(name), text).unwrap();
    }
    let (ok, _, stderr) = run(wdrq()
        .arg("plot-curves")
        .arg("--curves")
        .arg(dir.join("run.wdrq"))
        .args(["--label", "DRDQN", "--size", "800x900", "--out"])
        .arg(dir.join("curves.png")));
    assert!(ok, "{stderr}");
    assert_eq!(check_png(&dir.join("curves.png")).1, 900);

    // A fitted-recipe run's `.curves` (validation.csv) gets the validation figure.
    let fitted = dir.join("fitted.curves");
    std::fs::create_dir_all(&fitted).unwrap();
    let mut log = trainer::fitted::FittedLog::default();
    for (k, net) in [
        (250u64, "online"),
        (250, "target"),
        (500, "online"),
        (500, "target"),
    ] {
        log.validations.push(trainer::fitted::ValidationRecord {
            step: k,
            seconds: k as f64 / 12.0,
            net: net.into(),
            reached: 0.5 + k as f64 / 2000.0,
            collided: 0.05 - k as f64 / 20000.0,
            wandered: 0.45 - k as f64 / 2000.0 + k as f64 / 20000.0,
            score: 0.0,
        });
    }
    for (name, text) in log.to_csv() {
        std::fs::write(fitted.join(name), text).unwrap();
    }
    let back = trainer::plot::read_validation_dir(&fitted).unwrap();
    assert_eq!(back.len(), 4);
    assert_eq!(back[2].net, "online");
    let (ok, _, stderr) = run(wdrq()
        .arg("plot-curves")
        .arg("--curves")
        .arg(&fitted)
        .args(["--size", "700x600", "--out"])
        .arg(dir.join("validation.png")));
    assert!(ok, "{stderr}");
    assert_eq!(check_png(&dir.join("validation.png")).1, 600);
    let _ = std::fs::remove_dir_all(&dir);
}
