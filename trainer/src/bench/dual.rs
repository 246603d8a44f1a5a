//! `wdrq bench --dual`: what the dual DR target costs a training step, and how much its value
//! moves as the candidate set grows.

use std::time::Instant;

use policy_core::model::ModelView;
use policy_core::scene::Scene;
use policy_core::state::InputNorm;
use serde::Serialize;

use crate::env::{episode_rng, SceneGenerator};
use crate::export::from_model;
use crate::model_file::read_model;
use crate::nn::mlp::{Head, Mlp};
use crate::noise::{NoiseDist, NoiseSource};
use crate::train::target::{dr_targets, DrContext, Robust};
use crate::train::{Algo, DrTarget, DualConfig, NoiseAtoms, TrainConfig, Trainer};

/// Training-step cost of both targets at the same atom count.
#[derive(Debug, Serialize)]
pub struct StepCost {
    /// Noise atoms.
    pub atoms: usize,
    /// Milliseconds a learning step with the Lipschitz target.
    pub lipschitz_ms: f64,
    /// Milliseconds a learning step with the dual target.
    pub dual_ms: f64,
    /// `dual_ms / lipschitz_ms` (issue target: at most 3).
    pub ratio: f64,
}

/// The dual value for one candidate set, over a fixed batch.
#[derive(Debug, Serialize)]
pub struct CandidateSetRow {
    /// Description of the set.
    pub set: String,
    /// Mean robust gap (nominal minus dual) over the batch.
    pub mean_gap: f64,
    /// Mean drop of the target against the previous, smaller set.
    pub mean_drop_vs_previous: f64,
    /// Largest drop against the previous set.
    pub max_drop_vs_previous: f64,
    /// Milliseconds per batch of targets.
    pub ms_per_batch: f64,
}

fn step_ms(target: DrTarget, steps: u64) -> Result<f64, String> {
    let mut c = TrainConfig::paper(Algo::DrDqn);
    c.steps = 1_000 + steps;
    c.warmup = 1_000;
    c.noise_atoms = Some(64);
    c.dr_target = target;
    let dist = NoiseDist::Gaussian { cov: 0.15 };
    let samples = dist.generate(10_000, 1).map_err(|e| e.to_string())?;
    let mut t = Trainer::new(c, SceneGenerator::Authors, samples, NoiseSource::Dist(dist))
        .map_err(|e| e.to_string())?;
    for _ in 0..1_000 {
        t.step().map_err(|e| e.to_string())?;
    }
    let started = Instant::now();
    for _ in 0..steps {
        t.step().map_err(|e| e.to_string())?;
    }
    Ok(started.elapsed().as_secs_f64() * 1e3 / steps as f64)
}

/// Learning-step time of both targets at K = 64 atoms (syncs and Lipschitz estimates included).
pub fn step_cost(scale: f64) -> Result<StepCost, String> {
    super::check_scale(scale)?;
    let steps = ((3_000.0 * scale) as u64).max(300);
    let lipschitz_ms = step_ms(DrTarget::Lipschitz, steps)?;
    let dual_ms = step_ms(DrTarget::Dual, steps)?;
    Ok(StepCost {
        atoms: 64,
        lipschitz_ms,
        dual_ms,
        ratio: dual_ms / lipschitz_ms,
    })
}

/// The candidate sets compared, from the atoms alone to a dense grid.
fn candidate_sets() -> Vec<(String, DualConfig)> {
    let set = |depths: &[f32], grid: usize, spacing: f32| DualConfig {
        witness_depths: depths.to_vec(),
        grid,
        grid_spacing: spacing,
    };
    vec![
        ("atoms only".into(), set(&[], 0, 0.25)),
        ("+ witnesses at 1 delta".into(), set(&[1.0], 0, 0.25)),
        (
            "+ witnesses at 0, 1, 2 delta (default)".into(),
            set(&[0.0, 1.0, 2.0], 0, 0.25),
        ),
        (
            "+ witnesses at 0, .5, 1, 2, 3 delta".into(),
            set(&[0.0, 0.5, 1.0, 2.0, 3.0], 0, 0.25),
        ),
        (
            "+ 5 x 5 grid, 0.25 m".into(),
            set(&[0.0, 0.5, 1.0, 2.0, 3.0], 5, 0.25),
        ),
        (
            "+ 11 x 11 grid, 0.1 m".into(),
            set(&[0.0, 0.5, 1.0, 2.0, 3.0], 11, 0.1),
        ),
    ]
}

/// Dual targets of one batch of 256 transitions for growing candidate sets.
pub fn candidate_growth(model: Option<&std::path::Path>) -> Result<Vec<CandidateSetRow>, String> {
    let net = match model {
        Some(p) => {
            let bytes = read_model(p)?;
            let view =
                ModelView::from_bytes(&bytes).map_err(|e| format!("{}: {e}", p.display()))?;
            from_model(&view).map_err(|e| format!("{}: {e}", p.display()))?
        }
        None => Mlp::default_arch(Head::Plain, 3),
    };
    let samples = NoiseDist::Gaussian { cov: 0.15 }
        .generate(10_000, 2)
        .map_err(|e| e.to_string())?;
    let mut rng = episode_rng(9, 0);
    let atoms = NoiseAtoms::kmeans(&samples.samples, 64, &mut rng);
    let generator = SceneGenerator::Authors;
    let batch = super::workload::random_batch(&generator, &mut rng, 256)?;
    let norm = InputNorm::<8>::for_bounds(&Scene::<2>::paper_default().bounds)
        .map_err(|e| e.to_string())?;
    let config = TrainConfig::paper(Algo::DrDqn);
    let radius = 0.067 + atoms.transport;
    let mut rows = Vec::new();
    let mut previous: Option<Vec<f32>> = None;
    for (name, set) in candidate_sets() {
        let ctx = DrContext {
            atoms: &atoms,
            robust: Robust::Dual {
                radius,
                config: &set,
                tables: None,
            },
            gamma: config.gamma,
            dynamics: &config.dynamics,
            reward: &config.reward,
            norm: &norm,
            generator: &generator,
        };
        let mut out = vec![0.0; batch.len()];
        let started = Instant::now();
        let stats = dr_targets(&net, &batch, &ctx, &mut out).map_err(|e| e.to_string())?;
        let ms = started.elapsed().as_secs_f64() * 1e3;
        let (mean_drop, max_drop) = previous.as_ref().map_or((0.0, 0.0), |p| {
            let drops: Vec<f64> = p.iter().zip(&out).map(|(a, b)| (a - b) as f64).collect();
            (
                drops.iter().sum::<f64>() / drops.len() as f64,
                drops.iter().copied().fold(f64::MIN, f64::max),
            )
        });
        rows.push(CandidateSetRow {
            set: name,
            mean_gap: stats.robust_gap,
            mean_drop_vs_previous: mean_drop,
            max_drop_vs_previous: max_drop,
            ms_per_batch: ms,
        });
        previous = Some(out);
    }
    Ok(rows)
}
