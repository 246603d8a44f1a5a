//! Shared helpers for policy-core's integration tests: a tiny PRNG and model builders.
#![allow(dead_code)]

use policy_core::dynamics::Dynamics;
use policy_core::model::{
    Algorithm, Architecture, ModelHeader, OwnedModel, QuantScales, Quantization, TrainingMeta,
};
use policy_core::reward::RewardParams;
use policy_core::scene::Scene;

/// SplitMix64: deterministic, dependency-free randomness for tests.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
    pub fn vec(&mut self, n: usize, amp: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform(-amp, amp)).collect()
    }
}

pub fn header(arch: Architecture) -> ModelHeader {
    let inputs = arch.inputs as usize;
    ModelHeader {
        arch,
        quant: Quantization::F32,
        scales: QuantScales::UNIT,
        norm_offset: (0..inputs).map(|_| 0.0).collect(),
        norm_scale: (0..inputs).map(|_| 0.1).collect(),
        scene: Scene::<2>::paper_default().to_spec(),
        reward: RewardParams::default(),
        dynamics: Dynamics::default(),
        training: TrainingMeta {
            algorithm: Algorithm::Placeholder,
            epsilon: 0.0,
            gamma: 0.9,
            seed: 7,
            steps: 0,
            label: heapless::String::new(),
        },
    }
}

/// Random float layers (input-major), He-like amplitude so activations stay O(1).
pub fn random_layers(arch: Architecture, rng: &mut Rng) -> Vec<(Vec<f32>, Vec<f32>)> {
    arch.layer_dims()
        .iter()
        .map(|&(n_in, n_out)| {
            let amp = (6.0 / n_in as f32).sqrt();
            (rng.vec(n_in * n_out, amp), rng.vec(n_out, 0.1))
        })
        .collect()
}

pub fn f32_model(arch: Architecture, layers: &[(Vec<f32>, Vec<f32>)]) -> OwnedModel {
    OwnedModel::from_f32(
        header(arch),
        [0, 1, 2].map(|k| (layers[k].0.as_slice(), layers[k].1.as_slice())),
    )
}

/// f64 reference forward pass over input-major layers, normalisation `x * 0.1`.
pub fn reference_q(layers: &[(Vec<f32>, Vec<f32>)], state: &[f32]) -> Vec<f64> {
    let mut x: Vec<f64> = state.iter().map(|&s| s as f64 * 0.1f32 as f64).collect();
    for (k, (w, b)) in layers.iter().enumerate() {
        let n_out = b.len();
        let mut out: Vec<f64> = b.iter().map(|&v| v as f64).collect();
        for (i, xi) in x.iter().enumerate() {
            for j in 0..n_out {
                out[j] += xi * w[i * n_out + j] as f64;
            }
        }
        if k < 2 {
            out.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        x = out;
    }
    x
}
