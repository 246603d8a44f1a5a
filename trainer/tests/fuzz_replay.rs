//! The fuzz targets' harness (`trainer::fuzz_harness`, driven by cargo-fuzz in `fuzz/`),
//! replayed on stable over a deterministic corpus: the checked-in fixtures, files in
//! `fuzz/corpus/`, and seeded mutations of both (byte flips with and without a repaired
//! checksum, truncations). A panic anywhere fails the test.

use std::path::{Path, PathBuf};

use policy_core::model::{crc32, ENVELOPE_HEAD};
use rand::RngExt;
use trainer::fitted::{FittedConfig, FittedTrainer};
use trainer::fuzz_harness::{
    checkpoint_body, checkpoint_bytes, header_floats, model_bytes, EXTREME_FINITE, HEADER_FLOATS,
};
use trainer::noise::{NoiseDist, NoiseSource};
use trainer::train::checkpoint::{encode_with, FITTED_MAGIC};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn files(dir: &Path, ext: Option<&str>) -> Vec<Vec<u8>> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter(|p| ext.is_none_or(|x| p.extension().is_some_and(|e| e == x)))
        .collect();
    paths.sort();
    paths.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// The mutations are the same on every run: a seeded stream.
struct Mix(trainer::env::SimRng);

impl Mix {
    fn below(&mut self, n: usize) -> usize {
        self.0.random_range(0..n.max(1))
    }
}

/// `count` mutants of `seed`: one to four bytes changed, the checksum repaired by `repair`
/// for every other mutant so the parser behind it is reached, and some truncations.
fn mutants(seed: &[u8], count: usize, salt: u64, repair: impl Fn(&mut [u8])) -> Vec<Vec<u8>> {
    let mut rng = Mix(trainer::env::episode_rng(salt, 0));
    let mut out = Vec::with_capacity(count);
    if seed.is_empty() {
        return out;
    }
    for k in 0..count {
        let mut m = seed.to_vec();
        if k % 10 == 9 {
            m.truncate(rng.below(seed.len()));
        } else {
            for _ in 0..1 + rng.below(4) {
                let i = rng.below(m.len());
                m[i] ^= 1 << rng.below(8);
                if rng.below(4) == 0 {
                    m[i] = [0x00, 0xff, 0x7f, 0x80][rng.below(4)];
                }
            }
            if k % 2 == 0 {
                repair(&mut m);
            }
        }
        out.push(m);
    }
    out
}

fn repair_model(m: &mut [u8]) {
    if m.len() >= ENVELOPE_HEAD + 4 {
        let end = m.len() - 4;
        let crc = crc32(&m[ENVELOPE_HEAD..end]);
        m[end..].copy_from_slice(&crc.to_le_bytes());
    }
}

fn repair_checkpoint(m: &mut [u8]) {
    if m.len() >= 12 {
        let crc = crc32(&m[12..]);
        m[8..12].copy_from_slice(&crc.to_le_bytes());
    }
}

#[test]
fn model_files_never_panic_the_parser_or_the_inference_paths() {
    let fixtures = files(&root().join("fixtures"), Some("wdrq"));
    assert!(fixtures.len() >= 5, "fixtures missing");
    for f in &fixtures {
        assert!(model_bytes(f), "a checked-in fixture was rejected");
    }
    let mut corpus = fixtures.clone();
    corpus.extend(files(&root().join("fuzz/corpus/model"), None));
    let (mut accepted, mut rejected) = (0, 0);
    for (i, seed) in corpus.iter().enumerate() {
        for m in mutants(seed, 400, i as u64, repair_model) {
            if model_bytes(&m) {
                accepted += 1;
            } else {
                rejected += 1;
            }
        }
    }
    // Both outcomes occur: flips in weights keep files valid, flips in the header do not.
    assert!(
        accepted > 0 && rejected > 0,
        "{accepted} accepted, {rejected} rejected"
    );
}

/// One edit of [`header_floats`]: header float `field` set to `value`.
fn edit(field: usize, value: f32) -> [u8; 5] {
    let v = value.to_le_bytes();
    [field as u8, v[0], v[1], v[2], v[3]]
}

#[test]
fn extreme_finite_header_floats_get_an_error_or_finite_q_values() {
    let fixture = |name: &str| std::fs::read(root().join("fixtures").join(name)).unwrap();
    let f32 = fixture("dqn-f32.wdrq");
    let i8 = fixture("dqn-i8.wdrq");
    // The documented absurd values, one field each: each file is refused.
    const NORM_SCALE_3: usize = 32 + 3;
    const DYNAMICS_A_0: usize = 64;
    const R_GOAL: usize = 72 + 1;
    const SCALES_OUTPUT: usize = 72 + 9;
    for (field, value) in [
        (NORM_SCALE_3, 3e38),
        (DYNAMICS_A_0, 1e30),
        (R_GOAL, 3e38),
        (SCALES_OUTPUT, 3e38),
    ] {
        for model in [&f32, &i8] {
            assert!(
                !header_floats(model, &edit(field, value)),
                "field {field} = {value} was accepted"
            );
        }
    }
    assert!(header_floats(&f32, &[]), "the fixture itself was refused");
    // Every field with every extreme value, then seeded runs of several edits at once.
    let (mut accepted, mut rejected) = (0, 0);
    for model in [&f32, &i8] {
        for field in 0..HEADER_FLOATS {
            for &value in &EXTREME_FINITE {
                if header_floats(model, &edit(field, value)) {
                    accepted += 1;
                } else {
                    rejected += 1;
                }
            }
        }
        let mut rng = Mix(trainer::env::episode_rng(77, 0));
        for _ in 0..300 {
            let data: Vec<u8> = (0..5 * (1 + rng.below(6)))
                .map(|_| rng.below(256) as u8)
                .collect();
            header_floats(model, &data);
        }
    }
    assert!(
        accepted > 0 && rejected > 0,
        "{accepted} accepted, {rejected} rejected"
    );
}

#[test]
fn checkpoints_never_panic_the_decoder_or_the_resume() {
    let dist = NoiseDist::Gaussian { cov: 0.15 };
    let mut config = FittedConfig::recipe(3);
    config.batch = 8;
    config.walkers = 4;
    config.atoms = 4;
    config.hidden = [6, 5];
    config.validate_every = 2;
    config.validate_episodes = 4;
    config.updates = 2;
    config.memory_batches = 2;
    let mut t = FittedTrainer::new(
        config,
        trainer::env::SceneGenerator::Authors,
        dist.generate(64, 1).unwrap(),
        NoiseSource::Dist(dist),
    )
    .unwrap();
    t.run(|_| Ok(())).unwrap();
    let seed = encode_with(FITTED_MAGIC, &t.state()).unwrap();
    assert!(checkpoint_bytes(&seed), "a real checkpoint was rejected");
    let mut rejected = 0;
    for m in mutants(&seed, 600, 1000, repair_checkpoint) {
        rejected += usize::from(!checkpoint_bytes(&m));
        // The fuzz target's own entry point: the body behind a repaired envelope.
        let _ = checkpoint_body(m.get(11..).unwrap_or_default());
    }
    assert!(rejected > 0);
    // The fuzzer's corpus holds inputs of its target, `checkpoint_body` (a recipe byte and a
    // body): each as it is, then mutated.
    for (i, body) in files(&root().join("fuzz/corpus/checkpoint"), None)
        .iter()
        .enumerate()
    {
        let _ = checkpoint_body(body);
        for m in mutants(body, 200, 2000 + i as u64, |_| {}) {
            let _ = checkpoint_body(&m);
        }
    }
}
