//! Acceptance tests for the Lipschitz estimators: ordering naive >= LipSDP >= sampled.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use std::time::Instant;
use trainer::lipschitz::{
    estimate, lipsdp::lipsdp_layer, sampled_gradient_lower_bound, LayerWeights, LipschitzError,
    LipschitzMethod,
};
use trainer::nn::{Head, Mlp};

const POS: [usize; 2] = [0, 1];
/// Debug builds run a lighter version of the heavy checks (the full set runs with
/// `--release`, e.g. `WDRQ_TEST_RELEASE=1 cargo xtask ci`): unoptimised f64 search loops
/// and eigen-solvers are ~50x slower.
const LIGHT: bool = cfg!(debug_assertions);
/// Relative slack for comparing two bounds that may coincide in exact arithmetic.
const REL: f64 = 1e-9;

fn samples(rows: usize, width: usize, scale: f32, seed: u64) -> Vec<f32> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..rows * width)
        .map(|_| rng.random_range(-scale..scale))
        .collect()
}

/// Checks all orderings for one net; returns (naive, naive-pos, lipsdp-pos, sampled-pos) maxima.
fn check_net(net: &Mlp, n_samples: usize, seed: u64) -> [f64; 4] {
    let plain = net.fold_dueling();
    let lw = plain.layer_weights().unwrap();
    let naive = estimate(LipschitzMethod::Naive, &lw, &[]).unwrap();
    let x = samples(n_samples, net.inputs(), 5.0, seed);
    let mut out = [0.0; 4];
    // Debug builds check the big nets w.r.t. the position columns only.
    let all_cols = !(LIGHT && net.num_params() > 10_000);
    let col_sets: &[&[usize]] = if all_cols { &[&POS, &[]] } else { &[&POS] };
    for &cols in col_sets {
        let npos = estimate(LipschitzMethod::NaivePosition, &lw, cols).unwrap();
        let sdp = estimate(LipschitzMethod::LipSdpLayer, &lw, cols).unwrap();
        let low = sampled_gradient_lower_bound(net, &x, cols).unwrap();
        assert!(
            sdp.fallback_actions.is_empty(),
            "LipSDP fell back: {:?}",
            sdp.fallback_actions
        );
        for (a, &l) in low.iter().enumerate() {
            let (n, p, s) = (naive.per_action[a], npos.per_action[a], sdp.per_action[a]);
            assert!(
                p <= n * (1.0 + REL),
                "naive-position {p} > naive {n} (action {a})"
            );
            assert!(
                s <= p * (1.0 + REL),
                "lipsdp {s} > naive-position {p} (action {a}, cols {cols:?})"
            );
            assert!(
                s >= l,
                "lipsdp {s} < sampled gradient {l} (action {a}, cols {cols:?})"
            );
        }
        if cols.len() == 2 {
            out = [
                naive.max,
                npos.max,
                sdp.max,
                low.iter().copied().fold(0.0, f64::max),
            ];
        } else {
            // With all columns, naive-position is the naive bound itself.
            assert!((npos.max - naive.max).abs() <= REL * naive.max);
        }
    }
    out
}

#[test]
fn orderings_hold_on_random_small_nets() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2024);
    for seed in 0..if LIGHT { 6 } else { 25 } {
        let n0 = rng.random_range(2..9);
        let n1 = rng.random_range(2..20);
        let n2 = rng.random_range(2..20);
        let a = rng.random_range(1..6);
        let head = if seed % 3 == 0 {
            Head::Dueling
        } else {
            Head::Plain
        };
        let net = Mlp::new(&[n0, n1, n2, a], head, seed).unwrap();
        check_net(&net, 4000, seed);
    }
    // One hidden layer (handled as two with an identity second layer).
    for seed in 0..5 {
        check_net(
            &Mlp::new(&[4, 12, 3], Head::Plain, 100 + seed).unwrap(),
            4000,
            seed,
        );
    }
}

#[test]
fn orderings_hold_on_paper_sized_nets() {
    let samples = if LIGHT { 1000 } else { 5000 };
    for seed in 0..if LIGHT { 1 } else { 2 } {
        let [n, p, s, l] = check_net(&Mlp::default_arch(Head::Plain, seed), samples, seed);
        eprintln!("8-150-150-9 seed {seed}: naive {n:.3}, naive-pos {p:.3}, lipsdp-pos {s:.3}, sampled-pos {l:.3}");
        // Random nets are far from the worst case, so LipSDP should be clearly tighter.
        assert!(s < 0.8 * p);
    }
    if !LIGHT {
        check_net(&Mlp::default_arch(Head::Dueling, 7), 3000, 7);
    }
}

fn single(w: &[f32], rows: usize, cols: usize) -> LayerWeights<'_> {
    LayerWeights { w, rows, cols }
}

#[test]
fn analytic_cases() {
    // f(x) = c^T relu(I relu(I x)) = sum_i c_i relu(x_i): L = |c| exactly (all x > 0).
    let n = 6;
    let eye: Vec<f32> = (0..n * n)
        .map(|k| if k / n == k % n { 1.0 } else { 0.0 })
        .collect();
    let c = [
        0.5f32, -2.0, 1.0, 0.0, 3.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
    ];
    let layers = [single(&eye, n, n), single(&eye, n, n), single(&c, 2, n)];
    let sol = lipsdp_layer(&layers, &[]).unwrap();
    let want = [(0.25f64 + 4.0 + 1.0 + 9.0 + 1.0).sqrt(), 6f64.sqrt()];
    for a in 0..2 {
        assert!(
            (sol.per_action[a] - want[a]).abs() <= 1e-6 * want[a],
            "{:?} vs {want:?}",
            sol.per_action
        );
        assert!(sol.lmi_max_eig[a] <= 1e-9);
    }
    // Restricted to columns {1, 4} with c supported there: L = |(c_1, c_4)|.
    let c14 = [0.0f32, -2.0, 0.0, 0.0, 3.0, 0.0];
    let layers14 = [single(&eye, n, n), single(&eye, n, n), single(&c14, 1, n)];
    let r = estimate(LipschitzMethod::LipSdpLayer, &layers14, &[1, 4]).unwrap();
    assert!(
        (r.max - 13f64.sqrt()).abs() <= 1e-6 * 13f64.sqrt(),
        "{}",
        r.max
    );
    // With c spread over all neurons, layer-wise multipliers cannot certify that the
    // fixed inputs' neurons stay put, so the bound lies between the truth and naive.
    let r = estimate(LipschitzMethod::LipSdpLayer, &layers, &[1, 4]).unwrap();
    let truth = 13f64.sqrt();
    assert!(
        r.per_action[0] >= truth && r.per_action[0] <= want[0] * (1.0 + 1e-9),
        "{}",
        r.per_action[0]
    );
    // Scalar chain d relu(b relu(a x)) with b > 0: L = |a b d|.
    let (a, b, d) = ([-1.5f32], [2.0f32], [0.75f32]);
    let chain = [single(&a, 1, 1), single(&b, 1, 1), single(&d, 1, 1)];
    let k = estimate(LipschitzMethod::LipSdpLayer, &chain, &[])
        .unwrap()
        .max;
    assert!((k - 2.25).abs() <= 1e-6, "{k}");
    // |x| = relu(x) + relu(-x): true L = 1, naive = 2; LipSDP lies in between.
    let (w1, w2, c) = ([1.0f32, -1.0], [1.0f32, 0.0, 0.0, 1.0], [1.0f32, 1.0]);
    let abs = [single(&w1, 2, 1), single(&w2, 2, 2), single(&c, 1, 2)];
    let k = estimate(LipschitzMethod::LipSdpLayer, &abs, &[])
        .unwrap()
        .max;
    let kn = estimate(LipschitzMethod::Naive, &abs, &[]).unwrap().max;
    assert!(
        (kn - 2.0).abs() < 1e-6 && (1.0..=2.0 + 1e-9).contains(&k),
        "{k} {kn}"
    );
    // A zero last row gives exactly 0; a single linear layer is exact.
    let z = [0.0f32; 6];
    let zero = [single(&eye, n, n), single(&eye, n, n), single(&z, 1, n)];
    assert_eq!(
        estimate(LipschitzMethod::LipSdpLayer, &zero, &[])
            .unwrap()
            .max,
        0.0
    );
    let lin = [3.0f32, 4.0, 12.0];
    let k = estimate(LipschitzMethod::LipSdpLayer, &[single(&lin, 1, 3)], &[])
        .unwrap()
        .max;
    assert!((k - 13.0).abs() < 1e-9);
}

#[test]
fn bad_inputs_are_errors() {
    let w = [1.0f32; 6];
    assert!(matches!(
        estimate(LipschitzMethod::Naive, &[], &[]),
        Err(LipschitzError::Invalid(m)) if m.contains("no layers")
    ));
    assert!(matches!(
        estimate(LipschitzMethod::Naive, &[single(&w, 2, 2)], &[]),
        Err(LipschitzError::Invalid(m)) if m.contains("layer 0: 6 values for 2x2")
    ));
    assert!(matches!(
        estimate(
            LipschitzMethod::Naive,
            &[single(&w, 2, 3), single(&w, 2, 3)],
            &[]
        ),
        Err(LipschitzError::Invalid(m)) if m.contains("layer 1 does not chain onto layer 0")
    ));
    assert!(matches!(
        estimate(LipschitzMethod::NaivePosition, &[single(&w, 2, 3)], &[3]),
        Err(LipschitzError::Invalid(m)) if m.contains("input columns [3] must be distinct and < 3")
    ));
    assert!(matches!(
        estimate(LipschitzMethod::NaivePosition, &[single(&w, 2, 3)], &[1, 1]),
        Err(LipschitzError::Invalid(m)) if m.contains("input columns [1, 1] must be distinct")
    ));
    let nan = [f32::NAN; 6];
    assert!(matches!(
        estimate(LipschitzMethod::Naive, &[single(&nan, 2, 3)], &[]),
        Err(LipschitzError::Invalid(m)) if m.contains("layer 0 has non-finite weights")
    ));
    let sq = [1.0f32; 4];
    let deep = [
        single(&sq, 2, 2),
        single(&sq, 2, 2),
        single(&sq, 2, 2),
        single(&sq, 2, 2),
    ];
    assert!(matches!(
        estimate(LipschitzMethod::LipSdpLayer, &deep, &[]),
        Err(LipschitzError::Unsupported(m)) if m.contains("<= 2 hidden layers, got 3")
    ));
    assert!(estimate(LipschitzMethod::Naive, &deep, &[]).is_ok());
    let net = Mlp::new(&[3, 4, 2], Head::Plain, 1).unwrap();
    assert!(matches!(
        sampled_gradient_lower_bound(&net, &[0.0; 4], &[]),
        Err(LipschitzError::Invalid(m)) if m.contains("4 sample values is not a multiple of 3")
    ));
    for m in LipschitzMethod::ALL {
        assert_eq!(m.to_string().parse::<LipschitzMethod>().unwrap(), m);
    }
    assert!(matches!(
        "lipsdp".parse::<LipschitzMethod>(),
        Err(LipschitzError::Invalid(m)) if m.contains("unknown Lipschitz method \"lipsdp\"")
    ));
}

#[test]
#[ignore = "timing; run with --release -- --ignored --nocapture"]
fn lipsdp_runtime_paper_net() {
    let net = Mlp::default_arch(Head::Plain, 3);
    let lw = net.layer_weights().unwrap();
    for cols in [&POS[..], &[]] {
        let t = Instant::now();
        let reps = 5;
        let mut k = 0.0;
        for _ in 0..reps {
            k = estimate(LipschitzMethod::LipSdpLayer, &lw, cols)
                .unwrap()
                .max;
        }
        let dt = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        let kn = estimate(LipschitzMethod::NaivePosition, &lw, cols)
            .unwrap()
            .max;
        let dn = t.elapsed().as_secs_f64();
        eprintln!(
            "cols {cols:?}: lipsdp-layer {k:.4} in {:.1} ms; naive-position {kn:.4} in {:.1} ms",
            dt * 1e3,
            dn * 1e3
        );
    }
}

/// A net after some Adam steps on a smooth regression task (weights no longer i.i.d.).
fn trained(sizes: &[usize], seed: u64, steps: usize) -> Mlp {
    use trainer::nn::{q_loss, Adam, AdamConfig, Grads, LossKind, Workspace};
    let mut net = Mlp::new(sizes, Head::Plain, seed).unwrap();
    let mut adam = Adam::new(
        AdamConfig {
            lr: 3e-3,
            ..Default::default()
        },
        &net,
    )
    .unwrap();
    let (ni, na, b) = (net.inputs(), net.actions(), 64);
    let mut ws = Workspace::new();
    let mut g = Grads::zeros_like(&net);
    let (mut dq, mut td) = (vec![0.0; b * na], vec![0.0; b]);
    for step in 0..steps {
        let x = samples(b, ni, 3.0, seed * 1000 + step as u64);
        let acts: Vec<u32> = (0..b).map(|i| (i % na) as u32).collect();
        let ys: Vec<f32> = (0..b)
            .map(|i| (x[i * ni] * (1.0 + acts[i] as f32)).sin() * 5.0 - x[i * ni + 1].abs())
            .collect();
        let q = net.forward(&x, b, &mut ws).unwrap();
        q_loss(LossKind::huber(), q, na, &acts, &ys, None, &mut dq, &mut td).unwrap();
        g.zero();
        net.backward(&mut ws, &dq, &mut g).unwrap();
        adam.step(&mut net, &g).unwrap();
    }
    net
}

#[test]
fn orderings_hold_on_trained_and_degenerate_nets() {
    if !LIGHT {
        let [n, p, s, l] = check_net(&trained(&[8, 150, 150, 9], 1, 300), 5000, 1);
        eprintln!("trained 8-150-150-9: naive {n:.3}, naive-pos {p:.3}, lipsdp-pos {s:.3}, sampled-pos {l:.3}");
    }
    check_net(&trained(&[8, 24, 24, 9], 2, 500), 5000, 2);
    // Wide second layer (W2 W2^T rank-deficient) and a dead neuron plus duplicated rows.
    let mut net = Mlp::new(&[3, 4, 12, 2], Head::Plain, 5).unwrap();
    check_net(&net, 3000, 5);
    net.layers[0].w[..3].fill(0.0);
    let row: Vec<f32> = net.layers[1].w[..4].to_vec();
    net.layers[1].w[4..8].copy_from_slice(&row);
    check_net(&net, 3000, 6);
}

#[test]
fn method_serde_uses_cli_names() {
    for m in LipschitzMethod::ALL {
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(json, format!("\"{m}\""));
        assert_eq!(serde_json::from_str::<LipschitzMethod>(&json).unwrap(), m);
    }
}
