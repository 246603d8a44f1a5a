//! Regenerates the placeholder models in `fixtures/`:
//! `cargo run -p policy-core --example make_fixtures --features std`.
//!
//! The weights are deterministic pseudo-random numbers (He-uniform), marked
//! `Algorithm::Placeholder` in the header, so that firmware, host and tests have a real,
//! valid model file of the paper's shape before a trained one replaces them.

use std::path::Path;

use policy_core::dynamics::Dynamics;
use policy_core::model::{
    Algorithm, Architecture, ModelHeader, ModelView, OwnedModel, QuantScales, Quantization,
    TrainingMeta,
};
use policy_core::quantize::{quantize_with, QuantOptions, Target};
use policy_core::reward::RewardParams;
use policy_core::scene::{Point, Scene};
use policy_core::state::{assemble, InputNorm};

struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }
    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next()
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
    std::fs::create_dir_all(&out_dir)?;
    let mut rng = SplitMix(2024);
    let arch = Architecture::PAPER;
    let layers: Vec<(Vec<f32>, Vec<f32>)> = arch
        .layer_dims()
        .iter()
        .map(|&(n_in, n_out)| {
            let amp = (6.0 / n_in as f32).sqrt();
            let w = (0..n_in * n_out).map(|_| rng.uniform(-amp, amp)).collect();
            let b = (0..n_out).map(|_| rng.uniform(-0.05, 0.05)).collect();
            (w, b)
        })
        .collect();
    let scene = Scene::<2>::paper_default();
    let norm = InputNorm::<8>::for_bounds(&scene.bounds)?;
    let header = ModelHeader {
        arch,
        quant: Quantization::F32,
        scales: QuantScales::UNIT,
        norm_offset: norm.offset.iter().copied().collect(),
        norm_scale: norm.scale.iter().copied().collect(),
        scene: scene.to_spec(),
        reward: RewardParams::default(),
        dynamics: Dynamics::default(),
        training: TrainingMeta {
            algorithm: Algorithm::Placeholder,
            epsilon: 0.0,
            gamma: 0.9,
            seed: 2024,
            steps: 0,
            label: heapless::String::try_from("placeholder").map_err(|_| "label")?,
        },
    };
    let model = OwnedModel::from_f32(
        header,
        [0, 1, 2].map(|k| (layers[k].0.as_slice(), layers[k].1.as_slice())),
    );
    let f32_bytes = model.encode()?;
    let view = ModelView::from_bytes(&f32_bytes)?;

    // Calibrate on robot positions over the whole map for the fixture's scene.
    let calib: Vec<[f32; 8]> = (0..4096)
        .map(|_| {
            let p = Point::new(rng.uniform(-10.0, 10.0), rng.uniform(-10.0, 10.0));
            assemble(&p, &scene)
        })
        .collect();
    let calib_refs: Vec<&[f32]> = calib.iter().map(|s| s.as_slice()).collect();
    // The plain quantizer (max-abs scales, nearest rounding): these states come from one scene,
    // and the fitted steps overfit them. Measured on 5000 generator states, the fitted int16
    // placeholder agreed with float on 85.7% of actions, the plain one on 99.99%.
    let plain = QuantOptions::NAIVE;
    let (i8_model, report) = quantize_with(
        &view,
        Target::Int8 { activation_bits: 8 },
        &calib_refs,
        plain,
    )?;
    let (i16_model, _) = quantize_with(&view, Target::Int16, &calib_refs, plain)?;
    let i8a16 = Target::Int8 {
        activation_bits: 16,
    };
    let (i8a16_model, _) = quantize_with(&view, i8a16, &calib_refs, plain)?;
    let wide = Target::Int8WideOutput {
        activation_bits: 16,
    };
    let (wide_model, _) = quantize_with(&view, wide, &calib_refs, plain)?;
    let wide8 = Target::Int8WideOutput { activation_bits: 8 };
    let (wide8_model, _) = quantize_with(&view, wide8, &calib_refs, plain)?;

    for (name, bytes) in [
        ("placeholder-f32.wdrq", f32_bytes.clone()),
        ("placeholder-i8.wdrq", i8_model.encode()?),
        ("placeholder-i16.wdrq", i16_model.encode()?),
        ("placeholder-i8a16.wdrq", i8a16_model.encode()?),
        ("placeholder-i8a16o16.wdrq", wide_model.encode()?),
        ("placeholder-i8o16.wdrq", wide8_model.encode()?),
    ] {
        ModelView::from_bytes(&bytes)?;
        std::fs::write(out_dir.join(name), &bytes)?;
        println!("wrote fixtures/{name} ({} bytes)", bytes.len());
    }
    println!("int8 calibration: {report:?}");
    Ok(())
}
