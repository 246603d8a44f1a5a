//! The model file: round trips, one error variant per kind of damage, and no panics on any bytes.

mod common;

use common::{f32_model, random_layers, reference_q, Rng};
use policy_core::model::{Architecture, ModelError, ModelView, OwnedModel, FORMAT_VERSION};
use proptest::prelude::*;

const SMALL: Architecture = Architecture {
    inputs: 8,
    hidden1: 6,
    hidden2: 5,
    outputs: 9,
};

fn small_file(seed: u64) -> Vec<u8> {
    let mut rng = Rng(seed);
    let layers = random_layers(SMALL, &mut rng);
    f32_model(SMALL, &layers).encode().unwrap()
}

#[test]
fn paper_network_round_trips_and_matches_f64_reference() {
    let mut rng = Rng(1);
    let layers = random_layers(Architecture::PAPER, &mut rng);
    let bytes = f32_model(Architecture::PAPER, &layers).encode().unwrap();
    let view = ModelView::from_bytes(&bytes).unwrap();
    let net = view.f32_mlp::<8, 150, 150, 9>().unwrap();
    for _ in 0..200 {
        let state: [f32; 8] = core::array::from_fn(|_| rng.uniform(-10.0, 10.0));
        let q = net.q_values(&state);
        let reference = reference_q(&layers, &state);
        for (a, b) in q.iter().zip(&reference) {
            assert!(
                (*a as f64 - b).abs() <= 1e-4 * (1.0 + b.abs()),
                "{a} vs {b}"
            );
        }
        // The dispatched (possibly FMA) path and the portable path agree closely.
        let portable = net.q_values_portable(&state);
        for (a, b) in q.iter().zip(&portable) {
            assert!((a - b).abs() <= 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
        }
        let greedy = net.act(&state);
        assert_eq!(greedy.q, q);
        assert!(q.iter().all(|&v| v <= q[greedy.action]));
    }
}

#[test]
fn envelope_damage_gets_its_own_error() {
    let good = small_file(3);
    assert!(ModelView::from_bytes(&good).is_ok());

    for cut in [0, 5, 9, 10, good.len() / 2, good.len() - 1] {
        assert!(
            matches!(
                ModelView::from_bytes(&good[..cut]),
                Err(ModelError::Truncated { .. })
            ),
            "cut at {cut}"
        );
    }
    let mut magic = good.clone();
    magic[0] ^= 0x20;
    assert_eq!(ModelView::from_bytes(&magic), Err(ModelError::BadMagic));

    let mut version = good.clone();
    version[4..6].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
    assert_eq!(
        ModelView::from_bytes(&version),
        Err(ModelError::UnsupportedVersion {
            found: FORMAT_VERSION + 1
        })
    );

    let mut trailing = good.clone();
    trailing.push(0);
    assert_eq!(
        ModelView::from_bytes(&trailing),
        Err(ModelError::TrailingBytes { extra: 1 })
    );

    // Every single-bit flip inside the payload or the checksum is caught by the CRC.
    for byte in (10..good.len()).step_by(7) {
        let mut flipped = good.clone();
        flipped[byte] ^= 1 << (byte % 8);
        assert!(
            matches!(
                ModelView::from_bytes(&flipped),
                Err(ModelError::ChecksumMismatch { .. })
            ),
            "flip at byte {byte}"
        );
    }
}

#[test]
fn wrong_shape_and_wrong_scheme_are_reported() {
    let bytes = small_file(4);
    let view = ModelView::from_bytes(&bytes).unwrap();
    assert_eq!(
        view.f32_mlp::<8, 150, 150, 9>().unwrap_err(),
        ModelError::ShapeMismatch {
            field: "hidden1",
            expected: 150,
            found: 6
        }
    );
    assert!(view.f32_mlp::<8, 6, 5, 9>().is_ok());
    assert!(matches!(
        view.fixed_mlp::<policy_core::fixed::Int8, 8, 6, 5, 9>(),
        Err(ModelError::WrongQuantization { expected: "i8", .. })
    ));
}

/// A valid file whose one weight equal to a sentinel is replaced by `bad`, CRC fixed, as a
/// damaged or hostile writer would leave it.
fn patched_file(bad: f32) -> Vec<u8> {
    let mut rng = Rng(5);
    let mut layers = random_layers(SMALL, &mut rng);
    let sentinel = 1234.5f32;
    layers[1].0[3] = sentinel;
    let mut bytes = f32_model(SMALL, &layers).encode().unwrap();
    let at = bytes
        .windows(4)
        .position(|w| w == sentinel.to_le_bytes())
        .unwrap();
    bytes[at..at + 4].copy_from_slice(&bad.to_le_bytes());
    let end = bytes.len() - 4;
    let crc = policy_core::model::crc32(&bytes[policy_core::model::ENVELOPE_HEAD..end]);
    bytes[end..].copy_from_slice(&crc.to_le_bytes());
    bytes
}

#[test]
fn non_finite_and_extreme_weights_are_rejected_at_load_and_never_written() {
    for bad in [f32::NAN, f32::INFINITY, -3e38, 2e6] {
        let err = ModelView::from_bytes(&patched_file(bad)).unwrap_err();
        assert_eq!(
            err,
            ModelError::WeightOutOfRange {
                layer: 1,
                part: "weights",
                index: 3
            },
            "{bad}"
        );
        assert!(err.to_string().contains("layer 1 weights value 3"), "{err}");
    }
    assert!(ModelView::from_bytes(&patched_file(-1e6)).is_ok());
    let mut rng = Rng(5);
    let mut layers = random_layers(SMALL, &mut rng);
    layers[2].1[0] = f32::NAN;
    assert_eq!(
        f32_model(SMALL, &layers).encode().unwrap_err(),
        ModelError::WeightOutOfRange {
            layer: 2,
            part: "bias",
            index: 0
        }
    );
}

#[test]
fn a_header_with_an_invalid_scene_reward_dynamics_or_training_record_is_refused() {
    let mut rng = Rng(7);
    let layers = random_layers(SMALL, &mut rng);
    let base = f32_model(SMALL, &layers);
    let mut bad_scene = base.clone();
    bad_scene.header.scene.bounds.lo.x = f32::NAN;
    let mut bad_reward = base.clone();
    bad_reward.header.reward.delta = 0.0;
    let mut bad_dynamics = base.clone();
    bad_dynamics.header.dynamics.a[(0, 0)] = f32::INFINITY;
    let mut bad_gamma = base.clone();
    bad_gamma.header.training.gamma = 1.5;
    let mut bad_eps = base.clone();
    bad_eps.header.training.epsilon = f32::NAN;
    for (model, what) in [
        (bad_scene, "scene"),
        (bad_reward, "reward"),
        (bad_dynamics, "dynamics"),
        (bad_gamma, "gamma"),
        (bad_eps, "epsilon"),
    ] {
        let err = model.encode().unwrap_err();
        assert!(err.to_string().contains(what), "{what}: {err}");
    }
}

#[test]
fn blob_length_mismatch_is_refused_by_the_writer() {
    let mut rng = Rng(6);
    let mut layers = random_layers(SMALL, &mut rng);
    layers[2].1.pop();
    assert!(matches!(
        f32_model(SMALL, &layers).encode(),
        Err(ModelError::ShapeMismatch {
            field: "layer 2 bias",
            ..
        })
    ));
}

#[test]
fn writer_into_a_slice_matches_the_allocating_writer() {
    let mut rng = Rng(8);
    let layers = random_layers(SMALL, &mut rng);
    let model = f32_model(SMALL, &layers);
    let bytes = model.encode().unwrap();
    let mut buf = vec![0u8; bytes.len() + 100];
    let n = policy_core::model::encode_into(&model.body(), &mut buf).unwrap();
    assert_eq!(&buf[..n], &bytes[..]);
    let mut small = vec![0u8; bytes.len() - 1];
    assert!(matches!(
        policy_core::model::encode_into(&model.body(), &mut small),
        Err(ModelError::Encode { .. })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn write_then_read_round_trips(seed in any::<u64>(), h1 in 1u16..20, h2 in 1u16..20, outs in 1u16..12) {
        let arch = Architecture { inputs: 8, hidden1: h1, hidden2: h2, outputs: outs };
        let mut rng = Rng(seed);
        let layers = random_layers(arch, &mut rng);
        let model = f32_model(arch, &layers);
        let bytes = model.encode().unwrap();
        let view = ModelView::from_bytes(&bytes).unwrap();
        prop_assert_eq!(view.body(), &model.body());
    }

    #[test]
    fn from_bytes_never_panics_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = ModelView::from_bytes(&bytes);
        let mut with_magic = b"WDRQ\x01\x00".to_vec();
        with_magic.extend_from_slice(&bytes);
        let _ = ModelView::from_bytes(&with_magic);
    }

    #[test]
    fn from_bytes_never_panics_on_damaged_payloads(seed in any::<u64>(), edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
        // Re-sealing the CRC after the edit drives the damage past the checksum into the decoder.
        let mut bytes = small_file(seed);
        let payload_len = bytes.len() - 14;
        for (at, v) in edits {
            bytes[10 + at % payload_len] = v;
        }
        let crc = policy_core::model::crc32(&bytes[10..10 + payload_len]).to_le_bytes();
        let n = bytes.len();
        bytes[n - 4..].copy_from_slice(&crc);
        if let Ok(view) = ModelView::from_bytes(&bytes) {
            if let Ok(net) = view.f32_mlp::<8, 6, 5, 9>() {
                let _ = net.q_values(&[1.0; 8]);
            }
        }
    }
}

#[test]
fn version_1_float_models_still_read_but_integer_ones_ask_for_a_re_export() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
    let as_v1 = |name: &str| {
        let mut bytes = std::fs::read(root.join(name)).unwrap();
        bytes[4..6].copy_from_slice(&1u16.to_le_bytes());
        bytes
    };
    // The float layout did not change in version 2, so a version 1 float file is the same model.
    let f32_v1 = as_v1("placeholder-f32.wdrq");
    let view = ModelView::from_bytes(&f32_v1).unwrap();
    assert!(view.f32_mlp::<8, 150, 150, 9>().is_ok());
    for name in ["placeholder-i8.wdrq", "placeholder-i16.wdrq"] {
        let err = ModelView::from_bytes(&as_v1(name)).unwrap_err();
        assert_eq!(
            err,
            ModelError::ObsoleteIntegerLayout { found: 1 },
            "{name}"
        );
        assert!(err.to_string().contains("re-export"), "{err}");
    }
    assert!(matches!(
        ModelView::from_bytes(&{
            let mut b = f32_v1.clone();
            b[4..6].copy_from_slice(&0u16.to_le_bytes());
            b
        }),
        Err(ModelError::UnsupportedVersion { found: 0 })
    ));
}

#[test]
fn an_owned_copy_of_a_file_encodes_to_the_same_bytes() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
    for name in [
        "placeholder-f32.wdrq",
        "placeholder-i8.wdrq",
        "placeholder-i16.wdrq",
        "placeholder-i8o16.wdrq",
        "placeholder-i8a16o16.wdrq",
    ] {
        let bytes = std::fs::read(root.join(name)).unwrap();
        let view = ModelView::from_bytes(&bytes).unwrap();
        let owned = OwnedModel::from_view(&view);
        assert_eq!(&owned.body(), view.body(), "{name}");
        assert_eq!(owned.encode().unwrap(), bytes, "{name}");
    }
}

/// An int16 output layer behind int8 hidden layers: only its own accessor opens it, and its
/// layer-2 blobs must have the int16 layout.
#[test]
fn wide_output_files_have_their_own_accessor_and_layout() {
    use policy_core::fixed::{Int16, Int8};
    use policy_core::header::Quantization;

    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
    let bytes = std::fs::read(root.join("placeholder-i8a16o16.wdrq")).unwrap();
    let view = ModelView::from_bytes(&bytes).unwrap();
    assert_eq!(
        view.header().quant,
        Quantization::Int8WideOutput {
            activation_bits: 16
        }
    );
    assert_eq!(view.header().quant.name(), "i8a16o16");
    assert_eq!(view.body().layers[2].weights.len(), 2 * 150 * 9);
    let wide = view.wide_output_mlp::<8, 150, 150, 9>().unwrap();
    // The either-output accessor picks the same network.
    let any = view.int8_network::<8, 150, 150, 9>().unwrap();
    assert!(matches!(
        any,
        policy_core::fixed::Int8Network::WideOutput(_)
    ));
    let s = [1 << 16, -2 << 16, 6 << 16, 5 << 16, -3 << 16, 0, 3 << 16, 0];
    assert_eq!(any.q_values(&s), wide.q_values(&s));
    assert_eq!(any.q_values_portable(&s), wide.q_values_portable(&s));
    assert!(matches!(
        view.fixed_mlp::<Int8, 8, 150, 150, 9>(),
        Err(ModelError::WrongQuantization {
            expected: "i8",
            found: "i8a16o16"
        })
    ));
    assert!(matches!(
        view.fixed_mlp::<Int16, 8, 150, 150, 9>(),
        Err(ModelError::WrongQuantization {
            expected: "i16",
            ..
        })
    ));
    let i8_bytes = std::fs::read(root.join("placeholder-i8a16.wdrq")).unwrap();
    let i8_view = ModelView::from_bytes(&i8_bytes).unwrap();
    assert!(matches!(
        i8_view.int8_network::<8, 150, 150, 9>(),
        Ok(policy_core::fixed::Int8Network::Int8(_))
    ));
    assert!(matches!(
        i8_view.wide_output_mlp::<8, 150, 150, 9>(),
        Err(ModelError::WrongQuantization {
            expected: "i8o16",
            found: "i8a16"
        })
    ));
    // An all-int8 body under a wide-output header: layer 2 is half the size it must be.
    let mut relabelled = OwnedModel::from_view(&i8_view);
    relabelled.header.quant = Quantization::Int8WideOutput {
        activation_bits: 16,
    };
    assert!(matches!(
        relabelled.encode(),
        Err(ModelError::ShapeMismatch {
            field: "layer 2 weights",
            expected: 2700,
            found: 1350
        })
    ));
}
