//! Single-state inference on the host for the paper's 8-150-150-9 network: f32, int8, int16.
//!
//! Run: `cargo bench -p policy-core --bench inference`. Criterion prints the time per state.

use criterion::{criterion_group, criterion_main, Criterion};
use policy_core::dynamics::Dynamics;
use policy_core::fixed::{to_q16, Int16, Int8};
use policy_core::model::{
    Algorithm, Architecture, ModelHeader, ModelView, OwnedModel, QuantScales, Quantization,
    TrainingMeta,
};
use policy_core::quantize::{quantize, Target};
use policy_core::reward::RewardParams;
use policy_core::scene::Scene;
use std::hint::black_box;

fn random(seed: &mut u64, amp: f32) -> f32 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * amp
}

fn float_model() -> Vec<u8> {
    let arch = Architecture::PAPER;
    let mut seed = 42u64;
    let layers: Vec<(Vec<f32>, Vec<f32>)> = arch
        .layer_dims()
        .iter()
        .map(|&(i, o)| {
            let amp = (6.0 / i as f32).sqrt();
            (
                (0..i * o).map(|_| random(&mut seed, amp)).collect(),
                (0..o).map(|_| random(&mut seed, 0.1)).collect(),
            )
        })
        .collect();
    let header = ModelHeader {
        arch,
        quant: Quantization::F32,
        scales: QuantScales::UNIT,
        norm_offset: (0..8).map(|_| 0.0).collect(),
        norm_scale: (0..8).map(|_| 0.1).collect(),
        scene: Scene::<2>::paper_default().to_spec(),
        reward: RewardParams::default(),
        dynamics: Dynamics::default(),
        training: TrainingMeta {
            algorithm: Algorithm::Placeholder,
            epsilon: 0.0,
            gamma: 0.9,
            seed: 42,
            steps: 0,
            label: heapless::String::new(),
        },
    };
    OwnedModel::from_f32(
        header,
        [0, 1, 2].map(|k| (layers[k].0.as_slice(), layers[k].1.as_slice())),
    )
    .encode()
    .expect("encode")
}

fn bench(c: &mut Criterion) {
    let bytes = float_model();
    let view = ModelView::from_bytes(&bytes).expect("valid model");
    let float = view.f32_mlp::<8, 150, 150, 9>().expect("f32 net");
    let mut seed = 7u64;
    let states: Vec<[f32; 8]> = (0..256)
        .map(|_| core::array::from_fn(|_| random(&mut seed, 10.0)))
        .collect();
    let calib: Vec<&[f32]> = states.iter().map(|s| s.as_slice()).collect();
    let (i8_model, _) = quantize(&view, Target::Int8 { activation_bits: 8 }, &calib).expect("i8");
    let (i16_model, _) = quantize(&view, Target::Int16, &calib).expect("i16");
    let a16_target = Target::Int8 {
        activation_bits: 16,
    };
    let (a16_model, _) = quantize(&view, a16_target, &calib).expect("i8a16");
    let a16_bytes = a16_model.encode().expect("encode");
    let a16_view = ModelView::from_bytes(&a16_bytes).expect("valid");
    let int8_a16 = a16_view
        .fixed_mlp::<Int8, 8, 150, 150, 9>()
        .expect("i8a16 net");
    let wide_target = Target::Int8WideOutput {
        activation_bits: 16,
    };
    let (wide_model, _) = quantize(&view, wide_target, &calib).expect("i8a16o16");
    let wide_bytes = wide_model.encode().expect("encode");
    let wide_view = ModelView::from_bytes(&wide_bytes).expect("valid");
    let wide = wide_view
        .wide_output_mlp::<8, 150, 150, 9>()
        .expect("i8a16o16 net");
    let i8_bytes = i8_model.encode().expect("encode");
    let i16_bytes = i16_model.encode().expect("encode");
    let i8_view = ModelView::from_bytes(&i8_bytes).expect("valid");
    let i16_view = ModelView::from_bytes(&i16_bytes).expect("valid");
    let int8 = i8_view.fixed_mlp::<Int8, 8, 150, 150, 9>().expect("i8 net");
    let int16 = i16_view
        .fixed_mlp::<Int16, 8, 150, 150, 9>()
        .expect("i16 net");
    let q16: Vec<[i32; 8]> = states.iter().map(|s| s.map(to_q16)).collect();

    let mut group = c.benchmark_group("inference 8-150-150-9 (per state)");
    let mut k = 0usize;
    group.bench_function("f32", |b| {
        b.iter(|| {
            k = (k + 1) & 255;
            black_box(float.act(black_box(&states[k])))
        })
    });
    group.bench_function("f32 portable (no FMA dispatch)", |b| {
        b.iter(|| {
            k = (k + 1) & 255;
            black_box(float.q_values_portable(black_box(&states[k])))
        })
    });
    group.bench_function("int8", |b| {
        b.iter(|| {
            k = (k + 1) & 255;
            black_box(int8.q_values(black_box(&q16[k])))
        })
    });
    group.bench_function("int8, 16-bit activations (i8a16)", |b| {
        b.iter(|| {
            k = (k + 1) & 255;
            black_box(int8_a16.q_values(black_box(&q16[k])))
        })
    });
    group.bench_function("int8, int16 output layer (i8a16o16)", |b| {
        b.iter(|| {
            k = (k + 1) & 255;
            black_box(wide.q_values(black_box(&q16[k])))
        })
    });
    group.bench_function("int16", |b| {
        b.iter(|| {
            k = (k + 1) & 255;
            black_box(int16.q_values(black_box(&q16[k])))
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
