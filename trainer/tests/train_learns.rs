//! Learning works: tiny networks trained for a few thousand steps on a fixed scene beat a
//! random policy on held-out seeds, and export to policy-core keeps their actions.

use policy_core::actions::policy_action;
use policy_core::model::{Algorithm, ModelView};
use policy_core::scene::Scene;
use trainer::env::{evaluate, RandomPolicy, SceneGenerator};
use trainer::export::{to_model, ExportMeta};
use trainer::noise::{NoiseDist, NoiseSource};
use trainer::train::checkpoint;
use trainer::train::{Algo, RadiusChoice, TrainConfig, Trainer};

const HIDDEN: usize = 48;

fn small_config(algo: Algo, steps: u64, seed: u64) -> TrainConfig {
    let mut c = TrainConfig::paper(algo);
    c.steps = steps;
    c.seed = seed;
    c.hidden = [HIDDEN, HIDDEN];
    c.lr = 1e-3;
    c.warmup = 500;
    c.sync_every = 500;
    c.dueling = true;
    c
}

fn trainer(config: TrainConfig) -> Trainer {
    let dist = NoiseDist::Gaussian { cov: 0.15 };
    let samples = dist.generate(2000, config.seed).unwrap();
    Trainer::new(
        config,
        SceneGenerator::Fixed(Scene::<2>::paper_default()),
        samples,
        NoiseSource::Dist(dist),
    )
    .unwrap()
}

fn model_bytes(t: &Trainer, algo: Algorithm) -> Vec<u8> {
    let c = &t.state().config;
    let meta = ExportMeta {
        algorithm: algo,
        epsilon: t.epsilon(),
        gamma: c.gamma,
        seed: c.seed,
        steps: t.state().step,
        label: "test".into(),
        scene: Scene::<2>::paper_default().to_spec(),
        reward: c.reward,
        dynamics: c.dynamics,
    };
    to_model(t.network(), t.norm(), &meta)
        .unwrap()
        .encode()
        .unwrap()
}

/// Goal rate of `policy` over 400 evaluation episodes on the fixed scene.
fn goal_rate_of(policy: &(dyn Fn(&[f32; 8]) -> usize + Sync), seed: u64) -> f64 {
    let c = TrainConfig::paper(Algo::Dqn);
    evaluate(
        policy,
        400,
        &SceneGenerator::Fixed(Scene::<2>::paper_default()),
        &NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 }),
        &c.reward,
        &c.dynamics,
        seed,
    )
    .unwrap()
    .reached
}

fn goal_rate(bytes: &[u8], seed: u64) -> f64 {
    let view = ModelView::from_bytes(bytes).unwrap();
    let net = view.f32_mlp::<8, HIDDEN, HIDDEN, 9>().unwrap();
    goal_rate_of(&|s: &[f32; 8]| policy_action(&net.q_values(s), false), seed)
}

fn random_goal_rate(seed: u64) -> f64 {
    let random = RandomPolicy::new(seed);
    goal_rate_of(&|s: &[f32; 8]| random.act(s), seed)
}

#[test]
fn dqn_learns_to_reach_the_goal() {
    let mut t = trainer(small_config(Algo::Dqn, 6000, 11));
    t.run(|_, _| Ok(())).unwrap();
    let bytes = model_bytes(&t, Algorithm::Dqn);
    for held_out in [101, 202] {
        let learned = goal_rate(&bytes, held_out);
        let random = random_goal_rate(held_out);
        assert!(
            learned > random + 0.3,
            "seed {held_out}: learned {learned:.3} vs random {random:.3}"
        );
    }
}

#[test]
fn drdqn_learns_with_the_sample_average_target() {
    // Small-budget Q-learning varies a lot between training seeds (measured: 16% to 75%
    // goal rate for DRDQN at 6000-15000 steps); runs are deterministic per seed, so this
    // is a fixed smoke test of learning, evaluated on held-out seeds.
    let mut c = small_config(Algo::DrDqn, 6000, 13);
    c.radius = RadiusChoice::Given(0.0);
    c.noise_atoms = Some(16);
    let mut t = trainer(c);
    t.run(|_, _| Ok(())).unwrap();
    assert_eq!(t.state().lipschitz.penalty, 0.0);
    assert!(
        !t.state().log.syncs.is_empty(),
        "Lipschitz constants are logged at syncs"
    );
    let bytes = model_bytes(&t, Algorithm::DrDqn);
    let learned = goal_rate(&bytes, 303);
    let random = random_goal_rate(303);
    assert!(
        learned > random + 0.3,
        "learned {learned:.3} vs random {random:.3}"
    );
}

#[test]
fn exported_model_takes_the_trainers_actions() {
    let mut t = trainer(small_config(Algo::Dqn, 1500, 13));
    t.run(|_, _| Ok(())).unwrap();
    let bytes = model_bytes(&t, Algorithm::Dqn);
    let view = ModelView::from_bytes(&bytes).unwrap();
    let net = view.f32_mlp::<8, HIDDEN, HIDDEN, 9>().unwrap();
    let scene = Scene::<2>::paper_default();
    let mut ws = trainer::nn::mlp::Workspace::new();
    let mut agree = 0;
    let mut total = 0;
    for i in 0..40 {
        for j in 0..40 {
            let p = policy_core::scene::Point::new(-9.75 + 0.5 * i as f32, -9.75 + 0.5 * j as f32);
            let s: [f32; 8] = policy_core::state::assemble(&p, &scene);
            let q_train = t
                .network()
                .forward(&t.norm().apply(&s), 1, &mut ws)
                .unwrap()
                .to_vec();
            let q_core = net.q_values(&s);
            for (a, b) in q_train.iter().zip(&q_core) {
                assert!((a - b).abs() <= 1e-4 * (1.0 + a.abs()), "{a} vs {b}");
            }
            total += 1;
            agree += usize::from(policy_action(&q_train, false) == policy_action(&q_core, false));
        }
    }
    // Only exact Q ties broken differently by rounding could disagree.
    assert!(agree * 1000 >= total * 999, "{agree}/{total}");
}

#[test]
fn resume_from_a_checkpoint_matches_the_uninterrupted_run() {
    // Past the first loss record (step 1000) and two target syncs: a checkpoint made there
    // once failed to decode, because the loss was read back through an Option.
    let config = small_config(Algo::Dqn, 1600, 14);
    let mut straight = trainer(config.clone());
    straight.run(|_, _| Ok(())).unwrap();

    let dir = std::env::temp_dir().join(format!("wdrq-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.ckpt");
    let mut first = trainer(config.clone());
    // Stop at the first episode boundary after step 1100, as a kill followed by --resume would.
    loop {
        let outcome = first.step().unwrap();
        if outcome.at_boundary && first.state().step >= 1100 {
            break;
        }
    }
    assert!(!first.state().log.losses.is_empty());
    checkpoint::save(&path, &first.checkpoint_state()).unwrap();
    drop(first);
    let state = checkpoint::load(&path).unwrap();
    let seconds_before = state.seconds_before;
    assert!(seconds_before > 0.0);
    let dist = NoiseDist::Gaussian { cov: 0.15 };
    let mut resumed = Trainer::from_state(
        state,
        SceneGenerator::Fixed(Scene::<2>::paper_default()),
        dist.generate(2000, config.seed).unwrap(),
        NoiseSource::Dist(dist),
    )
    .unwrap();
    resumed.run(|_, _| Ok(())).unwrap();
    assert_eq!(resumed.network(), straight.network());
    // The resumed run's training time includes the part before the checkpoint.
    assert!(resumed.seconds() >= seconds_before);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn damaged_checkpoint_is_refused() {
    let dir = std::env::temp_dir().join(format!("wdrq-badckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.ckpt");
    std::fs::write(
        &path,
        [&checkpoint::CHECKPOINT_MAGIC[..], b"garbage"].concat(),
    )
    .unwrap();
    let err = checkpoint::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.ckpt") && err.contains("checksum"),
        "{err}"
    );
    std::fs::write(&path, b"nope").unwrap();
    assert!(checkpoint::load(&path)
        .unwrap_err()
        .to_string()
        .contains("not a checkpoint of this recipe"));
    // Any flipped bit of a real checkpoint is caught by the checksum, wherever it is.
    let mut t = trainer(small_config(Algo::Dqn, 600, 3));
    t.run(|_, _| Ok(())).unwrap();
    checkpoint::save(&path, t.state()).unwrap();
    let good = std::fs::read(&path).unwrap();
    for at in [12, good.len() / 2, good.len() - 1] {
        let mut bad = good.clone();
        bad[at] ^= 0x10;
        std::fs::write(&path, &bad).unwrap();
        let err = checkpoint::load(&path).unwrap_err().to_string();
        assert!(err.contains("checksum"), "byte {at}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
