//! The noise families: every one has covariance exactly `cov * I_2` (see the module table
//! of [`crate::noise`]).

use crate::rng::{laplace, normal_pair, unit_f64, SimRng};
use rand::{Rng, SeedableRng};
use std::fmt;
use std::str::FromStr;

use super::{NoiseError, NoiseSamples};

/// A 2-D noise distribution with covariance `cov * I` (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NoiseDist {
    /// `N(0, cov I)`.
    Gaussian {
        /// Per-axis variance.
        cov: f32,
    },
    /// Independent Laplace axes with scale `sqrt(cov / 2)`.
    Laplace {
        /// Per-axis variance.
        cov: f32,
    },
    /// Independent uniform axes on `[-sqrt(3 cov), sqrt(3 cov)]`.
    Uniform {
        /// Per-axis variance.
        cov: f32,
    },
    /// Zero-mean two-component Gaussian mixture along the diagonal, total covariance `cov I`.
    Mixture {
        /// Per-axis variance of the whole mixture.
        cov: f32,
    },
    /// `N(bias, cov I)`: a biased drift.
    Drift {
        /// Per-axis variance.
        cov: f32,
        /// Mean shift.
        bias: [f32; 2],
    },
    /// No noise.
    Zero,
}

/// Squared mode offset of [`NoiseDist::Mixture`] as a fraction of `cov`.
pub const MIXTURE_MODE_FRACTION: f64 = 0.8;

impl NoiseDist {
    /// Rejects negative or non-finite variances and non-finite biases.
    pub fn validate(&self) -> Result<(), NoiseError> {
        let check = |name: &'static str, value: f32, nonneg: bool| {
            if value.is_finite() && (!nonneg || value >= 0.0) {
                Ok(())
            } else {
                Err(NoiseError::InvalidParameter { name, value })
            }
        };
        match *self {
            Self::Gaussian { cov }
            | Self::Laplace { cov }
            | Self::Uniform { cov }
            | Self::Mixture { cov } => check("cov", cov, true),
            Self::Drift { cov, bias } => {
                check("cov", cov, true)?;
                check("bias_x", bias[0], false)?;
                check("bias_y", bias[1], false)
            }
            Self::Zero => Ok(()),
        }
    }

    /// The mean of the distribution (zero except for [`NoiseDist::Drift`]).
    pub fn mean(&self) -> [f32; 2] {
        match self {
            Self::Drift { bias, .. } => *bias,
            _ => [0.0, 0.0],
        }
    }

    /// The per-axis variance (`cov`; 0 for [`NoiseDist::Zero`]).
    pub fn variance(&self) -> f32 {
        match *self {
            Self::Gaussian { cov }
            | Self::Laplace { cov }
            | Self::Uniform { cov }
            | Self::Mixture { cov }
            | Self::Drift { cov, .. } => cov,
            Self::Zero => 0.0,
        }
    }

    /// One draw `w`. Assumes [`NoiseDist::validate`] passed (a negative cov gives NaN).
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> [f32; 2] {
        match *self {
            Self::Gaussian { cov } => {
                let s = f64::from(cov).sqrt();
                let [a, b] = normal_pair(rng);
                [(s * a) as f32, (s * b) as f32]
            }
            Self::Laplace { cov } => {
                let b = (f64::from(cov) / 2.0).sqrt();
                [laplace(rng, b) as f32, laplace(rng, b) as f32]
            }
            Self::Uniform { cov } => {
                let a = (3.0 * f64::from(cov)).sqrt();
                let x = (2.0 * unit_f64(rng) - 1.0) * a;
                let y = (2.0 * unit_f64(rng) - 1.0) * a;
                [x as f32, y as f32]
            }
            Self::Mixture { cov } => {
                let cov = f64::from(cov);
                let m = (MIXTURE_MODE_FRACTION * cov).sqrt();
                let inner = ((1.0 - MIXTURE_MODE_FRACTION) * cov).sqrt();
                let sign = if rng.next_u64() >> 63 == 0 { 1.0 } else { -1.0 };
                let [z1, z2] = normal_pair(rng);
                let along = sign * m + inner * z1;
                let across = cov.sqrt() * z2;
                let h = std::f64::consts::FRAC_1_SQRT_2;
                [((along - across) * h) as f32, ((along + across) * h) as f32]
            }
            Self::Drift { cov, bias } => {
                let s = f64::from(cov).sqrt();
                let [a, b] = normal_pair(rng);
                [bias[0] + (s * a) as f32, bias[1] + (s * b) as f32]
            }
            Self::Zero => [0.0, 0.0],
        }
    }

    /// `n` i.i.d. draws from a generator seeded with `seed`.
    pub fn generate(&self, n: usize, seed: u64) -> Result<NoiseSamples, NoiseError> {
        self.validate()?;
        let mut rng = SimRng::seed_from_u64(seed);
        let samples = (0..n).map(|_| self.sample(&mut rng)).collect();
        Ok(NoiseSamples { samples })
    }
}

impl fmt::Display for NoiseDist {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Gaussian { cov } => write!(f, "gaussian:{cov}"),
            Self::Laplace { cov } => write!(f, "laplace:{cov}"),
            Self::Uniform { cov } => write!(f, "uniform:{cov}"),
            Self::Mixture { cov } => write!(f, "mixture:{cov}"),
            Self::Drift { cov, bias } => write!(f, "drift:{cov}:{},{}", bias[0], bias[1]),
            Self::Zero => write!(f, "zero"),
        }
    }
}

impl FromStr for NoiseDist {
    type Err = NoiseError;

    /// Parses `gaussian:C`, `laplace:C`, `uniform:C`, `mixture:C`, `drift:C:BX,BY`, `zero`.
    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let bad = |reason: &str| NoiseError::InvalidSpec {
            spec: spec.to_string(),
            reason: reason.to_string(),
        };
        let num = |text: &str, what: &str| {
            text.trim()
                .parse::<f32>()
                .map_err(|_| bad(&format!("{what} {text:?} is not a number")))
        };
        let parts: Vec<&str> = spec.trim().split(':').collect();
        let (kind, params) = parts.split_first().unwrap_or((&"", &[]));
        let kind = kind.to_ascii_lowercase();
        let dist =
            match (kind.as_str(), params) {
                ("zero", []) => Self::Zero,
                ("gaussian", [c]) => Self::Gaussian {
                    cov: num(c, "cov")?,
                },
                ("laplace", [c]) => Self::Laplace {
                    cov: num(c, "cov")?,
                },
                ("uniform", [c]) => Self::Uniform {
                    cov: num(c, "cov")?,
                },
                ("mixture", [c]) => Self::Mixture {
                    cov: num(c, "cov")?,
                },
                ("drift", [c, b]) => {
                    let xy: Vec<&str> = b.split(',').collect();
                    let [bx, by] = xy.as_slice() else {
                        return Err(bad("drift bias must be `BX,BY`"));
                    };
                    Self::Drift {
                        cov: num(c, "cov")?,
                        bias: [num(bx, "bias x")?, num(by, "bias y")?],
                    }
                }
                ("zero" | "gaussian" | "laplace" | "uniform" | "mixture" | "drift", _) => {
                    return Err(bad("wrong number of `:`-separated parameters"))
                }
                _ => return Err(bad(
                    "expected gaussian:C, laplace:C, uniform:C, mixture:C, drift:C:BX,BY or zero",
                )),
            };
        dist.validate().map_err(|e| bad(&e.to_string()))?;
        Ok(dist)
    }
}
