//! Prioritized / uniform replay: sampling law, tree invariants, FIFO, IS weights.

use proptest::prelude::*;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use trainer::replay::{
    ReplayBuffer, ReplayConfig, ReplayError, ReplayMode, SampleBatch, SumTree, Transition,
    WeightNorm,
};

fn push_n(buf: &mut ReplayBuffer, n: usize, start: usize) {
    for k in start..start + n {
        let v = k as f32;
        let s = [v; 3];
        let s2 = [v + 0.5; 3];
        let p = [v, -v];
        buf.push(&Transition {
            state: &s,
            action: (k % 9) as u32,
            reward: -v,
            next_state: &s2,
            terminal: k % 2 == 0,
            position: &p,
        })
        .unwrap();
    }
}

fn cfg(capacity: usize) -> ReplayConfig {
    ReplayConfig {
        capacity,
        ..Default::default()
    }
}

#[test]
fn sampling_frequencies_match_priorities() {
    let n = 20;
    let mut buf = ReplayBuffer::new(cfg(n), 3, 2).unwrap();
    push_n(&mut buf, n, 0);
    let idx: Vec<usize> = (0..n).collect();
    // TD errors spanning two orders of magnitude; slot 7 very small.
    let td: Vec<f32> = (0..n)
        .map(|i| if i == 7 { 0.01 } else { 0.1 + i as f32 * 0.5 })
        .collect();
    buf.update_priorities(&idx, &td).unwrap();
    let total = buf.total_priority();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(42);
    let mut counts = vec![0usize; n];
    let mut batch = SampleBatch::default();
    let draws = 100_000;
    let bs = 32;
    for _ in 0..draws / bs {
        buf.sample(bs, 0.3, &mut rng, &mut batch).unwrap();
        batch.indices.iter().for_each(|&i| counts[i] += 1);
    }
    let drawn: usize = counts.iter().sum();
    let mut chi2 = 0.0;
    for i in 0..n {
        let p = (f64::from(td[i]).abs() + 1e-6).powf(0.7);
        assert!((buf.priority(i) - p).abs() < 1e-12);
        let expected = drawn as f64 * p / total;
        chi2 += (counts[i] as f64 - expected).powi(2) / expected;
    }
    // Stratification only reduces variance, so the multinomial chi-square bound is
    // conservative: 19 dof, P(chi2 > 50) < 1e-4.
    assert!(chi2 < 50.0, "chi2 = {chi2}, counts {counts:?}");
}

#[test]
fn importance_weights_follow_the_formula() {
    for norm in [WeightNorm::BufferMax, WeightNorm::BatchMax] {
        let mut buf = ReplayBuffer::new(
            ReplayConfig {
                weight_norm: norm,
                ..cfg(8)
            },
            3,
            2,
        )
        .unwrap();
        push_n(&mut buf, 6, 0);
        buf.update_priorities(&[0, 1, 2, 3, 4, 5], &[0.5, 1.0, 2.0, 4.0, 0.25, 3.0])
            .unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mut b = SampleBatch::default();
        let progress = 0.5;
        buf.sample(16, progress, &mut rng, &mut b).unwrap();
        let beta = buf.beta(progress);
        assert!((beta - 0.75).abs() < 1e-12);
        let (total, nlen) = (buf.total_priority(), buf.len() as f64);
        let w = |i: usize| (nlen * buf.priority(i) / total).powf(-beta);
        let max_w = match norm {
            WeightNorm::BufferMax => (0..6).map(w).fold(0.0, f64::max),
            WeightNorm::BatchMax => b.indices.iter().map(|&i| w(i)).fold(0.0, f64::max),
        };
        for (k, &i) in b.indices.iter().enumerate() {
            assert!((f64::from(b.weights[k]) - w(i) / max_w).abs() < 1e-6);
            assert!(b.weights[k] <= 1.0 + 1e-6);
        }
        assert!(b.indices.iter().all(|&i| i < 6));
    }
}

#[test]
fn stratified_sampling_covers_segments() {
    // With equal priorities, stratified sampling of a full batch hits every slot once.
    let mut buf = ReplayBuffer::new(cfg(16), 3, 2).unwrap();
    push_n(&mut buf, 16, 0);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    let mut b = SampleBatch::default();
    buf.sample(16, 0.0, &mut rng, &mut b).unwrap();
    let mut idx = b.indices.clone();
    idx.sort_unstable();
    assert_eq!(idx, (0..16).collect::<Vec<_>>());
    assert!(b.weights.iter().all(|&w| (w - 1.0).abs() < 1e-6));
}

#[test]
fn fifo_overwrites_oldest_and_gathers_struct_of_arrays() {
    let mut buf = ReplayBuffer::new(cfg(5), 3, 2).unwrap();
    push_n(&mut buf, 5, 0);
    assert_eq!((buf.len(), buf.next_slot()), (5, 0));
    buf.update_priorities(&[0, 1], &[10.0, 10.0]).unwrap();
    let maxp = buf.max_priority();
    push_n(&mut buf, 7, 5); // transitions 5..12 overwrite slots 0,1,2,3,4,0,1
    assert_eq!((buf.len(), buf.next_slot()), (5, 2));
    let stored: Vec<f32> = (0..5).map(|i| buf.get(i).unwrap().state[0]).collect();
    assert_eq!(stored, [10.0, 11.0, 7.0, 8.0, 9.0]);
    // New transitions enter with the maximal priority seen so far.
    assert!((0..5).all(|i| (buf.priority(i) - maxp).abs() < 1e-12));
    let t = buf.get(1).unwrap();
    assert_eq!((t.action, t.reward, t.terminal), (2, -11.0, false));
    assert_eq!(
        (t.next_state, t.position),
        (&[11.5f32; 3][..], &[11.0f32, -11.0][..])
    );
    assert!(buf.get(5).is_none());
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
    let mut b = SampleBatch::default();
    buf.sample(4, 1.0, &mut rng, &mut b).unwrap();
    assert_eq!((b.len(), b.states.len(), b.positions.len()), (4, 12, 8));
    for (k, &i) in b.indices.iter().enumerate() {
        let t = buf.get(i).unwrap();
        assert_eq!(&b.states[3 * k..3 * k + 3], t.state);
        assert_eq!(&b.next_states[3 * k..3 * k + 3], t.next_state);
        assert_eq!(&b.positions[2 * k..2 * k + 2], t.position);
        assert_eq!(
            (b.actions[k], b.rewards[k], b.terminals[k]),
            (t.action, t.reward, t.terminal)
        );
    }
}

#[test]
fn uniform_mode_and_errors() {
    let mut buf = ReplayBuffer::new(
        ReplayConfig {
            mode: ReplayMode::Uniform,
            ..cfg(10)
        },
        3,
        2,
    )
    .unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
    let mut b = SampleBatch::default();
    assert_eq!(
        buf.sample(4, 0.0, &mut rng, &mut b),
        Err(ReplayError::Empty)
    );
    push_n(&mut buf, 4, 0);
    let mut counts = [0usize; 4];
    for _ in 0..4000 {
        buf.sample(8, 0.0, &mut rng, &mut b).unwrap();
        assert!(b.weights.iter().all(|&w| w == 1.0));
        b.indices.iter().for_each(|&i| counts[i] += 1);
    }
    assert!(
        counts.iter().all(|&c| (7400..8600).contains(&c)),
        "{counts:?}"
    );
    buf.update_priorities(&[0], &[5.0]).unwrap();
    assert_eq!(
        buf.update_priorities(&[4], &[1.0]),
        Err(ReplayError::Index(4))
    );
    assert!(matches!(
        buf.update_priorities(&[0], &[f32::NAN]),
        Err(ReplayError::Priority(p)) if p.is_nan()
    ));
    assert_eq!(
        buf.update_priorities(&[0, 1], &[1.0]),
        Err(ReplayError::Shape {
            what: "td_errors",
            expected: 2,
            got: 1
        })
    );
    assert_eq!(
        buf.sample(0, 0.0, &mut rng, &mut b),
        Err(ReplayError::Empty)
    );
    let bad = Transition {
        state: &[0.0; 2],
        action: 0,
        reward: 0.0,
        next_state: &[0.0; 3],
        terminal: false,
        position: &[0.0; 2],
    };
    assert_eq!(
        buf.push(&bad),
        Err(ReplayError::Shape {
            what: "state",
            expected: 3,
            got: 2
        })
    );
    let nan = Transition {
        state: &[f32::NAN; 3],
        ..bad
    };
    assert_eq!(buf.push(&nan), Err(ReplayError::NonFinite("transition")));
    assert_eq!(buf.len(), 4);
    assert!(matches!(
        ReplayBuffer::new(cfg(0), 3, 2),
        Err(ReplayError::Config(m)) if m.contains("capacity and state_dim must be > 0")
    ));
    assert!(matches!(
        ReplayBuffer::new(
            ReplayConfig {
                alpha: f64::NAN,
                ..cfg(4)
            },
            3,
            2
        ),
        Err(ReplayError::Config(m)) if m.contains("alpha must be finite")
    ));
    // Position width 0 is allowed (e.g. DQN does not need positions).
    let mut nopos = ReplayBuffer::new(cfg(4), 3, 0).unwrap();
    nopos
        .push(&Transition {
            state: &[0.0; 3],
            action: 1,
            reward: 0.0,
            next_state: &[0.0; 3],
            terminal: true,
            position: &[],
        })
        .unwrap();
    assert_eq!(buf.beta(-1.0), 0.5);
    assert_eq!(buf.beta(7.0), 1.0);
}

#[test]
fn sum_tree_invariants_after_many_updates() {
    let cap = 5000; // not a power of two
    let mut t = SumTree::new(cap).unwrap();
    let mut vals = vec![0.0f64; cap];
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(77);
    for step in 0..500_000 {
        let i = rng.random_range(0..cap);
        let v = rng.random::<f64>().powi(3) * 10.0;
        t.set(i, v).unwrap();
        vals[i] = v;
        if step % 100_000 == 0 {
            assert!(t.max_invariant_error() <= 1e-12);
        }
    }
    let exact: f64 = vals.iter().sum();
    assert!(
        (t.total() - exact).abs() <= 1e-9 * exact,
        "{} vs {exact}",
        t.total()
    );
    assert!(t.max_invariant_error() <= 1e-12);
    let before = t.total();
    t.rebuild();
    assert!((t.total() - before).abs() <= 1e-9 * before);
    // Prefix search agrees with a linear scan.
    let mut cum = 0.0;
    for (i, &v) in vals.iter().enumerate().take(300) {
        if v > 0.0 {
            assert_eq!(t.find_prefix(cum + 0.5 * v), Some(i));
        }
        cum += v;
    }
}

proptest! {
    #[test]
    fn prefix_search_lands_on_positive_slot(vals in proptest::collection::vec(0.0f64..5.0, 1..70), u in 0.0f64..1.0) {
        let mut t = SumTree::new(vals.len()).unwrap();
        for (i, &v) in vals.iter().enumerate() { t.set(i, v).unwrap(); }
        let total: f64 = vals.iter().sum();
        match t.find_prefix(u * total) {
            None => prop_assert!(total == 0.0),
            Some(i) => {
                prop_assert!(vals[i] > 0.0);
                let before: f64 = vals[..i].iter().sum();
                prop_assert!(u * total >= before - 1e-9 && u * total <= before + vals[i] + 1e-9);
            }
        }
    }
}

#[test]
fn serde_round_trip_preserves_sampling() {
    let mut buf = ReplayBuffer::new(cfg(8), 3, 2).unwrap();
    push_n(&mut buf, 11, 0);
    buf.update_priorities(&[1, 4, 6], &[3.0, 0.1, 7.0]).unwrap();
    let json = serde_json::to_string(&buf).unwrap();
    let back: ReplayBuffer = serde_json::from_str(&json).unwrap();
    assert_eq!(
        (back.len(), back.next_slot(), back.max_priority()),
        (8, 3, buf.max_priority())
    );
    let (mut b1, mut b2) = (SampleBatch::default(), SampleBatch::default());
    buf.sample(8, 0.4, &mut Xoshiro256PlusPlus::seed_from_u64(1), &mut b1)
        .unwrap();
    back.sample(8, 0.4, &mut Xoshiro256PlusPlus::seed_from_u64(1), &mut b2)
        .unwrap();
    assert_eq!(
        (b1.indices, b1.weights, b1.states),
        (b2.indices, b2.weights, b2.states)
    );
    // A corrupted checkpoint is an error, not a panic.
    let bad = json.replacen("\"len\":8", "\"len\":9", 1);
    let err = serde_json::from_str::<ReplayBuffer>(&bad)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("inconsistent len/next in checkpoint"), "{err}");
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["states"].as_array_mut().unwrap().pop();
    let err = serde_json::from_value::<ReplayBuffer>(v)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("states: expected length 24, got 23"), "{err}");
}

/// A checkpointed buffer that claims a huge capacity but holds few bytes is refused before
/// anything is allocated (found by the checkpoint fuzzer: 210 bytes that allocated 4.2 GB).
#[test]
fn a_claimed_capacity_the_stored_data_does_not_back_allocates_nothing() {
    let mut buf = ReplayBuffer::new(cfg(4), 3, 2).unwrap();
    push_n(&mut buf, 2, 0);
    let bytes = postcard::to_allocvec(&buf).unwrap();
    assert_eq!(
        bytes[0], 4,
        "capacity is the first field, a one-byte varint"
    );
    for claimed in [1u64 << 40, u64::MAX / 2] {
        let mut varint = Vec::new();
        let mut v = claimed;
        while v >= 0x80 {
            varint.push((v as u8) | 0x80);
            v >>= 7;
        }
        varint.push(v as u8);
        let mut patched = varint;
        patched.extend_from_slice(&bytes[1..]);
        let err = postcard::from_bytes::<ReplayBuffer>(&patched)
            .expect_err("a 4-slot buffer's data cannot back this capacity");
        assert!(!err.to_string().is_empty());
    }
    assert!(postcard::from_bytes::<ReplayBuffer>(&bytes).is_ok());
}
