//! The workloads the benchmarks share: random transitions from generated scenes.

use policy_core::state::assemble;
use rand::RngExt;

use crate::env::{SceneGenerator, SimRng};
use crate::replay::SampleBatch;

/// `n` transitions from generated scenes' start positions with random movement actions: the
/// DR-target benchmarks' workload.
pub fn random_batch(
    generator: &SceneGenerator,
    rng: &mut SimRng,
    n: usize,
) -> Result<SampleBatch, String> {
    let mut batch = SampleBatch::default();
    for i in 0..n {
        let (scene, start) = generator.sample(rng, 20.0).map_err(|e| e.to_string())?;
        let s: [f32; 8] = assemble(&start, &scene);
        batch.indices.push(i);
        batch.states.extend_from_slice(&s);
        batch.next_states.extend_from_slice(&s);
        batch.actions.push(rng.random_range(0..8));
        batch.rewards.push(0.0);
        batch.terminals.push(false);
        batch.positions.extend_from_slice(&[start.x, start.y]);
        batch.weights.push(1.0);
    }
    Ok(batch)
}
