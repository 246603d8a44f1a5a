//! The value-iteration oracle: convergence, terminal handling, policy quality, the
//! flat-cost effect, compare() bookkeeping and input validation. Coarse grids keep it fast.

mod common;

use common::{run, wdrq};
use policy_core::dynamics::Dynamics;
use policy_core::reward::RewardParams;
use policy_core::scene::{Disk, Obstacle, Point, Region, Scene};
use trainer::env::{evaluate_with, EvalConfig, RandomPolicy, SceneGenerator};
use trainer::noise::{NoiseDist, NoiseSource};
use trainer::oracle::{
    compare, flat_cost_table, solve, CompareConfig, OracleConfig, OracleError, Policy,
};

fn gaussian(cov: f32) -> NoiseSource {
    NoiseSource::Dist(NoiseDist::Gaussian { cov })
}

fn coarse(grid: f32, samples: usize) -> OracleConfig {
    OracleConfig {
        grid,
        samples,
        ..OracleConfig::default()
    }
}

/// Obstacles tucked into the lower corners, goal in the upper half: nothing in the way.
fn open_scene() -> Scene<2> {
    let disk = |x, y| {
        Obstacle::Circle(Disk {
            center: Point::new(x, y),
            radius: 2.0,
        })
    };
    Scene {
        goal: Disk {
            center: Point::new(0.0, 4.0),
            radius: 2.0,
        },
        obstacles: [disk(-8.0, -8.0), disk(8.0, -8.0)],
        ..Scene::paper_default()
    }
}

fn paper() -> (Scene<2>, Dynamics, RewardParams) {
    (
        Scene::paper_default(),
        Dynamics::default(),
        RewardParams::paper(),
    )
}

#[test]
fn value_iteration_converges_within_tolerance() {
    let (scene, dynamics, reward) = paper();
    let config = coarse(0.5, 16);
    let sol = solve(&scene, &dynamics, &reward, &gaussian(0.15), &config).unwrap();
    let r = sol.report();
    assert!(r.converged, "{r:?}");
    assert!(r.residual < config.tolerance);
    assert!(r.iterations > 1 && r.iterations < config.max_iterations);
    assert_eq!(r.nodes, sol.grid().nx * sol.grid().ny);
    // 41 x 41 map nodes plus the padding ring.
    assert_eq!((sol.grid().nx, sol.grid().ny), (43, 43));
    assert!(r.free_nodes > 1000 && r.free_nodes < 41 * 41);
    // Every value is bounded by one goal reward and one collision per episode.
    for j in 0..sol.grid().ny {
        for i in 0..sol.grid().nx {
            if let Some(v) = sol.node_value(i, j) {
                assert!(
                    v.is_finite() && (-1.1..=1.1).contains(&v),
                    "V({i},{j}) = {v}"
                );
            }
        }
    }
    // One step from the goal is worth more than the far corner.
    assert!(sol.value(&Point::new(6.0, 2.5)) > sol.value(&Point::new(-9.0, -9.0)));
}

#[test]
fn terminal_positions_carry_no_value_and_do_not_leak() {
    let (scene, dynamics, reward) = paper();
    let sol = solve(
        &scene,
        &dynamics,
        &reward,
        &gaussian(0.15),
        &coarse(0.5, 16),
    )
    .unwrap();
    let grid = *sol.grid();
    for p in [
        Point::new(6.0, 5.0),  // goal
        Point::new(3.5, 0.0),  // obstacle
        Point::new(10.5, 0.0), // outside the map
        Point::new(f32::NAN, 0.0),
    ] {
        assert_eq!(sol.value(&p), 0.0, "{p:?}");
        assert_eq!(sol.action(&p), policy_core::actions::NULL_ACTION);
    }
    // Terminal nodes report no value.
    let [gx, gy] = grid.coords(&Point::new(6.0, 5.0));
    assert_eq!(
        sol.node_value(gx.round() as usize, gy.round() as usize),
        None
    );
    // Free points in cells with terminal corners (just outside the goal, an obstacle and
    // the border) interpolate only their free corners: the value lies within their range.
    let mut checked = 0;
    for p in [
        Point::new(6.0, 2.9),
        Point::new(8.1, 5.1),
        Point::new(5.6, 0.3),
        Point::new(-1.4, 0.2),
        Point::new(9.9, -9.9),
    ] {
        assert_eq!(scene.classify(&p), Region::Free);
        let [gx, gy] = grid.coords(&p);
        let (i, j, _, _) = grid.cell(gx, gy);
        let corners: Vec<Option<f32>> = [(i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)]
            .iter()
            .map(|&(a, b)| sol.node_value(a, b))
            .collect();
        let free: Vec<f32> = corners.iter().flatten().copied().collect();
        assert!(!free.is_empty());
        if free.len() < 4 {
            checked += 1;
        }
        let (lo, hi) = free
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        let v = sol.value(&p);
        assert!(
            v >= lo - 1e-6 && v <= hi + 1e-6,
            "{p:?}: {v} not in [{lo}, {hi}]"
        );
    }
    assert!(
        checked >= 3,
        "the probes should straddle terminal boundaries"
    );
}

#[test]
fn open_scene_low_noise_reaches_the_goal() {
    let scene = open_scene();
    let noise = gaussian(0.01);
    let sol = solve(
        &scene,
        &Dynamics::default(),
        &RewardParams::paper(),
        &noise,
        &coarse(0.5, 16),
    )
    .unwrap();
    let report = evaluate_with(
        &sol.policy(),
        &EvalConfig::new(300, 3),
        &SceneGenerator::Fixed(scene),
        &noise,
        &RewardParams::paper(),
        &Dynamics::default(),
    )
    .unwrap();
    assert!(report.reached >= 0.98, "{report:?}");
    assert_eq!(report.wandered_count, 0, "{report:?}");
}

#[test]
fn larger_flat_cost_never_reaches_more_often() {
    let (scene, dynamics, reward) = paper();
    let rows = flat_cost_table(
        &[0.0, 0.335, 2.0],
        &scene,
        &gaussian(0.15),
        &reward,
        &dynamics,
        &coarse(0.5, 16),
        &EvalConfig::new(400, 5),
    )
    .unwrap();
    let reached: Vec<f64> = rows.iter().map(|r| r.outcome.reached).collect();
    assert!(reached.windows(2).all(|w| w[0] >= w[1]), "{reached:?}");
    // Paying per step makes crashing early attractive: most episodes collide at cost 2.
    assert!(reached[0] > 0.9 && reached[2] < 0.5, "{reached:?}");
    for r in &rows {
        let o = r.outcome;
        assert!((o.reached + o.collided + o.wandered - 1.0).abs() < 1e-9);
        assert!(r.solve.converged);
    }
}

#[test]
fn oracle_beats_a_random_policy_and_matches_itself() {
    let (scene, dynamics, reward) = paper();
    let noise = gaussian(0.15);
    let mut config = CompareConfig::new(1, 200, 11);
    config.oracle = coarse(0.5, 16);
    // The same solve compare() does internally (same scene, settings and sample seed).
    let sol = solve(&scene, &dynamics, &reward, &noise, &config.oracle).unwrap();
    let itself = sol.policy();
    let random = RandomPolicy::new(4);
    let random = |s: &[f32; 8]| random.act(s);
    let policies: [(&str, &Policy<'_>); 2] = [("oracle-copy", &itself), ("random", &random)];
    let generator = SceneGenerator::Fixed(scene);
    let report = compare(&policies, &generator, &noise, &reward, &dynamics, &config).unwrap();
    assert_eq!(report.policies[0].outcome, report.oracle);
    assert_eq!(report.policies[0].gap, 0.0);
    let random = &report.policies[1];
    assert!(random.gap > 0.5, "{report:?}");
    assert!(report.oracle.reward_mean > random.outcome.reward_mean);
    assert_eq!(report.oracle.episodes, 200);
}

#[test]
fn compare_over_generated_scenes_is_deterministic() {
    let noise = gaussian(0.15);
    let mut config = CompareConfig::new(3, 20, 2);
    config.oracle = coarse(1.0, 8);
    let random = RandomPolicy::new(1);
    let random = |s: &[f32; 8]| random.act(s);
    let policies: [(&str, &Policy<'_>); 1] = [("random", &random)];
    let run = || {
        compare(
            &policies,
            &SceneGenerator::Authors,
            &noise,
            &RewardParams::paper(),
            &Dynamics::default(),
            &config,
        )
        .unwrap()
    };
    let (a, b) = (run(), run());
    assert_eq!((a.oracle, &a.policies), (b.oracle, &b.policies));
    assert_eq!(a.iterations_mean, b.iterations_mean);
    assert_eq!(a.oracle.episodes, 60);
    assert!(a.oracle.reached > a.policies[0].outcome.reached, "{a:?}");
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let (scene, dynamics, reward) = paper();
    let noise = gaussian(0.15);
    let name_of = |c: OracleConfig| match solve(&scene, &dynamics, &reward, &noise, &c) {
        Err(OracleError::InvalidConfig { name, .. }) => name,
        other => panic!("{c:?} gave {other:?}"),
    };
    let base = coarse(1.0, 8);
    for h in [0.0, -0.1, f32::NAN, f32::INFINITY] {
        assert_eq!(name_of(OracleConfig { grid: h, ..base }), "grid");
    }
    assert_eq!(name_of(OracleConfig { samples: 0, ..base }), "samples");
    assert_eq!(name_of(OracleConfig { gamma: 1.0, ..base }), "gamma");
    assert_eq!(
        name_of(OracleConfig {
            tolerance: 0.0,
            ..base
        }),
        "tolerance"
    );
    let c = OracleConfig {
        max_iterations: 0,
        ..base
    };
    assert_eq!(name_of(c), "max_iterations");
    let tiny = OracleConfig { grid: 1e-3, ..base };
    let err = solve(&scene, &dynamics, &reward, &noise, &tiny).unwrap_err();
    assert!(matches!(err, OracleError::GridTooLarge { .. }), "{err:?}");
    assert!(err.to_string().contains("coarser grid"), "{err}");
    let bad_noise = NoiseSource::Dist(NoiseDist::Gaussian { cov: -1.0 });
    let err = solve(&scene, &dynamics, &reward, &bad_noise, &base).unwrap_err();
    assert!(matches!(err, OracleError::Noise(_)), "{err:?}");
    let mut bad_scene = scene.clone();
    bad_scene.goal.radius = -1.0;
    let err = solve(&bad_scene, &dynamics, &reward, &noise, &base).unwrap_err();
    assert!(matches!(err, OracleError::Scene(_)), "{err:?}");
    for (scenes, episodes, name) in [(0, 5, "scenes"), (2, 0, "episodes_per_scene")] {
        let mut config = CompareConfig::new(scenes, episodes, 0);
        config.oracle = base;
        let err = compare(
            &[],
            &SceneGenerator::Authors,
            &noise,
            &reward,
            &dynamics,
            &config,
        )
        .unwrap_err();
        assert!(
            matches!(err, OracleError::InvalidConfig { name: n, .. } if n == name),
            "{err:?}"
        );
    }
    let err = flat_cost_table(
        &[],
        &scene,
        &noise,
        &reward,
        &dynamics,
        &base,
        &EvalConfig::new(10, 0),
    )
    .unwrap_err();
    assert!(matches!(
        err,
        OracleError::InvalidConfig { name: "costs", .. }
    ));
}

#[test]
fn cli_flat_cost_and_compare() {
    let (ok, out, err) = run(wdrq().args([
        "oracle",
        "flat-cost",
        "--grid",
        "1",
        "--samples",
        "8",
        "--episodes",
        "50",
        "--costs",
        "0,2",
        "--json",
    ]));
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[1]["flat_cost"].as_f64(), Some(2.0));
    let (ok, out, err) = run(wdrq().args([
        "oracle",
        "flat-cost",
        "--grid",
        "1",
        "--samples",
        "8",
        "--episodes",
        "20",
        "--costs",
        "0",
    ]));
    assert!(ok, "{err}");
    assert!(out.contains("| flat cost | reached % |"), "{out}");
    let (ok, _, err) = run(wdrq().args(["oracle", "flat-cost", "--grid", "0"]));
    assert!(
        !ok && err.contains("grid") && err.contains("must be > 0"),
        "{err}"
    );
    let (ok, _, err) = run(wdrq().args(["oracle", "flat-cost", "--noise", "gaussian:x"]));
    assert!(!ok && err.contains("--noise"), "{err}");
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/dqn-f32.wdrq");
    let (ok, out, err) = run(wdrq().args([
        "oracle",
        "compare",
        "--model",
        model,
        "--scenes",
        "2",
        "--episodes-per-scene",
        "5",
        "--grid",
        "1",
        "--samples",
        "8",
        "--json",
    ]));
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["report"]["oracle"]["episodes"].as_u64(), Some(10));
    assert_eq!(v["report"]["policies"].as_array().map(Vec::len), Some(1));
    let (ok, _, err) = run(wdrq().args(["oracle", "compare", "--model", "/nonexistent.wdrq"]));
    assert!(!ok && err.contains("/nonexistent.wdrq"), "{err}");
}
