//! The Lipschitz constants behind the DR penalty `eps * L_h`, recomputed at every target sync.

use policy_core::actions::MOVE_ACTIONS;
use policy_core::reward::{lipschitz, lipschitz_paper};
use policy_core::scene::Scene;
use policy_core::state::InputNorm;
use serde::{Deserialize, Serialize};

use crate::env::SceneGenerator;
use crate::lipschitz::{estimate, LayerWeights};
use crate::nn::mlp::{Head, Mlp};

use super::config::{RewardLipschitz, TrainConfig};
use super::target::STATE;
use super::TrainError;

/// Every value that enters the penalty, as logged at one sync.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LipschitzState {
    /// Step of the sync.
    pub step: u64,
    /// Estimator name (`naive`, `naive-position`, `lipsdp-layer`).
    pub method: String,
    /// Reward Lipschitz constant `L_r`.
    pub l_r: f64,
    /// `K_a` per movement action, with respect to raw robot positions.
    pub k: Vec<f64>,
    /// `max_a K_a`.
    pub k_max: f64,
    /// `L_h = L_r + gamma * max_a K_a`.
    pub l_h: f64,
    /// Wasserstein radius (given or from Lemma 1).
    pub epsilon: f64,
    /// Transport cost added by compressing the samples into atoms.
    pub transport: f64,
    /// `(epsilon + transport) * L_h` (0 when `epsilon` is 0), subtracted from every DR target.
    pub penalty: f64,
}

impl LipschitzState {
    /// The radius of the ball around the atoms: `epsilon + transport`, or 0 at `epsilon = 0`.
    pub fn radius(&self) -> f64 {
        if self.epsilon > 0.0 {
            self.epsilon + self.transport
        } else {
            0.0
        }
    }

    /// Estimates `K_a` of `target` w.r.t. raw positions and assembles the penalty.
    ///
    /// The network sees normalised inputs `x = (s - offset) * scale`, so its Lipschitz
    /// constant in raw metres is the normalised one times the scale: the scale is folded into
    /// the first layer's columns before estimating.
    pub fn estimate(
        target: &Mlp,
        config: &TrainConfig,
        generator: &SceneGenerator,
        norm: &InputNorm<STATE>,
        epsilon: f32,
        transport: f32,
        step: u64,
    ) -> Result<Self, TrainError> {
        let plain = match target.head {
            Head::Dueling => target.fold_dueling(),
            Head::Plain => target.clone(),
        };
        let mut first = plain.layers[0].w.clone();
        let cols = plain.layers[0].inputs;
        for row in first.chunks_exact_mut(cols) {
            for (w, s) in row.iter_mut().zip(norm.scale.iter()) {
                *w *= s;
            }
        }
        let mut layers: Vec<LayerWeights<'_>> = plain.layer_weights()?;
        layers[0] = LayerWeights {
            w: &first,
            rows: plain.layers[0].outputs,
            cols,
        };
        let report = estimate(config.lipschitz, &layers, &[0, 1])?;
        let k: Vec<f64> = report
            .per_action
            .iter()
            .take(MOVE_ACTIONS)
            .copied()
            .collect();
        let k_max = k.iter().copied().fold(0.0, f64::max);
        let scene = match generator {
            SceneGenerator::Fixed(s) => s.clone(),
            _ => Scene::<2>::paper_default(),
        };
        let l_r = match config.reward_lipschitz {
            RewardLipschitz::Paper => lipschitz_paper(&scene, &config.reward),
            RewardLipschitz::Valid => lipschitz(&scene, &config.reward),
        } as f64;
        if !l_r.is_finite() {
            return Err(TrainError::Config(
                "reward Lipschitz constant is not finite (invalid reward parameters)".into(),
            ));
        }
        let l_h = l_r + config.gamma as f64 * k_max;
        let epsilon = epsilon as f64;
        let transport = transport as f64;
        Ok(Self {
            step,
            method: config.lipschitz.to_string(),
            l_r,
            k,
            k_max,
            l_h,
            epsilon,
            transport,
            penalty: 0.0,
        }
        .with_penalty())
    }

    /// Sets `penalty = radius * L_h`.
    ///
    /// At eps = 0 the target is the plain sample average (the paper's eps = 0 row): no
    /// robustness is asked for, so compressing the samples adds no penalty either.
    fn with_penalty(mut self) -> Self {
        self.penalty = self.radius() * self.l_h;
        self
    }
}
