//! Scene generators, episode stepping and parallel evaluation.

use policy_core::actions::{ACTION_VECTORS, MOVE_ACTIONS, NULL_ACTION};
use policy_core::dynamics::Dynamics;
use policy_core::reward::{smooth, RewardParams};
use policy_core::scene::{Bounds, Disk, Obstacle, Point, Region, Scene};
use rand::SeedableRng;
use trainer::env::generator::{AUTHORS_FIRST_CENTER, AUTHORS_OFFSET_X, RADIUS};
use trainer::env::{
    episode_rng, evaluate, evaluate_batched, evaluate_with, Env, EnvError, EvalConfig, EvalReport,
    Lambda, Mode, RandomPolicy, SampleError, SceneGenerator, SimRng, EPISODE_STEPS,
};
use trainer::noise::{NoiseDist, NoiseSource};

fn circle_center(o: &Obstacle) -> Point {
    match o {
        Obstacle::Circle(d) => {
            assert_eq!(d.radius, RADIUS);
            d.center
        }
        Obstacle::Stitched(_) => panic!("generators only make circles"),
    }
}

#[test]
fn authors_generator_follows_the_rules() {
    let g = SceneGenerator::Authors;
    let mut rng = SimRng::seed_from_u64(11);
    let [[xl, xh], [yl, yh]] = AUTHORS_FIRST_CENTER;
    for lambda in [0.0_f32, 0.5, 3.0, 20.0, 40.0] {
        let mut max_dist = 0.0_f32;
        for _ in 0..2000 {
            let (scene, start) = g.sample(&mut rng, lambda).unwrap();
            assert_eq!(scene.bounds, Bounds::default());
            let c1 = circle_center(&scene.obstacles[0]);
            let c2 = circle_center(&scene.obstacles[1]);
            assert_eq!(c2 - c1, Point::new(AUTHORS_OFFSET_X, 0.0));
            assert!((xl..=xh).contains(&c1.x) && (yl..=yh).contains(&c1.y));
            assert!(scene.bounds.contains(&start));
            assert!(scene.obstacles.iter().all(|o| !o.contains(&start)));
            let goal = scene.goal.center;
            assert_eq!(scene.goal.radius, 2.0);
            let d = (goal - start).norm();
            assert!(d <= lambda, "lambda {lambda}: goal {d} from start");
            max_dist = max_dist.max(d);
            assert!((goal - c1).norm() > 4.0 && (goal - c2).norm() > 4.0);
            assert!(scene.bounds.contains(&goal));
            assert!(scene.validate(0.0).is_ok());
        }
        // The bound is actually used, not just respected.
        assert!(
            max_dist >= 0.8 * lambda.min(15.0),
            "lambda {lambda}: max {max_dist}"
        );
    }
}

#[test]
fn uniform_and_fixed_generators() {
    let mut rng = SimRng::seed_from_u64(5);
    let g: SceneGenerator = "uniform:1.5".parse().unwrap();
    assert_eq!(
        g,
        SceneGenerator::Uniform {
            min_separation: 1.5
        }
    );
    for _ in 0..1000 {
        let (scene, start) = g.sample(&mut rng, 20.0).unwrap();
        assert!(scene.validate(1.5).is_ok());
        assert_eq!(scene.classify(&start), Region::Free);
        let (c1, c2) = (
            circle_center(&scene.obstacles[0]),
            circle_center(&scene.obstacles[1]),
        );
        assert!((c1 - c2).norm() > 4.0);
        for c in [c1, c2] {
            assert!(c.x.abs() <= 8.0 && c.y.abs() <= 8.0);
        }
    }
    let fixed = SceneGenerator::Fixed(Scene::paper_default());
    for _ in 0..1000 {
        let (scene, start) = fixed.sample(&mut rng, 3.0).unwrap();
        assert_eq!(scene, Scene::paper_default());
        assert_eq!(scene.classify(&start), Region::Free);
    }
    assert_eq!(
        "authors".parse::<SceneGenerator>().unwrap(),
        SceneGenerator::Authors
    );
    assert_eq!(
        "uniform".parse::<SceneGenerator>().unwrap(),
        SceneGenerator::Uniform {
            min_separation: 0.0
        }
    );
    for bad in ["", "uniform:-1", "uniform:x", "authors:1", "scene.toml"] {
        let err = bad.parse::<SceneGenerator>().map_err(EnvError::from);
        assert!(
            matches!(&err, Err(EnvError::InvalidSpec { spec, .. }) if spec == bad),
            "{bad}: {err:?}"
        );
    }
    for lambda in [f32::NAN, -1.0, f32::INFINITY] {
        assert!(matches!(
            SceneGenerator::Authors
                .sample(&mut rng, lambda)
                .map_err(EnvError::from),
            Err(EnvError::Sample(SampleError::InvalidLambda { .. }))
        ));
    }
}

#[test]
fn impossible_scenes_give_up_with_an_error() {
    // A goal covering the whole map leaves no free start position; with the obstacles
    // moved off the map (where they could not overlap it) the scene is refused outright.
    let mut scene = Scene::paper_default();
    scene.goal = Disk {
        center: Point::zeros(),
        radius: 100.0,
    };
    scene.obstacles = [
        Obstacle::Circle(Disk {
            center: Point::new(-200.0, 0.0),
            radius: 1.0,
        }),
        Obstacle::Circle(Disk {
            center: Point::new(200.0, 0.0),
            radius: 1.0,
        }),
    ];
    let mut rng = SimRng::seed_from_u64(1);
    // policy-core's sampling errors keep their simulator variants in the trainer.
    let r = SceneGenerator::Fixed(scene)
        .sample(&mut rng, 20.0)
        .map_err(EnvError::from);
    assert!(
        matches!(
            r,
            Err(EnvError::Scene(
                policy_core::scene::SceneError::ObstacleOutsideMap { obstacle: 0 }
            ))
        ),
        "{r:?}"
    );
    // No uniform scene can keep the goal 30 away from both obstacles in a 20-wide map.
    let r = SceneGenerator::Uniform {
        min_separation: 30.0,
    }
    .sample(&mut rng, 20.0)
    .map_err(EnvError::from);
    assert!(
        matches!(r, Err(EnvError::Sample(SampleError::SamplingFailed { .. }))),
        "{r:?}"
    );
}

#[test]
fn lambda_curriculum() {
    let l = Lambda::authors();
    assert_eq!(l.lambda_at(0.0), 3.0);
    assert!((l.lambda_at(0.375) - 21.5).abs() < 1e-5);
    assert_eq!(l.lambda_at(0.75), 40.0);
    assert_eq!(l.lambda_at(1.0), 40.0);
    assert_eq!(l.lambda_at(7.0), 40.0);
    assert_eq!(l.lambda_at(-1.0), 3.0);
    assert_eq!(l.lambda_at(f32::NAN), 3.0);
    assert_eq!(Lambda::constant(20.0).lambda_at(0.0), 20.0);
}

fn paper_env(start: Point, mode: Mode) -> Env {
    Env::new(
        Scene::paper_default(),
        start,
        Dynamics::default(),
        RewardParams::paper(),
        mode,
    )
    .unwrap()
}

#[test]
fn training_episodes_survive_collisions_with_null_actions() {
    let mut env = paper_env(Point::zeros(), Mode::Train);
    assert_eq!(env.state(), [0.0, 0.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0]);
    let t = env.step(0, [0.0, 0.0]).unwrap();
    assert_eq!(t.next_position, Point::new(1.0, 0.0));
    assert!(!t.terminal && !t.done);
    let t = env.step(0, [0.0, 0.0]).unwrap();
    assert_eq!(
        (t.region, t.terminal, t.done),
        (Region::Collision, true, false)
    );
    let scene = Scene::paper_default();
    let params = RewardParams::paper();
    assert_eq!(t.reward, smooth(&scene, &params, &Point::new(2.0, 0.0)));
    assert!(t.reward < -0.9);
    // In the obstacle the requested action is replaced by the null action.
    let t = env.step(4, [0.25, 0.0]).unwrap();
    assert_eq!(t.action, NULL_ACTION);
    assert_eq!(t.next_position, Point::new(2.25, 0.0));
    assert_eq!(t.state[0], 2.0);
    assert_eq!(t.next_state[0], 2.25);
}

#[test]
fn goal_ends_training_and_any_terminal_ends_evaluation() {
    let mut env = paper_env(Point::new(6.0, 1.5), Mode::Train);
    assert!(!env.step(2, [0.0, 0.0]).unwrap().done);
    let t = env.step(2, [0.0, 0.0]).unwrap();
    assert_eq!((t.region, t.done), (Region::Goal, true));
    assert!(t.reward > 0.9);
    assert_eq!(env.step(2, [0.0, 0.0]), Err(EnvError::EpisodeDone));

    let mut env = paper_env(Point::zeros(), Mode::Eval);
    env.step(0, [0.0, 0.0]).unwrap();
    let t = env.step(0, [0.0, 0.0]).unwrap();
    assert!(t.terminal && t.done);
    assert_eq!(env.region(), Region::Collision);
}

#[test]
fn step_limit_and_bad_inputs() {
    let mut env = paper_env(Point::new(0.0, 6.0), Mode::Eval);
    for k in 0..EPISODE_STEPS {
        let t = env
            .step(if k % 2 == 0 { 0 } else { 4 }, [0.0, 0.0])
            .unwrap();
        assert_eq!(t.done, k + 1 == EPISODE_STEPS);
        assert!(!t.terminal);
    }
    assert_eq!(env.steps(), EPISODE_STEPS);
    assert_eq!(env.step(0, [0.0, 0.0]), Err(EnvError::EpisodeDone));
    env.reset_position(Point::new(0.0, 6.0)).unwrap();
    assert_eq!(
        env.step(9, [0.0, 0.0]),
        Err(EnvError::InvalidAction { action: 9 })
    );
    assert!(matches!(
        env.step(0, [f32::NAN, 0.0]),
        Err(EnvError::NonFinite { .. })
    ));
    assert!(matches!(
        env.reset_position(Point::new(f32::INFINITY, 0.0)),
        Err(EnvError::NonFinite {
            what: "start position"
        })
    ));
    let bad_reward = RewardParams {
        delta: 0.0,
        ..RewardParams::paper()
    };
    let r = Env::new(
        Scene::paper_default(),
        Point::zeros(),
        Dynamics::default(),
        bad_reward,
        Mode::Train,
    );
    assert!(matches!(r, Err(EnvError::Reward(_))));
    let short = paper_env(Point::zeros(), Mode::Eval)
        .with_max_steps(3)
        .unwrap();
    assert!(matches!(
        paper_env(Point::zeros(), Mode::Eval).with_max_steps(0),
        Err(EnvError::InvalidConfig {
            name: "max_steps",
            ..
        })
    ));
    let mut short = short;
    for _ in 0..3 {
        short.step(NULL_ACTION, [0.0, 0.0]).unwrap();
    }
    assert!(short.is_done());
}

/// Moves toward the goal, skipping moves that would enter an obstacle (radius 2 assumed).
fn toward_goal(s: &[f32; 8]) -> usize {
    let (x, g) = (Point::new(s[0], s[1]), Point::new(s[2], s[3]));
    let obstacles = [Point::new(s[4], s[5]), Point::new(s[6], s[7])];
    let mut best = (f32::INFINITY, NULL_ACTION);
    for (a, v) in ACTION_VECTORS.iter().enumerate().take(MOVE_ACTIONS) {
        let next = x + Point::new(v[0], v[1]);
        if obstacles.iter().any(|o| (next - o).norm() <= 2.2) {
            continue;
        }
        let d = (g - next).norm();
        if d < best.0 {
            best = (d, a);
        }
    }
    best.1
}

fn corner_scene() -> Scene<2> {
    Scene {
        bounds: Bounds::default(),
        goal: Disk {
            center: Point::zeros(),
            radius: 2.0,
        },
        obstacles: [
            Obstacle::Circle(Disk {
                center: Point::new(-9.0, 9.0),
                radius: 2.0,
            }),
            Obstacle::Circle(Disk {
                center: Point::new(9.0, -9.0),
                radius: 2.0,
            }),
        ],
    }
}

fn gaussian() -> NoiseSource {
    NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 })
}

fn eval(policy: &(dyn Fn(&[f32; 8]) -> usize + Sync), n: usize, g: &SceneGenerator) -> EvalReport {
    let noise = gaussian();
    let (r, d) = (RewardParams::paper(), Dynamics::default());
    evaluate(policy, n, g, &noise, &r, &d, 2024).unwrap()
}

fn check_fractions(r: &EvalReport) {
    assert!(
        (r.reached + r.collided + r.wandered - 1.0).abs() < 1e-12,
        "{r:?}"
    );
    assert_eq!(
        r.reached_count + r.collided_count + r.wandered_count,
        r.episodes
    );
}

#[test]
fn straight_policy_reaches_the_goal_without_noise() {
    let g = SceneGenerator::Fixed(corner_scene());
    let (noise, rw, d) = (
        NoiseSource::Dist(NoiseDist::Zero),
        RewardParams::paper(),
        Dynamics::default(),
    );
    let r = evaluate(&toward_goal, 2000, &g, &noise, &rw, &d, 1).unwrap();
    check_fractions(&r);
    assert_eq!(r.reached, 1.0, "{r:?}");
    let steps = r.mean_steps_to_goal.unwrap();
    // Free starts are 2..14.2 from the goal, each step closes about one unit.
    assert!((1.0..14.0).contains(&steps), "{steps}");
    // One goal reward (about +1) minus travel costs; the goal tanh pays at least half.
    assert!(r.reward_mean > 0.45 && r.reward_mean < 1.0, "{r:?}");
}

#[test]
fn random_policy_mostly_fails_and_greedy_does_well() {
    let g = SceneGenerator::Authors;
    let random = RandomPolicy::new(3);
    let r = eval(&|s: &[f32; 8]| random.act(s), 4000, &g);
    check_fractions(&r);
    assert!(r.reached < 0.5, "{r:?}");
    assert!(r.collided + r.wandered > 0.5);
    let good = eval(&toward_goal, 4000, &g);
    check_fractions(&good);
    assert!(
        good.reached > 0.8 && good.reached > 2.0 * r.reached,
        "{good:?} vs {r:?}"
    );
    assert!(good.reward_mean > r.reward_mean);
    // Random moves stay random: every movement action is used, never the null action.
    let mut counts = [0usize; 9];
    let mut rng = SimRng::seed_from_u64(9);
    for _ in 0..8000 {
        let s: [f32; 8] =
            std::array::from_fn(|_| NoiseDist::Uniform { cov: 30.0 }.sample(&mut rng)[0]);
        counts[random.act(&s)] += 1;
    }
    assert_eq!(counts[NULL_ACTION], 0);
    assert!(
        counts[..8].iter().all(|&c| (800..1200).contains(&c)),
        "{counts:?}"
    );
}

#[test]
fn evaluation_is_deterministic_across_thread_counts() {
    let g = SceneGenerator::Authors;
    let random = RandomPolicy::new(77);
    let policy = |s: &[f32; 8]| random.act(s);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| eval(&policy, 3001, &g))
    };
    let one = run(1);
    let two = run(2);
    assert_eq!(one, two);
    check_fractions(&one);
    assert_eq!(one.episodes, 3001);
    assert_ne!(eval(&policy, 3001, &g), {
        let noise = gaussian();
        let (r, d) = (RewardParams::paper(), Dynamics::default());
        evaluate(&policy, 3001, &g, &noise, &r, &d, 2025).unwrap()
    });
    // Serializable for reports.
    // (serde_json's default float parser may be off by one ulp.)
    let json = serde_json::to_string(&one).unwrap();
    let back: EvalReport = serde_json::from_str(&json).unwrap();
    assert_eq!(back.reached_count, one.reached_count);
    assert!((back.wandered - one.wandered).abs() < 1e-15);
    assert!((back.reward_std - one.reward_std).abs() < 1e-15);
    // Episode generators are distinct per index and per seed.
    use rand::Rng;
    assert_ne!(episode_rng(1, 0).next_u64(), episode_rng(1, 1).next_u64());
    assert_ne!(episode_rng(1, 0).next_u64(), episode_rng(2, 0).next_u64());
}

#[test]
fn evaluation_rejects_bad_configurations() {
    let g = SceneGenerator::Authors;
    let (noise, rw, d) = (gaussian(), RewardParams::paper(), Dynamics::default());
    let bad_action = |_: &[f32; 8]| 9;
    assert!(matches!(
        evaluate(&bad_action, 10, &g, &noise, &rw, &d, 0),
        Err(EnvError::InvalidAction { action: 9 })
    ));
    assert!(matches!(
        evaluate(&toward_goal, 0, &g, &noise, &rw, &d, 0),
        Err(EnvError::InvalidConfig {
            name: "episodes",
            ..
        })
    ));
    let bad_noise = NoiseSource::Dist(NoiseDist::Gaussian { cov: f32::NAN });
    assert!(matches!(
        evaluate(&toward_goal, 10, &g, &bad_noise, &rw, &d, 0),
        Err(EnvError::Noise(_))
    ));
    let mut cfg = EvalConfig::new(10, 0);
    cfg.lambda = -1.0;
    assert!(matches!(
        evaluate_with(&toward_goal, &cfg, &g, &noise, &rw, &d),
        Err(EnvError::Sample(SampleError::InvalidLambda { lambda })) if lambda == -1.0
    ));
    let cfg = EvalConfig {
        max_steps: 5,
        ..EvalConfig::new(200, 0)
    };
    let r = evaluate_with(&toward_goal, &cfg, &g, &noise, &rw, &d).unwrap();
    check_fractions(&r);
    assert!(r.mean_steps_to_goal.unwrap_or(0.0) <= 5.0);
    // A sample-file source works as the true noise.
    let set = NoiseDist::Laplace { cov: 0.15 }.generate(1000, 1).unwrap();
    let r = evaluate(
        &toward_goal,
        300,
        &g,
        &NoiseSource::Samples(set),
        &rw,
        &d,
        0,
    )
    .unwrap();
    check_fractions(&r);
}

#[test]
fn batched_evaluation_matches_single_state_evaluation() {
    let g = SceneGenerator::Authors;
    let (noise, rw, d) = (gaussian(), RewardParams::authors(), Dynamics::default());
    let random = RandomPolicy::new(5);
    let single = |s: &[f32; 8]| random.act(s);
    let max_rows = std::sync::atomic::AtomicUsize::new(0);
    let batch = |states: &[[f32; 8]], actions: &mut [usize]| {
        assert_eq!(states.len(), actions.len());
        max_rows.fetch_max(states.len(), std::sync::atomic::Ordering::Relaxed);
        for (s, a) in states.iter().zip(actions.iter_mut()) {
            *a = random.act(s);
        }
    };
    let cfg = EvalConfig::new(1000, 3);
    let a = evaluate_with(&single, &cfg, &g, &noise, &rw, &d).unwrap();
    let b = evaluate_batched(&batch, &cfg, &g, &noise, &rw, &d).unwrap();
    assert_eq!(a, b);
    let rows = max_rows.into_inner();
    assert!(rows > 1 && rows <= 64, "{rows}");
}
