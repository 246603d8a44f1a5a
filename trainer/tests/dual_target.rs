//! The dual DR target on real transitions: nominal at eps = 0, monotone in the radius and in
//! the candidate set, and state-dependent (risk rises near obstacles, it is not a flat cost).

use policy_core::dynamics::Dynamics;
use policy_core::reward::RewardParams;
use policy_core::scene::{Point, Scene};
use policy_core::state::{assemble, InputNorm};
use trainer::env::{episode_rng, SceneGenerator};
use trainer::nn::mlp::{Head, Mlp};
use trainer::noise::{NoiseDist, NoiseSource};
use trainer::replay::SampleBatch;
use trainer::train::target::{dr_targets, DrContext, DrStats, DualTables, Robust};
use trainer::train::{Algo, DrTarget, DualConfig, NoiseAtoms, TrainConfig, Trainer};

struct Fixture {
    net: Mlp,
    scene: Scene<2>,
    generator: SceneGenerator,
    norm: InputNorm<8>,
    dynamics: Dynamics,
    reward: RewardParams,
    atoms: NoiseAtoms,
}

fn fixture() -> Fixture {
    let scene = Scene::<2>::paper_default();
    let samples = NoiseDist::Gaussian { cov: 0.15 }.generate(2000, 3).unwrap();
    let mut rng = episode_rng(11, 0);
    Fixture {
        net: Mlp::new(&[8, 32, 32, 9], Head::Plain, 5).unwrap(),
        generator: SceneGenerator::Fixed(scene.clone()),
        norm: InputNorm::<8>::for_bounds(&scene.bounds).unwrap(),
        scene,
        dynamics: Dynamics::default(),
        reward: RewardParams::default(),
        atoms: NoiseAtoms::kmeans(&samples.samples, 32, &mut rng),
    }
}

/// One transition per start, all taking action 2 (+y).
fn batch(f: &Fixture, starts: &[Point]) -> SampleBatch {
    let mut b = SampleBatch::default();
    for (i, p) in starts.iter().enumerate() {
        let s: [f32; 8] = assemble(p, &f.scene);
        b.indices.push(i);
        b.states.extend_from_slice(&s);
        b.next_states.extend_from_slice(&s);
        b.actions.push(2);
        b.rewards.push(0.0);
        b.terminals.push(false);
        b.positions.extend_from_slice(&[p.x, p.y]);
        b.weights.push(1.0);
    }
    b
}

fn targets(f: &Fixture, b: &SampleBatch, robust: Robust<'_>) -> (Vec<f32>, DrStats) {
    let ctx = DrContext {
        atoms: &f.atoms,
        robust,
        gamma: 0.9,
        dynamics: &f.dynamics,
        reward: &f.reward,
        norm: &f.norm,
        generator: &f.generator,
    };
    let mut out = vec![0.0; b.len()];
    let stats = dr_targets(&f.net, b, &ctx, &mut out).unwrap();
    (out, stats)
}

fn starts() -> Vec<Point> {
    let mut v = Vec::new();
    for i in 0..6 {
        for j in 0..6 {
            v.push(Point::new(-9.0 + 3.4 * i as f32, -9.0 + 3.4 * j as f32));
        }
    }
    // just below each obstacle and next to the top border
    v.extend([
        Point::new(-3.5, -3.3),
        Point::new(3.5, -3.3),
        Point::new(0.0, 8.6),
    ]);
    v
}

fn nominal(f: &Fixture, b: &SampleBatch) -> Vec<f32> {
    targets(
        f,
        b,
        Robust::Lipschitz {
            penalty: 0.0,
            l_h: 0.0,
        },
    )
    .0
}

/// Radius 0 short-cuts to the nominal mean (the solver's own eps = 0 case is tested in
/// `train::dual`); a radius of 1e-6 runs the whole candidate set and lands within
/// `radius * lambda*` of it. lambda* is the steepest worthwhile drop of `h`, which is large
/// where an atom sits a hair outside an obstacle, hence the loose per-transition bound.
#[test]
fn at_radius_zero_the_dual_target_is_the_nominal_mean() {
    let f = fixture();
    let b = batch(&f, &starts());
    let config = DualConfig::default();
    let nominal = nominal(&f, &b);
    for radius in [0.0, 1e-6] {
        let (dual, stats) = targets(
            &f,
            &b,
            Robust::Dual {
                radius,
                config: &config,
                tables: None,
            },
        );
        for (d, n) in dual.iter().zip(&nominal) {
            assert!(*d <= n + 1e-6, "{d} above the nominal {n}");
            assert!(n - d <= 1e-2, "{d} vs {n} at radius {radius}");
        }
        assert!(stats.robust_gap.abs() < 1e-3, "{stats:?}");
    }
}

#[test]
fn the_dual_target_falls_with_the_radius_and_never_exceeds_the_nominal_mean() {
    let f = fixture();
    let b = batch(&f, &starts());
    let config = DualConfig::default();
    let nominal = nominal(&f, &b);
    let mut previous = nominal.clone();
    for radius in [0.02, 0.067, 0.15, 0.4] {
        let (dual, _) = targets(
            &f,
            &b,
            Robust::Dual {
                radius,
                config: &config,
                tables: None,
            },
        );
        for ((d, p), n) in dual.iter().zip(&previous).zip(&nominal) {
            assert!(*d <= p + 1e-5, "radius {radius}: {d} above {p}");
            assert!(*d <= n + 1e-5);
        }
        previous = dual;
    }
}

/// More candidates can only lower each inner minimum, so the value never rises.
#[test]
fn growing_the_candidate_set_never_raises_the_target() {
    let f = fixture();
    let b = batch(&f, &starts());
    let sets = [
        DualConfig {
            witness_depths: vec![],
            grid: 0,
            grid_spacing: 0.25,
        },
        DualConfig {
            witness_depths: vec![1.0],
            grid: 0,
            grid_spacing: 0.25,
        },
        DualConfig::default(),
        DualConfig {
            witness_depths: vec![0.0, 0.5, 1.0, 2.0, 3.0],
            grid: 5,
            grid_spacing: 0.25,
        },
    ];
    let mut previous: Option<Vec<f32>> = None;
    for config in &sets {
        let (dual, _) = targets(
            &f,
            &b,
            Robust::Dual {
                radius: 0.1,
                config,
                tables: None,
            },
        );
        if let Some(p) = &previous {
            for (d, q) in dual.iter().zip(p) {
                assert!(*d <= q + 1e-5, "{config:?}: {d} above {q}");
            }
        }
        previous = Some(dual);
    }
}

/// A transition that lands next to an obstacle pays a larger robust gap than one in the open,
/// while the Lipschitz target's gap is the same everywhere.
#[test]
fn the_dual_gap_rises_near_obstacles() {
    let f = fixture();
    let open = Point::new(-8.0, 6.0);
    let near = Point::new(-3.5, -3.3); // +y lands 0.7 below the obstacle's surface
    let b = batch(&f, &[open, near]);
    let config = DualConfig::default();
    let nominal = nominal(&f, &b);
    let (dual, stats) = targets(
        &f,
        &b,
        Robust::Dual {
            radius: 0.067,
            config: &config,
            tables: None,
        },
    );
    let gap_open = nominal[0] - dual[0];
    let gap_near = nominal[1] - dual[1];
    assert!(gap_open >= 0.0 && gap_near >= 0.0);
    assert!(
        gap_near > 2.0 * gap_open,
        "gap near an obstacle {gap_near}, in the open {gap_open}"
    );
    assert!(stats.mean_lambda > 0.0);
    let (lip, _) = targets(
        &f,
        &b,
        Robust::Lipschitz {
            penalty: 0.3,
            l_h: 4.5,
        },
    );
    assert!(((nominal[0] - lip[0]) - (nominal[1] - lip[1])).abs() < 1e-5);
}

#[test]
fn training_with_the_dual_target_runs_and_logs_lambda_and_gap() {
    let mut c = TrainConfig::paper(Algo::DrDqn);
    c.steps = 1_200;
    c.warmup = 200;
    c.sync_every = 500;
    c.hidden = [24, 24];
    c.noise_atoms = Some(16);
    c.dr_target = DrTarget::Dual;
    let dist = NoiseDist::Gaussian { cov: 0.15 };
    let samples = dist.generate(500, 1).unwrap();
    let mut t = Trainer::new(c, SceneGenerator::Authors, samples, NoiseSource::Dist(dist)).unwrap();
    t.run(|_, _| Ok(())).unwrap();
    let dr = &t.state().log.dr;
    assert!(!dr.is_empty());
    for d in dr {
        assert!(d.robust_gap >= 0.0 && d.robust_gap.is_finite());
        assert!(d.robust_gap_max >= d.robust_gap);
        assert!(d.mean_lambda.is_finite() && d.mean_lambda >= 0.0);
    }
    assert!(dr.iter().any(|d| d.robust_gap > 0.0));
}

#[test]
fn too_many_atoms_for_the_dual_is_a_clear_error() {
    let mut f = fixture();
    let samples = NoiseDist::Gaussian { cov: 0.15 }.generate(3000, 4).unwrap();
    f.atoms = NoiseAtoms::uniform(&samples.samples);
    let b = batch(&f, &[Point::new(0.0, 5.0)]);
    let config = DualConfig::default();
    let ctx = DrContext {
        atoms: &f.atoms,
        robust: Robust::Dual {
            radius: 0.067,
            config: &config,
            tables: None,
        },
        gamma: 0.9,
        dynamics: &f.dynamics,
        reward: &f.reward,
        norm: &f.norm,
        generator: &f.generator,
    };
    let mut out = vec![0.0; 1];
    let err = dr_targets(&f.net, &b, &ctx, &mut out).unwrap_err();
    assert!(err.to_string().contains("--noise-atoms"), "{err}");
}

/// Tables kept across batches give exactly the targets of tables built for the batch.
#[test]
fn kept_tables_give_the_same_targets_as_per_batch_tables() {
    let f = fixture();
    let b = batch(&f, &starts());
    let config = DualConfig {
        grid: 3,
        ..DualConfig::default()
    };
    let tables = DualTables::new(&f.atoms, &config).unwrap();
    let robust = |tables| Robust::Dual {
        radius: 0.1,
        config: &config,
        tables,
    };
    let (built, _) = targets(&f, &b, robust(None));
    let (kept, _) = targets(&f, &b, robust(Some(&tables)));
    assert_eq!(built, kept);
    assert!(built.iter().zip(nominal(&f, &b)).any(|(d, n)| *d < n));
}

/// At radius 0 the dual needs no atom tables, so more samples than it could tabulate still train.
#[test]
fn radius_zero_dual_trains_on_more_samples_than_the_tables_take() {
    let mut c = TrainConfig::paper(Algo::DrDqn);
    c.steps = 220;
    c.warmup = 200;
    c.hidden = [16, 16];
    c.noise_atoms = None;
    c.dr_target = DrTarget::Dual;
    c.radius = trainer::train::RadiusChoice::Given(0.0);
    let dist = NoiseDist::Gaussian { cov: 0.15 };
    let samples = dist.generate(3000, 2).unwrap();
    let mut t = Trainer::new(c, SceneGenerator::Authors, samples, NoiseSource::Dist(dist)).unwrap();
    t.run(|_, _| Ok(())).unwrap();
    assert_eq!(t.state().step, 220);
}
