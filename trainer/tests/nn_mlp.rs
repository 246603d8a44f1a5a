//! MLP inference paths, dueling fold, serialization and input validation.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use trainer::nn::{Head, Mlp, NnError, TileScratch, Workspace, DEFAULT_SIZES, TILE_ROWS};

/// Checks that `r` failed with an error `expected` accepts.
#[track_caller]
fn assert_err<T>(r: Result<T, NnError>, expected: impl Fn(&NnError) -> bool) {
    match r {
        Err(e) => assert!(expected(&e), "unexpected error {e:?}"),
        Ok(_) => panic!("expected an error, got Ok"),
    }
}

fn inputs(rows: usize, width: usize, seed: u64) -> Vec<f32> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..rows * width)
        .map(|_| rng.random_range(-10.0f32..10.0))
        .collect()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn init_is_reproducible_and_shaped() {
    let a = Mlp::default_arch(Head::Plain, 7);
    let b = Mlp::default_arch(Head::Plain, 7);
    let c = Mlp::default_arch(Head::Plain, 8);
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!((a.inputs(), a.actions()), (8, 9));
    assert_eq!(
        a.num_params(),
        8 * 150 + 150 + 150 * 150 + 150 + 150 * 9 + 9
    );
    let d = Mlp::default_arch(Head::Dueling, 7);
    assert_eq!((d.actions(), d.layers[2].outputs), (9, 10));
    let bound = (6.0f32 / 150.0).sqrt();
    assert!(a.layers[1].w.iter().all(|w| w.abs() <= bound));
    assert_err(
        Mlp::new(&[8], Head::Plain, 0),
        |e| matches!(e, NnError::Architecture(m) if m.contains("need >= 2 non-zero layer sizes")),
    );
    assert_err(
        Mlp::new(&[8, 0, 9], Head::Plain, 0),
        |e| matches!(e, NnError::Architecture(m) if m.contains("need >= 2 non-zero layer sizes")),
    );
    assert!(Mlp::new(&[8, 1], Head::Dueling, 0).is_ok());
}

#[test]
fn batch_paths_agree_with_training_forward() {
    for head in [Head::Plain, Head::Dueling] {
        let net = Mlp::default_arch(head, 11);
        // Not a multiple of the tile size, to exercise the ragged last tile.
        let rows = 2 * TILE_ROWS + 37;
        let x = inputs(rows, 8, 3);
        let mut ws = Workspace::new();
        let q = net.forward(&x, rows, &mut ws).unwrap().to_vec();
        let mut out = vec![0.0; rows * 9];
        let mut scratch = TileScratch::new();
        net.forward_batch(&x, rows, &mut out, &mut scratch).unwrap();
        assert!(max_abs_diff(&q, &out) <= 1e-4, "{head:?}");
        let mut par = vec![0.0; rows * 9];
        net.par_forward_batch(&x, rows, &mut par).unwrap();
        assert_eq!(out, par);
        for subset in [
            &[0usize, 1, 2, 3, 4, 5, 6, 7][..],
            &[0, 1, 2, 3, 4, 5, 6, 7, 8],
            &[8],
            &[2, 5],
        ] {
            let want: Vec<f32> = q
                .chunks_exact(9)
                .map(|r| {
                    subset
                        .iter()
                        .map(|&k| r[k])
                        .fold(f32::NEG_INFINITY, f32::max)
                })
                .collect();
            let mut m = vec![0.0; rows];
            net.max_q_tiles(&x, rows, subset, &mut m, &mut scratch)
                .unwrap();
            assert!(max_abs_diff(&want, &m) <= 1e-4, "{head:?} {subset:?}");
            let mut pm = vec![0.0; rows];
            net.par_max_q_tiles(&x, rows, subset, &mut pm).unwrap();
            assert_eq!(m, pm);
        }
    }
}

#[test]
fn workspace_is_reused_across_batch_sizes() {
    let net = Mlp::new(&[3, 5, 2], Head::Plain, 1).unwrap();
    let mut ws = Workspace::new();
    let big = inputs(10, 3, 1);
    let q_big = net.forward(&big, 10, &mut ws).unwrap().to_vec();
    let q_small = net.forward(&big[..6], 2, &mut ws).unwrap().to_vec();
    assert_eq!(&q_big[..4], &q_small[..]);
    assert_eq!(ws.rows(), 2);
    // A workspace filled by a different net is rejected by backward.
    let other = Mlp::new(&[3, 4, 2], Head::Plain, 1).unwrap();
    let mut g = trainer::nn::Grads::zeros_like(&other);
    assert_err(
        other.backward(&mut ws, &[0.0; 4], &mut g),
        |e| matches!(e, NnError::Invalid(m) if m.contains("workspace was filled by another net")),
    );
}

#[test]
fn fold_dueling_matches_dueling_forward() {
    for seed in 0..5 {
        let net = Mlp::default_arch(Head::Dueling, seed);
        let folded = net.fold_dueling();
        assert_eq!(folded.head, Head::Plain);
        assert_eq!(folded.actions(), 9);
        let rows = 500;
        let x = inputs(rows, 8, seed + 100);
        let mut s = TileScratch::new();
        let (mut a, mut b) = (vec![0.0; rows * 9], vec![0.0; rows * 9]);
        net.forward_batch(&x, rows, &mut a, &mut s).unwrap();
        folded.forward_batch(&x, rows, &mut b, &mut s).unwrap();
        // Inputs up to 10 in magnitude give |Q| ~ 10-100; compare relative to that scale.
        let scale = a.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        let d = max_abs_diff(&a, &b);
        assert!(d <= 1e-5 * scale, "seed {seed}: diff {d}, scale {scale}");
        let small = inputs(rows, 8, seed + 200)
            .iter()
            .map(|v| v / 10.0)
            .collect::<Vec<_>>();
        net.forward_batch(&small, rows, &mut a, &mut s).unwrap();
        folded.forward_batch(&small, rows, &mut b, &mut s).unwrap();
        assert!(
            max_abs_diff(&a, &b) <= 1e-5,
            "seed {seed}: {}",
            max_abs_diff(&a, &b)
        );
    }
    let plain = Mlp::default_arch(Head::Plain, 1);
    assert_eq!(plain.fold_dueling(), plain);
    assert!(plain.layer_weights().is_ok());
    assert_err(
        Mlp::default_arch(Head::Dueling, 1).layer_weights(),
        |e| matches!(e, NnError::Invalid(m) if m.contains("fold a dueling net")),
    );
}

#[test]
fn serde_round_trip_and_validation() {
    let net = Mlp::default_arch(Head::Dueling, 5);
    let json = serde_json::to_string(&net).unwrap();
    let back: Mlp = serde_json::from_str(&json).unwrap();
    assert_eq!(back, net);
    back.validate().unwrap();
    let mut broken = net.clone();
    broken.layers[1].w.pop();
    assert_err(
        broken.validate(),
        |e| matches!(e, NnError::Architecture(m) if m.contains("layer 1 buffers do not match")),
    );
    let mut chain = net.clone();
    chain.layers.swap(0, 1);
    assert_err(
        chain.validate(),
        |e| matches!(e, NnError::Architecture(m) if m.contains("layer 1 input width does not chain")),
    );
    let mut nan = net;
    nan.layers[0].b[0] = f32::NAN;
    assert_err(
        nan.validate(),
        |e| matches!(e, NnError::Architecture(m) if m.contains("layer 0 has non-finite parameters")),
    );
}

#[test]
fn copy_params_and_bad_inputs() {
    let mut target = Mlp::default_arch(Head::Plain, 1);
    let online = Mlp::default_arch(Head::Plain, 2);
    target.copy_params_from(&online).unwrap();
    assert_eq!(target, online);
    assert_err(
        target.copy_params_from(&Mlp::default_arch(Head::Dueling, 2)),
        |e| matches!(e, NnError::Architecture(m) if m.contains("copy between different nets")),
    );
    let mut s = TileScratch::new();
    let mut out = vec![0.0; 9];
    assert_err(online.forward_batch(&[0.0; 7], 1, &mut out, &mut s), |e| {
        matches!(
            e,
            NnError::Shape {
                what: "batch input",
                expected: 8,
                got: 7
            }
        )
    });
    assert_err(
        online.forward_batch(&[0.0; 8], 1, &mut out[..8], &mut s),
        |e| {
            matches!(
                e,
                NnError::Shape {
                    what: "batch output",
                    expected: 9,
                    got: 8
                }
            )
        },
    );
    let mut m = [0.0];
    assert_err(
        online.max_q_tiles(&[0.0; 8], 1, &[9], &mut m, &mut s),
        |e| matches!(e, NnError::Invalid(m) if m.contains("action subset [9] must be non-empty and < 9")),
    );
    assert_err(
        online.max_q_tiles(&[0.0; 8], 1, &[], &mut m, &mut s),
        |e| matches!(e, NnError::Invalid(m) if m.contains("action subset [] must be non-empty")),
    );
    assert_err(
        online.par_max_q_tiles(&[0.0; 8], 1, &[9], &mut m),
        |e| matches!(e, NnError::Invalid(m) if m.contains("action subset [9] must be non-empty and < 9")),
    );
    let mut ws = Workspace::new();
    assert_err(online.forward(&[0.0; 9], 1, &mut ws), |e| {
        matches!(
            e,
            NnError::Shape {
                what: "forward input",
                expected: 8,
                got: 9
            }
        )
    });
    // Empty batches are fine.
    online.forward_batch(&[], 0, &mut [], &mut s).unwrap();
    assert_eq!(DEFAULT_SIZES, [8, 150, 150, 9]);
}

#[test]
fn single_row_path_matches_batched_gemm() {
    for head in [Head::Plain, Head::Dueling] {
        let net = Mlp::default_arch(head, 21);
        let rows = 40;
        let x = inputs(rows, 8, 8);
        let mut s = TileScratch::new();
        let mut all = vec![0.0; rows * 9];
        net.forward_batch(&x, rows, &mut all, &mut s).unwrap();
        let mut one = vec![f32::NAN; 9];
        for r in 0..rows {
            net.forward_batch(&x[r * 8..(r + 1) * 8], 1, &mut one, &mut s)
                .unwrap();
            assert!(max_abs_diff(&one, &all[r * 9..(r + 1) * 9]) <= 1e-4);
        }
    }
}

#[test]
fn corrupt_nets_give_errors_not_panics() {
    let mut net = Mlp::default_arch(Head::Dueling, 1);
    net.layers[1].w.truncate(10);
    let mut s = TileScratch::new();
    let mut ws = Workspace::new();
    let x = [0.0f32; 8];
    let mut out = [0.0f32; 9];
    let corrupt = |e: &NnError| matches!(e, NnError::Architecture(m) if m.contains("layer 1 buffers do not match"));
    assert_err(net.forward(&x, 1, &mut ws), corrupt);
    assert_err(net.forward_batch(&x, 1, &mut out, &mut s), corrupt);
    assert_err(net.par_max_q_tiles(&x, 1, &[0], &mut out[..1]), corrupt);
    assert_eq!(net.fold_dueling(), net);
    let empty = Mlp {
        layers: vec![],
        head: Head::Dueling,
    };
    assert_eq!((empty.inputs(), empty.actions()), (0, 0));
    assert_err(
        empty.forward(&[], 0, &mut ws),
        |e| matches!(e, NnError::Architecture(m) if m.contains("no layers")),
    );
    // An invalid net folds to a clone of itself: still dueling.
    assert_err(
        empty.fold_dueling().layer_weights(),
        |e| matches!(e, NnError::Invalid(m) if m.contains("fold a dueling net")),
    );
    let plain_empty = Mlp {
        layers: vec![],
        head: Head::Plain,
    };
    assert_err(
        plain_empty.layer_weights(),
        |e| matches!(e, NnError::Architecture(m) if m.contains("no layers")),
    );
}

/// A network read back (as from a checkpoint) must have a structure inference can run on: no
/// layers, buffers that do not match their widths, widths that do not chain or overflow are
/// refused at decoding (found by the checkpoint fuzzer: no layers panicked at the first sync).
#[test]
fn decoding_refuses_a_network_without_a_valid_structure() {
    let net = Mlp::new(&[3, 4, 2], Head::Plain, 1).unwrap();
    let bytes = postcard::to_allocvec(&net).unwrap();
    assert_eq!(postcard::from_bytes::<Mlp>(&bytes).unwrap(), net);
    let mut broken = Vec::new();
    let mut empty = net.clone();
    empty.layers.clear();
    broken.push(empty);
    let mut short = net.clone();
    short.layers[0].w.pop();
    broken.push(short);
    let mut unchained = net.clone();
    unchained.layers[1].inputs = 5;
    unchained.layers[1].w = vec![0.0; 10];
    broken.push(unchained);
    let mut overflowing = net.clone();
    overflowing.layers[0].inputs = usize::MAX;
    broken.push(overflowing);
    for bad in broken {
        let bytes = postcard::to_allocvec(&bad).unwrap();
        // The structure check's refusal (postcard keeps no message), not a decoding error.
        assert!(
            matches!(
                postcard::from_bytes::<Mlp>(&bytes),
                Err(postcard::Error::SerdeDeCustom)
            ),
            "{:?}",
            bad.layers.len()
        );
    }
}
