//! Evaluation throughput with a real 8-150-150-9 float network.
//!
//! Run in release mode:
//! `cargo test --release -p trainer --test env_throughput -- --ignored --nocapture --test-threads 1`
//!
//! Prints wall time and process CPU time (from `/proc/self/stat`, so a busy machine shows
//! up as wall >> CPU / threads).

use policy_core::dynamics::Dynamics;
use policy_core::model::ModelView;
use policy_core::reward::RewardParams;
use std::path::Path;
use std::time::Instant;
use trainer::env::{evaluate, mlp_policy, EvalReport, RandomPolicy, SceneGenerator};
use trainer::noise::{NoiseDist, NoiseSource};

fn model_bytes() -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/placeholder-f32.wdrq");
    std::fs::read(path).unwrap()
}

/// User + system CPU seconds of this process (Linux only; 0 elsewhere).
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f
        .get(11..13)
        .map(|v| v.iter().filter_map(|t| t.parse::<f64>().ok()).sum())
        .unwrap_or(0.0);
    ticks / 100.0
}

fn timed(label: &str, n: usize, run: impl FnOnce() -> EvalReport) -> EvalReport {
    let (t, c) = (Instant::now(), cpu_seconds());
    let report = run();
    let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
    let steps = report.mean_steps * n as f64;
    println!(
        "{label}: {n} episodes, {steps:.0} steps; wall {wall:.2} s ({:.0} episodes/s), \
         cpu {cpu:.2} s ({:.0} episodes/cpu-s, {:.2} us/step)",
        n as f64 / wall,
        n as f64 / cpu,
        cpu * 1e6 / steps
    );
    println!("  {report:?}");
    report
}

#[test]
fn placeholder_model_evaluates() {
    let bytes = model_bytes();
    let view = ModelView::from_bytes(&bytes).unwrap();
    let mlp = view.f32_mlp::<8, 150, 150, 9>().unwrap();
    let policy = mlp_policy(&mlp);
    let noise = NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 });
    let g = SceneGenerator::Authors;
    let (r, d) = (RewardParams::authors(), Dynamics::default());
    let report = evaluate(&policy, 200, &g, &noise, &r, &d, 1).unwrap();
    assert!((report.reached + report.collided + report.wandered - 1.0).abs() < 1e-12);
    assert!(report.mean_steps >= 1.0 && report.mean_steps <= 50.0);
}

#[test]
#[ignore = "timing; run in release with --ignored --nocapture"]
fn throughput_1e5_episodes() {
    let bytes = model_bytes();
    let view = ModelView::from_bytes(&bytes).unwrap();
    let mlp = view.f32_mlp::<8, 150, 150, 9>().unwrap();
    let policy = mlp_policy(&mlp);
    let noise = NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 });
    let g = SceneGenerator::Authors;
    let (r, d) = (RewardParams::authors(), Dynamics::default());
    let n = 100_000;

    // Network alone, single thread.
    let (t, c) = (Instant::now(), cpu_seconds());
    let mut acc = 0.0_f32;
    let calls = 200_000;
    for k in 0..calls {
        let x = (k % 200) as f32 * 0.1 - 10.0;
        acc += mlp.q_values(&[x, 1.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0])[0];
    }
    let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
    println!(
        "forward pass alone: {:.2} us wall, {:.2} us cpu per call (checksum {acc})",
        wall * 1e6 / f64::from(calls),
        cpu * 1e6 / f64::from(calls)
    );

    // Simulator alone: a free policy, all 50 steps taken where no terminal is hit.
    let random = RandomPolicy::new(1);
    let pool1 = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    timed("simulator only (hash policy), 1 thread", n, || {
        pool1.install(|| evaluate(&|s| random.act(s), n, &g, &noise, &r, &d, 7).unwrap())
    });

    let mut reports = Vec::new();
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        reports.push(timed(
            &format!("greedy mlp, {threads} thread(s)"),
            n,
            || pool.install(|| evaluate(&policy, n, &g, &noise, &r, &d, 7).unwrap()),
        ));
    }
    assert_eq!(reports[0], reports[1]);

    // Worst case for the work per episode: a forward pass per step, no early endings.
    let full = |s: &[f32; 8]| {
        std::hint::black_box(mlp.q_values(s));
        random.act(s)
    };
    let zero = NoiseSource::Dist(NoiseDist::Zero);
    let pool2 = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    timed("forward pass + hash moves, 2 threads", n, || {
        pool2.install(|| evaluate(&full, n, &g, &zero, &r, &d, 7).unwrap())
    });
}
