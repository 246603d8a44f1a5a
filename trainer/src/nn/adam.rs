//! Adam optimiser (Kingma & Ba 2015) with optional global gradient-norm clipping.
//!
//! The update follows PyTorch's `torch.optim.Adam` exactly (bias corrections applied to
//! the step size and to `sqrt(v)`), so learning rates carry over from the authors' code.

use super::{Grads, Mlp, NnError};
use serde::{Deserialize, Serialize};

/// Adam hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Learning rate (paper: 1e-4).
    pub lr: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Denominator guard.
    pub eps: f32,
    /// If set, gradients are rescaled so their global L2 norm is at most this.
    pub clip_norm: Option<f32>,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            clip_norm: None,
        }
    }
}

impl AdamConfig {
    fn check(&self) -> Result<(), NnError> {
        let ok = self.lr.is_finite()
            && self.lr >= 0.0
            && (0.0..1.0).contains(&self.beta1)
            && (0.0..1.0).contains(&self.beta2)
            && self.eps > 0.0
            && self.clip_norm.is_none_or(|c| c > 0.0 && c.is_finite());
        if ok {
            Ok(())
        } else {
            Err(NnError::Invalid(format!("bad Adam config {self:?}")))
        }
    }
}

/// Per-step constants of the update.
struct Consts {
    b1: f32,
    b2: f32,
    scale: f32,
    step: f32,
    inv_sqrt_bc2: f32,
    eps: f32,
}

super::avx_dispatched! {
    /// The elementwise Adam update on one parameter buffer (bound by `sqrtps`/`divps`; it was
    /// 13% of a DQN step before the AVX build of it).
    fn update(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: &Consts) {
        let n = p.len();
        // Equal-length reslicing lets LLVM drop bounds checks and vectorise the loop.
        let (g, m, v) = (&g[..n], &mut m[..n], &mut v[..n]);
        for i in 0..n {
            let gi = g[i] * k.scale;
            m[i] = k.b1 * m[i] + (1.0 - k.b1) * gi;
            v[i] = k.b2 * v[i] + (1.0 - k.b2) * gi * gi;
            p[i] -= k.step * m[i] / (v[i].sqrt() * k.inv_sqrt_bc2 + k.eps);
        }
    }
}

/// What one [`Adam::step`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamStepInfo {
    /// Global L2 norm of the gradient before clipping.
    pub grad_norm: f64,
    /// Whether clipping rescaled the gradient.
    pub clipped: bool,
}

/// Adam state: config, step count and both moment estimates (serializable checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    /// Hyperparameters (may be changed between steps, e.g. for lr schedules).
    pub config: AdamConfig,
    t: u64,
    m: Grads,
    v: Grads,
}

impl Adam {
    /// Fresh state (zero moments) for parameters shaped like `net`.
    pub fn new(config: AdamConfig, net: &Mlp) -> Result<Self, NnError> {
        config.check()?;
        Ok(Adam {
            config,
            t: 0,
            m: Grads::zeros_like(net),
            v: Grads::zeros_like(net),
        })
    }

    /// Backpropagates the output gradient `dq` of the last [`Mlp::forward`] into `grads`
    /// (allocated on first use) and takes one [`Adam::step`] on `net`.
    pub fn descend(
        &mut self,
        net: &mut Mlp,
        ws: &mut super::mlp::Workspace,
        dq: &[f32],
        grads: &mut Option<Grads>,
    ) -> Result<AdamStepInfo, NnError> {
        let grads = grads.get_or_insert_with(|| Grads::zeros_like(net));
        grads.zero();
        net.backward(ws, dq, grads)?;
        self.step(net, grads)
    }

    /// Number of steps taken so far.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// Applies one update to `net` from `grads` (which are not modified).
    ///
    /// Returns an error, leaving `net` and the state unchanged, if shapes differ or the
    /// gradient is not finite.
    pub fn step(&mut self, net: &mut Mlp, grads: &Grads) -> Result<AdamStepInfo, NnError> {
        self.config.check()?;
        if !grads.matches(net) || !self.m.matches(net) {
            return Err(NnError::Invalid(
                "Adam state/grads shaped for another net".into(),
            ));
        }
        let grad_norm = grads.norm();
        if !grad_norm.is_finite() {
            return Err(NnError::NonFinite("gradient"));
        }
        let c = self.config;
        let scale = match c.clip_norm {
            Some(max) if grad_norm > f64::from(max) => (f64::from(max) / grad_norm) as f32,
            _ => 1.0,
        };
        self.t += 1;
        // Bias corrections in f64: beta^t underflows gracefully and stays exact for small t.
        let t = i32::try_from(self.t).unwrap_or(i32::MAX);
        let bc1 = 1.0 - f64::from(c.beta1).powi(t);
        let bc2 = 1.0 - f64::from(c.beta2).powi(t);
        let step = (f64::from(c.lr) / bc1) as f32;
        let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
        let (b1, b2) = (c.beta1, c.beta2);
        for (li, layer) in net.layers.iter_mut().enumerate() {
            let (g, m, v) = (
                &grads.layers[li],
                &mut self.m.layers[li],
                &mut self.v.layers[li],
            );
            let k = Consts {
                b1,
                b2,
                scale,
                step,
                inv_sqrt_bc2,
                eps: c.eps,
            };
            update(&mut layer.w, &g.w, &mut m.w, &mut v.w, &k);
            update(&mut layer.b, &g.b, &mut m.b, &mut v.b, &k);
        }
        Ok(AdamStepInfo {
            grad_norm,
            clipped: scale < 1.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{test_wave, Head, Mlp};

    #[test]
    fn the_dispatched_update_is_bit_identical_to_the_portable_loop() {
        let n = 1003; // not a multiple of any vector width
        let (p0, g) = (test_wave(n, 0.0), test_wave(n, 9.0));
        let m0 = test_wave(n, 3.0);
        let v0: Vec<f32> = test_wave(n, 5.0).iter().map(|v| v.abs()).collect();
        let k = Consts {
            b1: 0.9,
            b2: 0.999,
            scale: 0.7,
            step: 1e-3,
            inv_sqrt_bc2: 1.3,
            eps: 1e-8,
        };
        let (mut p2, mut m2, mut v2) = (p0.clone(), m0.clone(), v0.clone());
        for i in 0..n {
            let gi = g[i] * k.scale;
            m2[i] = k.b1 * m2[i] + (1.0 - k.b1) * gi;
            v2[i] = k.b2 * v2[i] + (1.0 - k.b2) * gi * gi;
            p2[i] -= k.step * m2[i] / (v2[i].sqrt() * k.inv_sqrt_bc2 + k.eps);
        }
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let check = |p1: &[f32], m1: &[f32], v1: &[f32]| {
            assert_eq!(bits(p1), bits(&p2));
            assert_eq!(bits(m1), bits(&m2));
            assert_eq!(bits(v1), bits(&v2));
        };
        let ran = each_copy!(update, f => {
            let (mut p1, mut m1, mut v1) = (p0.clone(), m0.clone(), v0.clone());
            f(&mut p1, &g, &mut m1, &mut v1, &k);
            check(&p1, &m1, &v1);
        });
        let (mut p1, mut m1, mut v1) = (p0.clone(), m0.clone(), v0.clone());
        update(&mut p1, &g, &mut m1, &mut v1, &k);
        check(&p1, &m1, &v1);
        assert!(ran.contains(&"portable"), "{ran:?}");
    }

    #[test]
    fn first_step_moves_each_param_by_lr_against_gradient_sign() {
        let mut net = Mlp::new(&[2, 3, 2], Head::Plain, 1).unwrap();
        let before = net.clone();
        let mut g = Grads::zeros_like(&net);
        for (i, l) in g.layers.iter_mut().enumerate() {
            l.w.iter_mut()
                .enumerate()
                .for_each(|(j, x)| *x = if (i + j) % 2 == 0 { 0.3 } else { -2.0 });
        }
        let mut adam = Adam::new(
            AdamConfig {
                lr: 0.01,
                ..Default::default()
            },
            &net,
        )
        .unwrap();
        adam.step(&mut net, &g).unwrap();
        // Adam's first step is lr * g / (|g| + eps) = +-lr for every non-zero gradient.
        for ((a, b), gl) in net.layers.iter().zip(&before.layers).zip(&g.layers) {
            for ((x, y), &gg) in a.w.iter().zip(&b.w).zip(&gl.w) {
                assert!((y - x - 0.01 * gg.signum()).abs() < 1e-6);
            }
            assert_eq!(a.b, b.b);
        }
        let json = serde_json::to_string(&adam).unwrap();
        let back: Adam = serde_json::from_str(&json).unwrap();
        assert_eq!(back, adam);
    }

    #[test]
    fn clipping_and_errors() {
        let mut net = Mlp::new(&[2, 2], Head::Plain, 1).unwrap();
        let mut g = Grads::zeros_like(&net);
        g.layers[0].w[0] = 30.0;
        g.layers[0].b[0] = 40.0;
        let cfg = AdamConfig {
            clip_norm: Some(5.0),
            ..Default::default()
        };
        let mut adam = Adam::new(cfg, &net).unwrap();
        let info = adam.step(&mut net, &g).unwrap();
        assert!((info.grad_norm - 50.0).abs() < 1e-9 && info.clipped);
        g.layers[0].w[1] = f32::NAN;
        let snapshot = net.clone();
        assert!(matches!(
            adam.step(&mut net, &g),
            Err(NnError::NonFinite("gradient"))
        ));
        assert_eq!(net, snapshot);
        assert_eq!(adam.steps(), 1);
        let other = Mlp::new(&[3, 2], Head::Plain, 1).unwrap();
        assert!(matches!(
            adam.step(&mut other.clone(), &Grads::zeros_like(&other)),
            Err(NnError::Invalid(m)) if m.contains("another net")
        ));
        assert!(matches!(
            Adam::new(
                AdamConfig {
                    beta1: 1.0,
                    ..Default::default()
                },
                &net
            ),
            Err(NnError::Invalid(m)) if m.contains("bad Adam config")
        ));
    }
}
