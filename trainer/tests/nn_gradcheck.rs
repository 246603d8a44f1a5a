//! Finite-difference check of the analytic MLP gradients against an f64 reference.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use trainer::nn::{q_loss, Grads, Head, LossKind, Mlp, Workspace};

/// f64 copy of the parameters and a reference forward/loss.
struct Ref {
    layers: Vec<(Vec<f64>, Vec<f64>, usize, usize)>,
    head: Head,
}

impl Ref {
    fn new(net: &Mlp) -> Self {
        let layers = net
            .layers
            .iter()
            .map(|l| {
                let w = l.w.iter().map(|&x| f64::from(x)).collect();
                let b = l.b.iter().map(|&x| f64::from(x)).collect();
                (w, b, l.inputs, l.outputs)
            })
            .collect();
        Ref {
            layers,
            head: net.head,
        }
    }

    /// Q-values of one row and the smallest |pre-activation| on hidden layers.
    fn q(&self, x: &[f64]) -> (Vec<f64>, f64) {
        let mut h = x.to_vec();
        let mut min_abs = f64::INFINITY;
        let n = self.layers.len();
        for (li, (w, b, ni, no)) in self.layers.iter().enumerate() {
            let mut z: Vec<f64> = (0..*no)
                .map(|j| b[j] + (0..*ni).map(|k| w[j * ni + k] * h[k]).sum::<f64>())
                .collect();
            if li + 1 < n {
                min_abs = z.iter().fold(min_abs, |m, v| m.min(v.abs()));
                z.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            h = z;
        }
        let q = match self.head {
            Head::Plain => h,
            Head::Dueling => {
                let mean = h[1..].iter().sum::<f64>() / (h.len() - 1) as f64;
                h[1..].iter().map(|a| h[0] + a - mean).collect()
            }
        };
        (q, min_abs)
    }

    fn loss(&self, kind: LossKind, xs: &[Vec<f64>], acts: &[u32], ys: &[f64], ws: &[f64]) -> f64 {
        let mut total = 0.0;
        for i in 0..xs.len() {
            let d = self.q(&xs[i]).0[acts[i] as usize] - ys[i];
            let l = match kind {
                LossKind::Mse => d * d,
                LossKind::Huber { delta } => {
                    let delta = f64::from(delta);
                    if d.abs() <= delta {
                        0.5 * d * d
                    } else {
                        delta * (d.abs() - 0.5 * delta)
                    }
                }
            };
            total += ws[i] * l;
        }
        total / xs.len() as f64
    }
}

fn check(sizes: &[usize], head: Head, kind: LossKind, seed: u64) {
    let net = Mlp::new(sizes, head, seed).unwrap();
    let reference = Ref::new(&net);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0xabcdef);
    let (ni, na, batch) = (net.inputs(), net.actions(), 6);
    // Rows whose hidden pre-activations are all far from the ReLU kink, so central
    // differences never straddle a kink.
    let mut xs: Vec<Vec<f64>> = Vec::new();
    while xs.len() < batch {
        let x: Vec<f64> = (0..ni)
            .map(|_| f64::from(rng.random_range(-1.0f32..1.0)))
            .collect();
        if reference.q(&x).1 > 0.02 {
            xs.push(x);
        }
    }
    let acts: Vec<u32> = (0..batch).map(|i| (i * 5 % na) as u32).collect();
    // Targets at offsets on both sides of the Huber transition (|d| in [0.1,0.9] or [1.2,3]).
    let ys: Vec<f64> = xs
        .iter()
        .zip(&acts)
        .enumerate()
        .map(|(i, (x, &a))| {
            let mag = if i % 2 == 0 {
                rng.random_range(0.1..0.9)
            } else {
                rng.random_range(1.2..3.0)
            };
            let sign = if i % 3 == 0 { -1.0 } else { 1.0 };
            reference.q(x).0[a as usize] + sign * mag
        })
        .collect();
    let wts: Vec<f64> = (0..batch).map(|i| 0.3 + 0.1 * i as f64).collect();

    // Analytic gradient in f32.
    let x32: Vec<f32> = xs.iter().flatten().map(|&v| v as f32).collect();
    let y32: Vec<f32> = ys.iter().map(|&v| v as f32).collect();
    let w32: Vec<f32> = wts.iter().map(|&v| v as f32).collect();
    let mut ws = Workspace::new();
    let q = net.forward(&x32, batch, &mut ws).unwrap().to_vec();
    let mut dq = vec![0.0; batch * na];
    let mut td = vec![0.0; batch];
    q_loss(kind, &q, na, &acts, &y32, Some(&w32), &mut dq, &mut td).unwrap();
    let mut grads = Grads::zeros_like(&net);
    net.backward(&mut ws, &dq, &mut grads).unwrap();

    let gmax = grads.iter().fold(0.0f32, |m, g| m.max(g.abs())) as f64;
    let h = 1e-5;
    let mut pert = Ref::new(&net);
    let mut worst = 0.0f64;
    for li in 0..net.layers.len() {
        for is_bias in [false, true] {
            let n = if is_bias {
                net.layers[li].b.len()
            } else {
                net.layers[li].w.len()
            };
            for k in 0..n {
                let orig = if is_bias {
                    pert.layers[li].1[k]
                } else {
                    pert.layers[li].0[k]
                };
                let mut eval = |v: f64| {
                    if is_bias {
                        pert.layers[li].1[k] = v;
                    } else {
                        pert.layers[li].0[k] = v;
                    }
                    pert.loss(kind, &xs, &acts, &ys, &wts)
                };
                let num = (eval(orig + h) - eval(orig - h)) / (2.0 * h);
                eval(orig);
                let ana = f64::from(if is_bias {
                    grads.layers[li].b[k]
                } else {
                    grads.layers[li].w[k]
                });
                let err = (ana - num).abs();
                let tol = 2e-3 * num.abs() + 1e-4 * gmax + 1e-7;
                assert!(
                    err <= tol,
                    "{head:?} {kind:?} layer {li} {} {k}: analytic {ana} vs numeric {num}",
                    if is_bias { "bias" } else { "weight" }
                );
                worst = worst.max(err / (num.abs() + 1e-3 * gmax));
            }
        }
    }
    assert!(worst.is_finite());
}

#[test]
fn gradients_match_finite_differences_plain() {
    for (seed, kind) in [(1, LossKind::Mse), (2, LossKind::huber())] {
        check(&[8, 16, 16, 9], Head::Plain, kind, seed);
    }
}

#[test]
fn gradients_match_finite_differences_dueling() {
    for (seed, kind) in [(3, LossKind::Mse), (4, LossKind::huber())] {
        check(&[8, 16, 16, 9], Head::Dueling, kind, seed);
    }
}

#[test]
fn gradients_match_finite_differences_other_depths() {
    check(&[5, 7, 4], Head::Plain, LossKind::Mse, 5);
    check(&[3, 6, 5, 4, 3], Head::Dueling, LossKind::huber(), 6);
}

#[test]
fn input_gradient_matches_finite_differences() {
    let net = Mlp::new(&[4, 12, 12, 3], Head::Dueling, 9).unwrap();
    let reference = Ref::new(&net);
    let x = [0.3f32, -0.7, 0.2, 0.9];
    let x64: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
    assert!(reference.q(&x64).1 > 1e-3, "pick another input");
    let mut ws = Workspace::new();
    net.forward(&x, 1, &mut ws).unwrap();
    let mut dx = [0.0f32; 4];
    net.backward_full(&mut ws, &[0.0, 1.0, 0.0], None, Some(&mut dx))
        .unwrap();
    for k in 0..4 {
        let h = 1e-6;
        let mut xp = x64.clone();
        xp[k] += h;
        let mut xm = x64.clone();
        xm[k] -= h;
        let num = (reference.q(&xp).0[1] - reference.q(&xm).0[1]) / (2.0 * h);
        assert!(
            (f64::from(dx[k]) - num).abs() < 1e-3 * (1.0 + num.abs()),
            "{k}: {} vs {num}",
            dx[k]
        );
    }
}
