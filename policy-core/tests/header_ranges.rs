//! Header values that are finite but absurd: CRC-valid files whose normalisation, dynamics,
//! reward or quantization scales would give non-finite Q-values (or rewards and Lipschitz
//! constants) are refused by the reader and the writer, each with a variant naming the field
//! and the limit; the limits themselves keep every accepted state's Q-values finite.

mod common;

use common::{f32_model, random_layers, Rng};
use policy_core::dynamics::DynamicsError;
use policy_core::model::{
    encode_unvalidated, f32_sum_bounds, Architecture, ModelError, ModelView, OwnedModel,
    QuantScales, ENVELOPE_HEAD, MAX_F32_WEIGHT, MAX_INPUTS, MAX_NORMALISED_INPUT, MAX_UNITS,
};
use policy_core::network::INPUTS;
use policy_core::quantize::{quantize, Target};
use policy_core::query::Policy;
use policy_core::reward::RewardError;

const SMALL: Architecture = Architecture {
    inputs: 8,
    hidden1: 6,
    hidden2: 5,
    outputs: 9,
};

fn base() -> OwnedModel {
    let mut rng = Rng(11);
    f32_model(SMALL, &random_layers(SMALL, &mut rng))
}

/// `edit` applied to a valid model, written without the writer's checks: a CRC-valid file
/// only the reader's validation stands between and the Q-values.
fn edited(edit: impl FnOnce(&mut OwnedModel)) -> (OwnedModel, Vec<u8>) {
    let mut m = base();
    edit(&mut m);
    let bytes = encode_unvalidated(&m.body()).unwrap();
    (m, bytes)
}

/// The reader and the writer both refuse the edit with the same error (compared as text: a
/// NaN value is not equal to itself).
fn refused(edit: impl FnOnce(&mut OwnedModel)) -> ModelError {
    let (m, bytes) = edited(edit);
    let read = ModelView::from_bytes(&bytes).unwrap_err();
    assert_eq!(m.encode().unwrap_err().to_string(), read.to_string());
    read
}

#[test]
fn a_normalisation_that_reaches_beyond_the_limit_is_refused_naming_field_and_limit() {
    let e = refused(|m| m.header.norm_scale[3] = 3e38);
    assert!(
        matches!(
            e,
            ModelError::NormalisationOutOfRange {
                field: "norm_scale",
                input: 3,
                value: 3e38,
                ..
            }
        ),
        "{e:?}"
    );
    let text = e.to_string();
    assert!(
        text.starts_with("norm_scale[3] = 3e38: |(s - offset) * scale| over the accepted state")
            && text.ends_with("must not exceed 1e6"),
        "{text}"
    );
    // An offset far from the map with a sane scale: the offset is what is wrong.
    let e = refused(|m| m.header.norm_offset[2] = 1e30);
    assert!(
        matches!(
            e,
            ModelError::NormalisationOutOfRange {
                field: "norm_offset",
                input: 2,
                value: 1e30,
                ..
            }
        ),
        "{e:?}"
    );
    // Just past the limit on the paper map (accepted range [-20, 20]) and just within it.
    let e = refused(|m| m.header.norm_scale[0] = 2.0 * MAX_NORMALISED_INPUT / 20.0);
    assert!(matches!(
        e,
        ModelError::NormalisationOutOfRange { input: 0, .. }
    ));
    let (_, bytes) = edited(|m| m.header.norm_scale[0] = -MAX_NORMALISED_INPUT / 20.0);
    assert!(ModelView::from_bytes(&bytes).is_ok());
}

#[test]
fn finite_but_absurd_dynamics_and_rewards_are_refused() {
    let e = refused(|m| m.header.dynamics.a[(0, 0)] = 1e30);
    assert!(
        matches!(
            e,
            ModelError::Dynamics(DynamicsError::TooLarge {
                field: "a",
                row: 0,
                col: 0,
                ..
            })
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("exceeds 1e6"), "{e}");
    let e = refused(|m| m.header.reward.r_goal = 3e38);
    assert!(
        matches!(
            e,
            ModelError::Reward(RewardError::TooLarge {
                field: "r_goal",
                ..
            })
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("`r_goal` = 3e38 exceeds 1e6"), "{e}");
    let e = refused(|m| m.header.reward.delta = 1e-30);
    assert!(
        matches!(e, ModelError::Reward(RewardError::InvalidDelta { .. })),
        "{e:?}"
    );
    let e = refused(|m| m.header.reward.scale = -1e20);
    assert!(
        matches!(e, ModelError::Reward(RewardError::InvalidScale { .. })),
        "{e:?}"
    );
}

#[test]
fn an_f32_file_carries_exactly_the_unit_scales() {
    for (field, value) in [("output", f32::NAN), ("input", 2.0), ("hidden2", 0.0)] {
        let e = refused(|m| match field {
            "output" => m.header.scales.output = value,
            "input" => m.header.scales.input = value,
            _ => m.header.scales.hidden2 = value,
        });
        assert!(
            matches!(e, ModelError::InvalidQuantScale { field: f, format: "f32", .. } if f == field),
            "{e:?}"
        );
        assert!(
            e.to_string()
                .contains("an f32 file carries the unit scales"),
            "{e}"
        );
    }
    assert_eq!(base().header.scales, QuantScales::UNIT);
}

#[test]
fn an_integer_file_has_positive_finite_scales() {
    let good = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/dqn-i8.wdrq"
    ))
    .unwrap();
    let view = ModelView::from_bytes(&good).unwrap();
    for bad in [0.0, -1.0, f32::NAN, f32::INFINITY, 3e38] {
        let mut m = OwnedModel::from_view(&view);
        m.header.scales.hidden1 = bad;
        let bytes = encode_unvalidated(&m.body()).unwrap();
        let e = ModelView::from_bytes(&bytes).unwrap_err();
        assert!(
            matches!(
                e,
                ModelError::InvalidQuantScale {
                    field: "hidden1",
                    format: "i8",
                    ..
                }
            ),
            "{bad}: {e:?}"
        );
        assert!(e.to_string().contains("positive and at most 1e29"), "{e}");
    }
}

#[test]
fn bytes_after_the_body_inside_a_valid_payload_are_named_as_such() {
    let good = base().encode().unwrap();
    let mut payload = good[ENVELOPE_HEAD..good.len() - 4].to_vec();
    payload.extend_from_slice(&[0, 0, 0]);
    let mut file = good[..6].to_vec();
    file.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    file.extend_from_slice(&payload);
    file.extend_from_slice(&policy_core::model::crc32(&payload).to_le_bytes());
    let e = ModelView::from_bytes(&file).unwrap_err();
    assert_eq!(e, ModelError::TrailingPayload { extra: 3 });
    let text = e.to_string();
    assert!(
        text.contains("3 unexpected bytes after the model body"),
        "{text}"
    );
    assert!(!text.contains("after the checksum"), "{text}");
}

#[test]
fn the_limits_keep_every_accepted_state_finite() {
    // The documented bound chain, for the widest network a file may declare.
    let bounds = f32_sum_bounds(MAX_INPUTS, MAX_UNITS);
    assert!(
        bounds.iter().all(|&b| b < f64::from(f32::MAX) / 1e5),
        "{bounds:?}"
    );
    // The paper network with every weight and bias at +MAX_F32_WEIGHT and the widest scale
    // the validation lets through: every corner of the accepted box answers finite Q-values.
    let arch = Architecture::PAPER;
    let layers: Vec<(Vec<f32>, Vec<f32>)> = arch
        .layer_dims()
        .iter()
        .map(|&(i, o)| (vec![MAX_F32_WEIGHT; i * o], vec![MAX_F32_WEIGHT; o]))
        .collect();
    let mut m = f32_model(arch, &layers);
    for (o, s) in m
        .header
        .norm_offset
        .iter_mut()
        .zip(m.header.norm_scale.iter_mut())
    {
        *o = 0.0;
        *s = MAX_NORMALISED_INPUT / 20.0;
    }
    let bytes = m.encode().unwrap();
    let policy = Policy::from_bytes(&bytes).unwrap();
    let (lo, hi) = policy.state_range();
    for corner in 0..(1u32 << INPUTS) {
        let s: [f32; INPUTS] =
            core::array::from_fn(|i| if corner >> i & 1 == 1 { hi[i] } else { lo[i] });
        let reply = policy.answer(&s, 0).unwrap();
        assert!(reply.answer.q.iter().all(|q| q.is_finite()), "{s:?}");
    }
}

#[test]
fn the_quantizer_names_a_factor_it_cannot_represent() {
    // Only the trusted reader takes this file; the quantizer must still say what is wrong.
    let (_, bytes) = edited(|m| m.header.norm_scale[3] = 3e38);
    let view = ModelView::from_trusted_bytes(&bytes).unwrap();
    let states: Vec<[f32; 8]> = (0..16).map(|k| [k as f32 * 0.5; 8]).collect();
    let refs: Vec<&[f32]> = states.iter().map(|s| s.as_slice()).collect();
    let e = quantize(&view, Target::Int8 { activation_bits: 8 }, &refs).unwrap_err();
    assert_eq!(e, ModelError::NonFiniteCalibration { input: 3 });
    let text = e.to_string();
    assert!(
        text.starts_with("cannot quantize: a calibration state normalises input 3")
            && !text.contains("bytes needed"),
        "{text}"
    );
    // A scale so small that no multiplier and shift reach it: the record's factor is named.
    let (_, bytes) = edited(|m| m.header.norm_scale[5] = 1e-30);
    let view = ModelView::from_bytes(&bytes).unwrap();
    let e = quantize(&view, Target::Int8 { activation_bits: 8 }, &refs).unwrap_err();
    assert!(
        matches!(
            e,
            ModelError::Unquantizable {
                part: "input",
                index: 5,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .starts_with("cannot quantize: input 5's requantization factor"),
        "{e}"
    );
}
