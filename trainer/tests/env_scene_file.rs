//! Scene files: fixtures, TOML/JSON round trips and located errors.

use nalgebra::Matrix2;
use policy_core::dynamics::Dynamics;
use policy_core::scene::{Obstacle, Scene, SceneError};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use trainer::scene_file::{self, Format, SceneFile, SceneFileError};

static COUNTER: AtomicUsize = AtomicUsize::new(0);

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/scenes")
        .join(name)
}

fn temp(ext: &str, text: &str) -> PathBuf {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = format!("wdrq-env-scene-{}-{n}.{ext}", std::process::id());
    let path = std::env::temp_dir().join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn toml_err(text: &str) -> SceneFileError {
    scene_file::parse(text, Format::Toml, Path::new("s.toml")).unwrap_err()
}

fn json_err(text: &str) -> SceneFileError {
    scene_file::parse(text, Format::Json, Path::new("s.json")).unwrap_err()
}

const PAPER: &str = r#"
[bounds]
lo = [-10, -10]
hi = [10, 10]

[goal]
center = [6.0, 5.0]
radius = 2.0

[[obstacles]]
circle = { center = [-3.5, 0.0], radius = 2.0 }

[[obstacles]]
circle = { center = [3.5, 0.0], radius = 2.0 }
"#;

#[test]
fn paper_fixture_is_the_paper_scene() {
    let (scene, dynamics) = scene_file::load_scene2(fixture("paper.toml")).unwrap();
    assert_eq!(scene, Scene::paper_default());
    assert_eq!(dynamics, Dynamics::default());
    // Integers are accepted for floats, and A/B default to the identity.
    let f = scene_file::parse(PAPER, Format::Toml, Path::new("x")).unwrap();
    assert_eq!(f.dynamics(), Dynamics::default());
    assert_eq!(f.min_separation, 0.0);
}

#[test]
fn stitched_fixture_loads() {
    let f = scene_file::load_file(fixture("stitched.json")).unwrap();
    assert_eq!(f.min_separation, 0.5);
    let (scene, _) = scene_file::load_scene2(fixture("stitched.json")).unwrap();
    let Obstacle::Stitched(pieces) = &scene.obstacles[0] else {
        panic!("first obstacle should be stitched");
    };
    assert_eq!(pieces.len(), 3);
    assert!(scene.validate(0.5).is_ok());
}

#[test]
fn round_trips_through_toml_and_json() {
    let (spec, _) = scene_file::load(fixture("stitched.json")).unwrap();
    let dynamics = Dynamics {
        a: Matrix2::new(1.0, 0.1, 0.0, 0.9),
        b: Matrix2::new(0.5, 0.0, 0.25, 1.0),
    };
    let file = SceneFile::from_spec(&spec, &dynamics, 0.25);
    let toml_path = temp("toml", &toml::to_string_pretty(&file).unwrap());
    let json_path = temp("json", &serde_json::to_string_pretty(&file).unwrap());
    for p in [&toml_path, &json_path] {
        let (spec2, dyn2) = scene_file::load(p).unwrap();
        assert_eq!(spec2, spec, "{}", p.display());
        assert_eq!(dyn2, dynamics);
        assert_eq!(scene_file::load_file(p).unwrap(), file);
        std::fs::remove_file(p).unwrap();
    }
    // Row-major: a = [[1, 0.1], [0, 0.9]] puts 0.1 in row 0, column 1.
    assert_eq!(file.a, [[1.0, 0.1], [0.0, 0.9]]);
}

#[test]
fn per_value_errors_carry_line_and_field() {
    let bad_radius = PAPER.replace("[3.5, 0.0], radius = 2.0", "[3.5, 0.0], radius = -1.0");
    match toml_err(&bad_radius) {
        SceneFileError::Parse {
            line, field, file, ..
        } => {
            assert_eq!(line, Some(14));
            assert_eq!(field, "obstacles[1].circle.radius");
            assert_eq!(file, Path::new("s.toml"));
        }
        e => panic!("unexpected {e:?}"),
    }
    let nan = PAPER.replace("center = [6.0, 5.0]", "center = [nan, 5.0]");
    let e = toml_err(&nan);
    assert!(
        matches!(&e, SceneFileError::Parse { line: Some(7), field, .. } if field == "goal.center[0]"),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("s.toml") && msg.contains("line 7") && msg.contains("goal.center"),
        "{msg}"
    );
    let unknown = PAPER.replace("radius = 2.0\n\n[[", "radius = 2.0\ncolor = 1\n\n[[");
    let e = toml_err(&unknown);
    assert!(
        matches!(&e, SceneFileError::Parse { line: Some(9), .. }),
        "{e:?}"
    );
    let inverted = PAPER.replace("hi = [10, 10]", "hi = [10, -20]");
    let e = toml_err(&inverted);
    assert!(
        matches!(&e, SceneFileError::Parse { field, .. } if field == "bounds"),
        "{e:?}"
    );
    let odd_q = r#"{"bounds": {"lo": [-10, -10], "hi": [10, 10]},
 "goal": {"center": [6, 5], "radius": 2},
 "obstacles": [
   {"stitched": [{"center": [0, 0], "half_extent": 1, "q": 8},
                 {"center": [1, 0], "half_extent": 1,
                  "q": 3}]}]}"#;
    match json_err(odd_q) {
        SceneFileError::Parse { line, field, .. } => {
            assert_eq!(line, Some(6));
            assert_eq!(field, "obstacles[0].stitched[1].q");
        }
        e => panic!("unexpected {e:?}"),
    }
    let e = json_err("{\"bounds\": {\"lo\": [-10, -10], \"hi\": [10, 10]},\n\"goal\": 3}");
    assert!(
        matches!(&e, SceneFileError::Parse { line: Some(2), field, .. } if field == "goal"),
        "{e:?}"
    );
    let too_many = PAPER.replace(
        "circle = { center = [3.5, 0.0], radius = 2.0 }",
        "stitched = [{ center = [0, 0], half_extent = 1, q = 2 }, \
         { center = [0, 0], half_extent = 1, q = 2 }, { center = [0, 0], half_extent = 1, q = 2 }, \
         { center = [0, 0], half_extent = 1, q = 2 }, { center = [0, 0], half_extent = 1, q = 2 }]",
    );
    let e = toml_err(&too_many);
    assert!(e.to_string().contains("found 5"), "{e}");
    let syntax = json_err("{\n\"bounds\": {\"lo\": [-10, -10],\n\"hi\": [10, 10]\n");
    assert!(matches!(
        syntax,
        SceneFileError::Parse { line: Some(_), .. }
    ));
    let e = toml_err("[bounds\n");
    assert!(
        matches!(e, SceneFileError::Parse { line: Some(1), .. }),
        "{e:?}"
    );
}

#[test]
fn cross_field_errors_use_policy_core_validation() {
    let outside = PAPER.replace("center = [6.0, 5.0]", "center = [16.0, 5.0]");
    match toml_err(&outside) {
        SceneFileError::Scene {
            line,
            field,
            source,
            ..
        } => {
            assert_eq!(source, SceneError::GoalOutOfBounds);
            assert_eq!(field, "goal.center");
            assert_eq!(line, Some(7));
        }
        e => panic!("unexpected {e:?}"),
    }
    // A map too large for the normalisation is the bounds' fault: the error points there,
    // not at the obstacles after them.
    let huge = PAPER.replace("hi = [10, 10]", "hi = [1e30, 10]");
    match toml_err(&huge) {
        SceneFileError::Scene {
            line,
            field,
            source,
            ..
        } => {
            assert!(
                matches!(source, SceneError::MapTooLarge { .. }),
                "{source:?}"
            );
            assert_eq!(field, "bounds");
            assert_eq!(line, Some(2));
        }
        e => panic!("unexpected {e:?}"),
    }
    let separated = format!("min_separation = 2.0\n{PAPER}");
    match toml_err(&separated) {
        SceneFileError::Scene {
            line,
            field,
            source,
            ..
        } => {
            assert!(matches!(
                source,
                SceneError::SeparationViolated { obstacle: 1, .. }
            ));
            assert_eq!(field, "obstacles[1].circle");
            assert_eq!(line, Some(15));
        }
        e => panic!("unexpected {e:?}"),
    }
    let json = r#"{"bounds": {"lo": [-10, -10], "hi": [10, 10]},
        "goal": {"center": [3.5, 0], "radius": 2},
        "obstacles": [{"circle": {"center": [3.5, 0], "radius": 2}}]}"#;
    let e = json_err(json);
    assert!(
        matches!(&e, SceneFileError::Scene { field, line: None, .. } if field == "obstacles[0].circle"),
        "{e:?}"
    );
    assert!(e.to_string().contains("s.json"), "{e}");
}

#[test]
fn obstacle_count_must_match_the_network() {
    let three = format!("{PAPER}\n[[obstacles]]\ncircle = {{ center = [-6, -6], radius = 1 }}\n");
    let path = temp("toml", &three);
    let (spec, _) = scene_file::load(&path).unwrap();
    assert_eq!(spec.obstacles.len(), 3);
    let e = scene_file::load_scene2(&path).unwrap_err();
    assert!(matches!(
        e,
        SceneFileError::ObstacleCount {
            expected: 2,
            found: 3,
            ..
        }
    ));
    assert!(e.to_string().contains("exactly 2"), "{e}");
    std::fs::remove_file(&path).unwrap();
    let missing = std::env::temp_dir().join("wdrq-env-scene-missing.toml");
    assert!(matches!(
        scene_file::load(missing),
        Err(SceneFileError::Io { .. })
    ));
}

#[test]
fn format_detection() {
    assert_eq!(Format::detect(Path::new("a.JSON"), ""), Format::Json);
    assert_eq!(Format::detect(Path::new("a.toml"), "{"), Format::Toml);
    assert_eq!(Format::detect(Path::new("a"), "  {\"x\": 1}"), Format::Json);
    assert_eq!(
        Format::detect(Path::new("a.scene"), "[bounds]"),
        Format::Toml
    );
}

#[test]
#[ignore = "prints sample messages for manual review"]
fn show_messages() {
    let bad_radius = PAPER.replace("[3.5, 0.0], radius = 2.0", "[3.5, 0.0], radius = -1.0");
    println!("{}", toml_err(&bad_radius));
    println!("{}", toml_err(&format!("min_separation = 2.0\n{PAPER}")));
    println!(
        "{}",
        toml_err(&PAPER.replace("hi = [10, 10]", "hi = [10, -20]"))
    );
    println!(
        "{}",
        json_err("{\"bounds\": {\"lo\": [-10, -10], \"hi\": [10, 10]},\n\"goal\": 3}")
    );
    println!("{}", toml_err("[bounds\n"));
}
