//! Release-mode throughput measurement of the training and inference hot paths.
//!
//! `cargo run -p trainer --release --example bench_nn`

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use std::hint::black_box;
use std::time::Instant;
use trainer::nn::{q_loss, Adam, AdamConfig, Grads, Head, LossKind, Mlp, TileScratch, Workspace};
use trainer::replay::{ReplayBuffer, ReplayConfig, SampleBatch, Transition};

fn timed<F: FnMut()>(label: &str, iters: usize, per_iter_units: f64, unit: &str, mut f: F) -> f64 {
    for _ in 0..iters.div_ceil(10) {
        f();
    }
    let t = Instant::now();
    for _ in 0..iters {
        f();
    }
    let dt = t.elapsed().as_secs_f64() / iters as f64;
    println!(
        "{label:<52} {:>9.2} us/iter  {:>12.0} {unit}/s",
        dt * 1e6,
        per_iter_units / dt
    );
    dt
}

fn main() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let batch = 32;
    let x: Vec<f32> = (0..batch * 8)
        .map(|_| rng.random_range(-10.0f32..10.0))
        .collect();
    let acts: Vec<u32> = (0..batch).map(|i| (i % 9) as u32).collect();
    let ys: Vec<f32> = (0..batch).map(|i| i as f32 * 0.1).collect();
    let wts = vec![1.0f32; batch];
    println!("threads in rayon pool: {}", rayon::current_num_threads());

    for head in [Head::Plain, Head::Dueling] {
        let mut net = Mlp::default_arch(head, 1);
        let target = net.clone();
        let mut ws = Workspace::new();
        let mut tws = Workspace::new();
        let mut grads = Grads::zeros_like(&net);
        let mut adam = Adam::new(AdamConfig::default(), &net).unwrap();
        let (mut dq, mut td) = (vec![0.0; batch * 9], vec![0.0; batch]);
        timed(
            &format!("{head:?}: forward+loss+backward+Adam, batch 32"),
            20_000,
            1.0,
            "steps",
            || {
                let q = net.forward(&x, batch, &mut ws).unwrap();
                q_loss(
                    LossKind::Mse,
                    q,
                    9,
                    &acts,
                    &ys,
                    Some(&wts),
                    &mut dq,
                    &mut td,
                )
                .unwrap();
                grads.zero();
                net.backward(&mut ws, &dq, &mut grads).unwrap();
                adam.step(&mut net, &grads).unwrap();
            },
        );
        timed(
            &format!("{head:?}: forward only, batch 32"),
            20_000,
            1.0,
            "calls",
            || {
                black_box(target.forward(&x, batch, &mut tws).unwrap());
            },
        );
        timed(
            &format!("{head:?}: backward only, batch 32"),
            20_000,
            1.0,
            "calls",
            || {
                grads.zero();
                net.backward(&mut ws, &dq, &mut grads).unwrap();
            },
        );
        timed(
            &format!("{head:?}: Adam step only ({} params)", net.num_params()),
            20_000,
            1.0,
            "calls",
            || {
                adam.step(&mut net, &grads).unwrap();
            },
        );
    }

    // A whole DQN update (Double-DQN target: online + target forward on s'), plus replay.
    let mut online = Mlp::default_arch(Head::Dueling, 2);
    let target = online.clone();
    let mut replay = ReplayBuffer::new(ReplayConfig::default(), 8, 2).unwrap();
    for k in 0..5000 {
        let s: Vec<f32> = (0..8).map(|_| rng.random_range(-10.0f32..10.0)).collect();
        replay
            .push(&Transition {
                state: &s,
                action: k % 9,
                reward: 0.0,
                next_state: &s,
                terminal: false,
                position: &s[..2],
            })
            .unwrap();
    }
    let (mut ws, mut ws_next, mut ws_tgt) = (Workspace::new(), Workspace::new(), Workspace::new());
    let mut grads = Grads::zeros_like(&online);
    let mut adam = Adam::new(AdamConfig::default(), &online).unwrap();
    let mut b = SampleBatch::default();
    let (mut dq, mut td, mut ys) = (vec![0.0; batch * 9], vec![0.0; batch], vec![0.0; batch]);
    let mut single = TileScratch::new();
    let mut q1 = vec![0.0; 9];
    let s1: Vec<f32> = x[..8].to_vec();
    timed(
        "DQN update: sample+2 target fwd+train step+priorities",
        20_000,
        1.0,
        "steps",
        || {
            online.forward_batch(&s1, 1, &mut q1, &mut single).unwrap(); // acting
            replay.sample(batch, 0.5, &mut rng, &mut b).unwrap();
            let qn = online.forward(&b.next_states, batch, &mut ws_next).unwrap();
            let qt = target.forward(&b.next_states, batch, &mut ws_tgt).unwrap();
            for i in 0..batch {
                let row = &qn[i * 9..i * 9 + 8];
                let a = (0..8).fold(0, |m, k| if row[k] > row[m] { k } else { m });
                ys[i] = b.rewards[i]
                    + if b.terminals[i] {
                        0.0
                    } else {
                        0.9 * qt[i * 9 + a]
                    };
            }
            let q = online.forward(&b.states, batch, &mut ws).unwrap();
            q_loss(
                LossKind::Mse,
                q,
                9,
                &b.actions,
                &ys,
                Some(&b.weights),
                &mut dq,
                &mut td,
            )
            .unwrap();
            grads.zero();
            online.backward(&mut ws, &dq, &mut grads).unwrap();
            adam.step(&mut online, &grads).unwrap();
            replay.update_priorities(&b.indices, &td).unwrap();
        },
    );
    timed(
        "single-row inference (acting)",
        100_000,
        1.0,
        "calls",
        || {
            online.forward_batch(&s1, 1, &mut q1, &mut single).unwrap();
            black_box(&q1);
        },
    );

    // DR target: 10,001 next states per batch row x 32 rows.
    let rows = 320_032;
    let xs: Vec<f32> = (0..rows * 8)
        .map(|_| rng.random_range(-10.0f32..10.0))
        .collect();
    let plain = Mlp::default_arch(Head::Plain, 3);
    let mut out = vec![0.0; rows * 9];
    let mut m = vec![0.0; rows];
    let moves: Vec<usize> = (0..8).collect();
    let mut s = TileScratch::new();
    let r = rows as f64;
    timed("forward_batch 320k rows, 1 thread", 10, r, "rows", || {
        plain.forward_batch(&xs, rows, &mut out, &mut s).unwrap();
    });
    timed(
        "max_q_tiles (8 moves) 320k rows, 1 thread",
        10,
        r,
        "rows",
        || {
            plain
                .max_q_tiles(&xs, rows, &moves, &mut m, &mut s)
                .unwrap();
        },
    );
    timed("par_forward_batch 320k rows, rayon", 10, r, "rows", || {
        plain.par_forward_batch(&xs, rows, &mut out).unwrap();
    });
    timed(
        "par_max_q_tiles (8 moves) 320k rows, rayon",
        10,
        r,
        "rows",
        || {
            plain.par_max_q_tiles(&xs, rows, &moves, &mut m).unwrap();
        },
    );
    let flops_per_row = 2.0 * (8.0 * 150.0 + 150.0 * 150.0 + 150.0 * 9.0);
    println!("(one row = {flops_per_row:.0} flop)");
    bench_lipschitz();
}

/// Times the Lipschitz estimators on the paper-sized network (called at every target sync).
fn bench_lipschitz() {
    use trainer::lipschitz::{estimate, LipschitzMethod};
    let net = Mlp::default_arch(Head::Plain, 3);
    let lw = net.layer_weights().unwrap();
    for method in LipschitzMethod::ALL {
        let t = Instant::now();
        let reps = 5;
        let mut k = 0.0;
        for _ in 0..reps {
            k = estimate(method, &lw, &[0, 1]).unwrap().max;
        }
        let dt = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "{method:<15} (position cols) max K = {k:>8.4}  {:>8.1} ms",
            dt * 1e3
        );
    }
}
