//! What the fuzz targets in `fuzz/` run, kept here so the stable test suite replays the same
//! code over a corpus (`trainer/tests/fuzz_replay.rs`).
//!
//! Each function must return normally for any input: a panic is the bug being looked for.

use policy_core::model::ModelView;

use crate::fitted::{FittedState, FittedTrainer};
use crate::model_file::load_network;
use crate::noise::{NoiseDist, NoiseSource};
use crate::train::checkpoint::{decode_with, CHECKPOINT_MAGIC, FITTED_MAGIC};
use crate::train::TrainerState;

/// States every accepted model is run on: a typical one, the map's corners, far outside it.
const STATES: [[f32; 8]; 3] = [
    [1.0, 2.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0],
    [-10.0, -10.0, 10.0, 10.0, -10.0, 10.0, 10.0, -10.0],
    [1e30, -1e30, 3e38, -3e38, 0.0, 0.0, 1e-30, -1e-30],
];

/// Parses `data` as a model file; when it parses, runs the accessors and, through the
/// tools' one dispatch ([`policy_core::network::Network`]), the inference path of its format (Q-values, the greedy
/// action, the saturation count). Returns whether the file was accepted.
pub fn model_bytes(data: &[u8]) -> bool {
    let Ok(view) = ModelView::from_bytes(data) else {
        return false;
    };
    let _ = view.normalisation::<8>();
    let _ = view.model_id();
    if let Ok(net) = load_network(data) {
        for s in &STATES {
            let _ = net.q_values(s);
            let _ = net.action(s);
            let _ = net.answer(s, false).clamps;
        }
    }
    true
}

/// `data` as a checkpoint body behind a valid magic and checksum, for the recipe its first
/// byte picks: the fuzzer then explores the decoder instead of the checksum.
pub fn checkpoint_body(data: &[u8]) -> bool {
    let Some((&pick, body)) = data.split_first() else {
        return false;
    };
    let magic = if pick & 1 == 0 {
        FITTED_MAGIC
    } else {
        CHECKPOINT_MAGIC
    };
    let mut file = Vec::with_capacity(12 + body.len());
    file.extend_from_slice(magic);
    file.extend_from_slice(&policy_core::model::crc32(body).to_le_bytes());
    file.extend_from_slice(body);
    checkpoint_bytes(&file)
}

/// Decodes `data` as either recipe's checkpoint and, when it decodes, rebuilds the trainer
/// around it (which validates the state). Returns whether a trainer was rebuilt.
pub fn checkpoint_bytes(data: &[u8]) -> bool {
    let dist = NoiseDist::Gaussian { cov: 0.15 };
    let Ok(samples) = dist.generate(64, 1) else {
        return false;
    };
    let generator = crate::env::SceneGenerator::Authors;
    let mut rebuilt = false;
    if let Ok(state) = decode_with::<FittedState>(data, FITTED_MAGIC) {
        rebuilt |= FittedTrainer::from_state(
            state,
            generator.clone(),
            samples.clone(),
            NoiseSource::Dist(dist),
        )
        .is_ok();
    }
    if let Ok(state) = decode_with::<TrainerState>(data, CHECKPOINT_MAGIC) {
        rebuilt |=
            crate::train::Trainer::from_state(state, generator, samples, NoiseSource::Dist(dist))
                .is_ok();
    }
    rebuilt
}
