//! The `format-*` features: a build runs exactly the weight formats it names and refuses the
//! others with `ModelError::FormatNotBuilt`, naming the format. With the default features
//! every format is built; CI also runs this file in a one-format build
//! (`--no-default-features --features std,format-i8`), as a firmware image links it.

use policy_core::model::{ModelError, ModelView};
use policy_core::network::{is_built, Network};
use policy_core::query::Policy;

const FIXTURES: [&[u8]; 6] = [
    include_bytes!("../../fixtures/dqn-f32.wdrq"),
    include_bytes!("../../fixtures/dqn-i16.wdrq"),
    include_bytes!("../../fixtures/dqn-i8.wdrq"),
    include_bytes!("../../fixtures/dqn-i8a16.wdrq"),
    include_bytes!("../../fixtures/placeholder-i8o16.wdrq"),
    include_bytes!("../../fixtures/dqn-i8a16o16.wdrq"),
];

#[test]
fn a_build_runs_the_formats_it_names_and_refuses_the_rest() {
    let mut built = 0;
    for bytes in FIXTURES {
        let view = ModelView::from_bytes(bytes).unwrap();
        let quant = view.header().quant;
        let feature_on = match quant.name() {
            "f32" => cfg!(feature = "format-f32"),
            "i16" => cfg!(feature = "format-i16"),
            "i8" | "i8a16" => cfg!(feature = "format-i8"),
            "i8o16" | "i8a16o16" => cfg!(feature = "format-i8o16"),
            other => panic!("a format this test does not know: {other}"),
        };
        assert_eq!(is_built(quant), feature_on, "{}", quant.name());
        match (Network::from_view(&view), Policy::from_view(view.clone())) {
            (Ok(net), Ok(_)) => {
                assert!(feature_on, "{} ran without its feature", quant.name());
                let q = net.q_values(&[0.5; 8]);
                assert!(q.iter().all(|v| v.is_finite()), "{}: {q:?}", quant.name());
                built += 1;
            }
            (Err(a), Err(b)) => {
                assert!(!feature_on, "{}: {a}", quant.name());
                assert_eq!(a, b);
                assert_eq!(
                    a,
                    ModelError::FormatNotBuilt {
                        format: quant.name()
                    }
                );
                assert!(a.to_string().contains(quant.name()), "{a}");
            }
            (a, b) => panic!("Network {a:?} and Policy {:?} disagree", b.map(|_| ())),
        }
    }
    let expected = [
        cfg!(feature = "format-f32"),
        cfg!(feature = "format-i16"),
        cfg!(feature = "format-i8"),
        cfg!(feature = "format-i8"),
        cfg!(feature = "format-i8o16"),
        cfg!(feature = "format-i8o16"),
    ]
    .iter()
    .filter(|on| **on)
    .count();
    assert_eq!(built, expected);
}
