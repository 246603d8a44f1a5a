//! `network::Network` over the checked-in fixtures of every format: the same answers as the
//! format's own inference path, the argmax taken over integers, terminal states answered with
//! the null action, and corrupt files refused.

use policy_core::actions::{policy_action, NULL_ACTION};
use policy_core::fixed::{to_q16, Int16};
use policy_core::model::{ModelError, ModelView};
use policy_core::network::{Network, INPUTS};

const FIXTURES: [(&str, &[u8]); 6] = [
    ("f32", include_bytes!("../../fixtures/dqn-f32.wdrq")),
    ("i16", include_bytes!("../../fixtures/dqn-i16.wdrq")),
    ("i8", include_bytes!("../../fixtures/dqn-i8.wdrq")),
    ("i8a16", include_bytes!("../../fixtures/dqn-i8a16.wdrq")),
    // No trained i8o16 file exists; the placeholder is the format's fixture.
    (
        "i8o16",
        include_bytes!("../../fixtures/placeholder-i8o16.wdrq"),
    ),
    (
        "i8a16o16",
        include_bytes!("../../fixtures/dqn-i8a16o16.wdrq"),
    ),
];

fn states() -> Vec<[f32; INPUTS]> {
    let mut x = 0x2545_f491_u32;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        (x >> 8) as f32 / 16_777_216.0 * 20.0 - 10.0
    };
    (0..200).map(|_| [(); INPUTS].map(|()| next())).collect()
}

#[test]
fn every_format_answers_as_its_own_inference_path() {
    for (name, bytes) in FIXTURES {
        let view = ModelView::from_bytes(bytes).unwrap();
        let net = Network::from_bytes(bytes).unwrap();
        let scale = view.header().scales.output;
        for s in states() {
            let answer = net.answer(&s, false);
            let q16 = s.map(to_q16);
            let (want_q, want_action, want_clamps) = match name {
                "f32" => {
                    let q = view.f32_mlp::<8, 150, 150, 9>().unwrap().q_values(&s);
                    (q, policy_action(&q, false), 0)
                }
                "i16" => {
                    let out = view
                        .fixed_mlp::<Int16, 8, 150, 150, 9>()
                        .unwrap()
                        .q_values(&q16);
                    (
                        out.q.map(|v| v as f32 * scale),
                        policy_action(&out.q, false),
                        out.clamps,
                    )
                }
                _ => {
                    let out = view
                        .int8_network::<8, 150, 150, 9>()
                        .unwrap()
                        .q_values(&q16);
                    (
                        out.q.map(|v| v as f32 * scale),
                        policy_action(&out.q, false),
                        out.clamps,
                    )
                }
            };
            assert_eq!(answer.q, want_q, "{name}");
            assert_eq!(answer.action, want_action, "{name}");
            assert_eq!(answer.clamps, want_clamps, "{name}");
            assert_eq!(net.q_values(&s), want_q);
            assert_eq!(net.action(&s), want_action);
            let terminal = net.answer(&s, true);
            assert_eq!(
                (terminal.action, terminal.q),
                (NULL_ACTION, want_q),
                "{name}"
            );
            assert_eq!(matches!(net, Network::F32(_)), name == "f32");
        }
    }
}

#[test]
fn a_damaged_file_has_no_network() {
    let mut bytes = FIXTURES[2].1.to_vec();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    assert!(matches!(
        Network::from_bytes(&bytes),
        Err(ModelError::ChecksumMismatch { .. })
    ));
    assert!(matches!(
        Network::from_bytes(&bytes[..10]),
        Err(ModelError::Truncated { .. })
    ));
}

#[test]
fn weight_formats_parse_from_and_print_as_their_names() {
    use policy_core::model::Quantization;
    for (q, name) in Quantization::ALL.iter().zip(Quantization::NAMES) {
        assert_eq!(q.name(), name);
        assert_eq!(name.parse::<Quantization>(), Ok(*q));
        assert_eq!(format!("{q}"), name);
        if let Some(target) = policy_core::quantize::Target::of(*q) {
            assert_eq!(target.quantization(), *q);
        } else {
            assert_eq!(*q, Quantization::F32);
        }
    }
    for bad in ["", "I8", "int8", "i8a8", "f64"] {
        let err = bad.parse::<Quantization>().unwrap_err();
        assert!(err.to_string().contains("i8a16o16"), "{bad}");
    }
}

#[test]
fn integer_answers_are_the_integers_behind_the_float_answers() {
    for (name, bytes) in FIXTURES {
        let net = Network::from_bytes(bytes).unwrap();
        for s in states() {
            let q16 = s.map(to_q16);
            match net.integer_answer(&q16, false) {
                None => assert_eq!(name, "f32", "only the float network has no integers"),
                Some(int) => {
                    let answer = net.answer(&s, false);
                    assert_eq!(answer.q, int.q.map(|v| v as f32 * int.scale), "{name}");
                    assert_eq!(answer.action, int.action, "{name}");
                    assert_eq!(answer.clamps, int.clamps, "{name}");
                    assert_eq!(net.integer_answer(&q16, true).unwrap().action, NULL_ACTION);
                }
            }
        }
        // On this host no kernel is picked, so the portable network is the network itself.
        let portable = net.portable();
        let s = states()[0];
        assert_eq!(portable.answer(&s, false), net.answer(&s, false), "{name}");
    }
}
