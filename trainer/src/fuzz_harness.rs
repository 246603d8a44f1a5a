//! What the fuzz targets in `fuzz/` run, kept here so the stable test suite replays the same
//! code over a corpus (`trainer/tests/fuzz_replay.rs`).
//!
//! Each function must return normally for any input: a panic is the bug being looked for.

use policy_core::model::{encode_unvalidated, ModelView, OwnedModel};
use policy_core::network::INPUTS;
use policy_core::query::Policy;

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

/// Finite values a hostile or damaged header may hold: the edges of `f32`, its smallest
/// normal and subnormal numbers, and the round numbers around the validation's limits.
pub const EXTREME_FINITE: [f32; 14] = [
    f32::MAX,
    f32::MIN,
    3e38,
    -1e30,
    1e20,
    1e7,
    1e6,
    -1e6,
    1e-6,
    f32::MIN_POSITIVE,
    -1e-30,
    1e-45,
    0.0,
    -0.0,
];

/// How many header floats [`header_floats`] can set.
pub const HEADER_FLOATS: usize = 2 * policy_core::model::MAX_INPUTS + 8 + 6 + 4 + 2 + 7;

/// Sets header float number `field` (of [`HEADER_FLOATS`], taken modulo) of `m` to `value`;
/// a normalisation entry beyond the file's inputs is left alone.
fn set_header_float(m: &mut OwnedModel, field: usize, value: f32) {
    let h = &mut m.header;
    let n = policy_core::model::MAX_INPUTS;
    let field = field % HEADER_FLOATS;
    let set = |v: &mut [f32], i: usize| {
        if let Some(x) = v.get_mut(i) {
            *x = value;
        }
    };
    match field {
        f if f < n => set(&mut h.norm_offset, f),
        f if f < 2 * n => set(&mut h.norm_scale, f - n),
        f if f < 2 * n + 4 => h.dynamics.a[f - 2 * n] = value,
        f if f < 2 * n + 8 => h.dynamics.b[f - 2 * n - 4] = value,
        f => match f - 2 * n - 8 {
            0 => h.reward.r_travel = value,
            1 => h.reward.r_goal = value,
            2 => h.reward.r_obs = value,
            3 => h.reward.delta = value,
            4 => h.reward.scale = value,
            5 => h.reward.goal_center_frac = value,
            6 => h.scales.input = value,
            7 => h.scales.hidden1 = value,
            8 => h.scales.hidden2 = value,
            9 => h.scales.output = value,
            10 => h.training.epsilon = value,
            11 => h.training.gamma = value,
            12 => h.scene.bounds.lo.x = value,
            13 => h.scene.bounds.lo.y = value,
            14 => h.scene.bounds.hi.x = value,
            15 => h.scene.bounds.hi.y = value,
            16 => h.scene.goal.center.x = value,
            17 => h.scene.goal.center.y = value,
            _ => h.scene.goal.radius = value,
        },
    }
}

/// `model` (a valid file) with header floats set from `data`, re-framed with a valid checksum
/// but without the writer's checks, then read like any file. Each 5-byte chunk of `data`
/// names a field and a value (its 4 bytes as an `f32`; a non-finite one is replaced by one of
/// [`EXTREME_FINITE`]). The reader must refuse the result with an error, or every state of the
/// accepted range (its corners, its centre, and points `data` picks) must get finite
/// Q-values: a panic or a non-finite answer is the bug. Returns whether the file was accepted.
pub fn header_floats(model: &[u8], data: &[u8]) -> bool {
    let Ok(view) = ModelView::from_bytes(model) else {
        return false;
    };
    let mut m = OwnedModel::from_view(&view);
    for chunk in data.chunks_exact(5) {
        let raw = f32::from_le_bytes([chunk[1], chunk[2], chunk[3], chunk[4]]);
        let value = if raw.is_finite() {
            raw
        } else {
            EXTREME_FINITE[usize::from(chunk[1]) % EXTREME_FINITE.len()]
        };
        set_header_float(&mut m, usize::from(chunk[0]), value);
    }
    let Ok(bytes) = encode_unvalidated(&m.body()) else {
        return false;
    };
    let Ok(policy) = Policy::from_bytes(&bytes) else {
        return false;
    };
    let (lo, hi) = policy.state_range();
    let mut states: Vec<[f32; INPUTS]> =
        vec![lo, hi, std::array::from_fn(|i| (lo[i] + hi[i]) * 0.5)];
    states.extend(data.chunks_exact(INPUTS).take(16).map(|c| {
        std::array::from_fn(|i| {
            (lo[i] + (hi[i] - lo[i]) * f32::from(c[i]) / 255.0).clamp(lo[i], hi[i])
        })
    }));
    for s in &states {
        match policy.answer(s, 0) {
            Ok(reply) => assert!(
                reply.answer.q.iter().all(|q| q.is_finite()),
                "an accepted model answered non-finite Q-values {:?} for {s:?}",
                reply.answer.q
            ),
            Err(refusal) => panic!("an accepted model refused the accepted state {s:?}: {refusal}"),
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
