//! Wasserstein ambiguity-set radius (paper Lemma 1) from a noise sample set.
//!
//! `eps = rho * sqrt(2 / N * ln(1 / beta))` with `rho` the diameter of the support of the
//! empirical distribution. The paper uses the exact diameter; the authors' code uses
//! `2 * max_i ||w_i - mean(w)||_inf`, which gave their `eps = 0.06704` for 1e4 samples of
//! `N(0, 0.15 I)`. Both are offered through [`DiameterRule`].

use crate::hull::{self, HullError};

/// Errors from the radius computation.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum RadiusError {
    /// `beta` is not in the open interval `(0, 1)`.
    InvalidBeta {
        /// The offending value.
        beta: f32,
    },
    /// The diameter `rho` is negative or not finite.
    InvalidDiameter {
        /// The offending value.
        rho: f32,
    },
    /// No samples were given (`N = 0`).
    NoSamples,
    /// The sample at this index has a NaN or infinite coordinate.
    NonFiniteSample {
        /// Index into the sample slice.
        index: usize,
    },
    /// The exact-diameter computation failed (e.g. scratch too small).
    Hull(HullError),
}

impl core::fmt::Display for RadiusError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::InvalidBeta { beta } => write!(f, "confidence beta = {beta} must be in (0, 1)"),
            Self::InvalidDiameter { rho } => {
                write!(f, "support diameter {rho} must be finite and >= 0")
            }
            Self::NoSamples => write!(f, "the noise sample set is empty"),
            Self::NonFiniteSample { index } => write!(f, "noise sample {index} is not finite"),
            Self::Hull(e) => write!(f, "diameter computation failed: {e}"),
        }
    }
}

impl core::error::Error for RadiusError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Hull(e) => Some(e),
            _ => None,
        }
    }
}

impl From<HullError> for RadiusError {
    fn from(e: HullError) -> Self {
        match e {
            HullError::NonFinite { index } => Self::NonFiniteSample { index },
            other => Self::Hull(other),
        }
    }
}

/// How the support diameter `rho` of the sample set is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum DiameterRule {
    /// The exact Euclidean diameter (convex hull + rotating calipers), as in the paper.
    #[default]
    Exact,
    /// The authors' code: `2 * max_i ||w_i - mean(w)||_inf`. Needs no scratch.
    AuthorsInfNorm,
}

/// Lemma 1: `rho * sqrt(2 / n * ln(1 / beta))`, evaluated in f64.
pub fn wasserstein_radius(rho: f32, n: usize, beta: f32) -> Result<f32, RadiusError> {
    if !(rho.is_finite() && rho >= 0.0) {
        return Err(RadiusError::InvalidDiameter { rho });
    }
    if n == 0 {
        return Err(RadiusError::NoSamples);
    }
    if !(beta > 0.0 && beta < 1.0) {
        return Err(RadiusError::InvalidBeta { beta });
    }
    let ln_inv_beta = -libm::log(f64::from(beta));
    Ok((f64::from(rho) * libm::sqrt(2.0 / n as f64 * ln_inv_beta)) as f32)
}

/// The support diameter of `samples` under `rule`.
///
/// `scratch` must hold [`hull::hull_scratch_len`]`(samples.len())` points for
/// [`DiameterRule::Exact`]; it is unused (may be empty) for
/// [`DiameterRule::AuthorsInfNorm`].
pub fn sample_diameter(
    samples: &[[f32; 2]],
    rule: DiameterRule,
    scratch: &mut [[f32; 2]],
) -> Result<f32, RadiusError> {
    if samples.is_empty() {
        return Err(RadiusError::NoSamples);
    }
    if let Some(index) = samples
        .iter()
        .position(|w| !(w[0].is_finite() && w[1].is_finite()))
    {
        return Err(RadiusError::NonFiniteSample { index });
    }
    match rule {
        DiameterRule::Exact => Ok(hull::diameter(samples, scratch)?),
        DiameterRule::AuthorsInfNorm => {
            let n = samples.len() as f64;
            let (sx, sy) = samples.iter().fold((0.0_f64, 0.0_f64), |(x, y), w| {
                (x + f64::from(w[0]), y + f64::from(w[1]))
            });
            let (mx, my) = (sx / n, sy / n);
            let max_dev = samples.iter().fold(0.0_f64, |acc, w| {
                acc.max(libm::fabs(f64::from(w[0]) - mx))
                    .max(libm::fabs(f64::from(w[1]) - my))
            });
            Ok((2.0 * max_dev) as f32)
        }
    }
}

/// Radius of the Wasserstein ball for `samples`: [`sample_diameter`] then
/// [`wasserstein_radius`] with `N = samples.len()`.
pub fn radius_from_samples(
    samples: &[[f32; 2]],
    rule: DiameterRule,
    beta: f32,
    scratch: &mut [[f32; 2]],
) -> Result<f32, RadiusError> {
    if !(beta > 0.0 && beta < 1.0) {
        return Err(RadiusError::InvalidBeta { beta });
    }
    let rho = sample_diameter(samples, rule, scratch)?;
    wasserstein_radius(rho, samples.len(), beta)
}

/// [`radius_from_samples`] with heap-allocated scratch.
#[cfg(feature = "alloc")]
pub fn radius_from_samples_vec(
    samples: &[[f32; 2]],
    rule: DiameterRule,
    beta: f32,
) -> Result<f32, RadiusError> {
    let len = match rule {
        DiameterRule::Exact => hull::hull_scratch_len(samples.len()),
        DiameterRule::AuthorsInfNorm => 0,
    };
    let mut scratch = alloc::vec![[0.0_f32; 2]; len];
    radius_from_samples(samples, rule, beta, &mut scratch)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SQUARE: [[f32; 2]; 4] = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];

    #[test]
    fn formula_by_hand() {
        // sqrt(2/4 * ln 10) = 1.0729830..., times sqrt(2) = 1.5174271...
        let mut scratch = [[0.0_f32; 2]; 9];
        let eps = radius_from_samples(&SQUARE, DiameterRule::Exact, 0.1, &mut scratch);
        assert!(eps.is_ok_and(|e| (e - 1.517_427_1).abs() < 1e-6), "{eps:?}");
        let d = sample_diameter(&SQUARE, DiameterRule::Exact, &mut scratch);
        assert_eq!(d, Ok(core::f32::consts::SQRT_2));
        // Authors' rule on the square: mean (0.5, 0.5), max inf-norm deviation 0.5.
        assert_eq!(
            sample_diameter(&SQUARE, DiameterRule::AuthorsInfNorm, &mut []),
            Ok(1.0)
        );
        let r = wasserstein_radius(1.0, 10_000, 0.1);
        assert!(r.is_ok_and(|r| (r - 0.021_459_7).abs() < 1e-7), "{r:?}");
        assert_eq!(wasserstein_radius(0.0, 1, 0.5), Ok(0.0));
    }

    #[test]
    fn rejects_bad_inputs() {
        assert_eq!(wasserstein_radius(1.0, 0, 0.1), Err(RadiusError::NoSamples));
        for beta in [0.0, 1.0, -0.5, f32::NAN] {
            assert!(matches!(
                wasserstein_radius(1.0, 10, beta),
                Err(RadiusError::InvalidBeta { .. })
            ));
        }
        for rho in [-1.0, f32::INFINITY, f32::NAN] {
            assert!(matches!(
                wasserstein_radius(rho, 10, 0.1),
                Err(RadiusError::InvalidDiameter { .. })
            ));
        }
        let bad = [[0.0, 0.0], [1.0, f32::INFINITY]];
        assert_eq!(
            sample_diameter(&bad, DiameterRule::AuthorsInfNorm, &mut []),
            Err(RadiusError::NonFiniteSample { index: 1 })
        );
        assert_eq!(
            sample_diameter(&[], DiameterRule::Exact, &mut []),
            Err(RadiusError::NoSamples)
        );
        assert_eq!(
            sample_diameter(&SQUARE, DiameterRule::Exact, &mut []),
            Err(RadiusError::Hull(HullError::ScratchTooSmall {
                required: 9,
                provided: 0
            }))
        );
    }

    /// SplitMix64, enough for a reproducible test sample.
    struct SplitMix(u64);

    impl SplitMix {
        fn next_unit(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            // 53 random bits in (0, 1]: never 0, so ln() below is finite.
            ((z >> 11) as f64 + 1.0) / (1u64 << 53) as f64
        }
    }

    #[cfg(feature = "alloc")]
    #[test]
    fn authors_radius_for_gaussian_noise() {
        let mut rng = SplitMix(0x5EED_2022);
        let sigma = libm::sqrt(0.15);
        let mut samples = alloc::vec::Vec::with_capacity(10_000);
        while samples.len() < 10_000 {
            let (u1, u2) = (rng.next_unit(), rng.next_unit());
            let r = sigma * libm::sqrt(-2.0 * libm::log(u1));
            let t = core::f64::consts::TAU * u2;
            samples.push([(r * libm::cos(t)) as f32, (r * libm::sin(t)) as f32]);
        }
        let eps = radius_from_samples_vec(&samples, DiameterRule::AuthorsInfNorm, 0.1);
        assert!(eps.is_ok_and(|e| (e - 0.067).abs() < 0.01), "{eps:?}");
        let exact = radius_from_samples_vec(&samples, DiameterRule::Exact, 0.1);
        // Both rules measure a spread of about 8 sigma here.
        assert!(exact.is_ok_and(|e| (e - 0.067).abs() < 0.02), "{exact:?}");
    }
}
