//! Process-noise sample sets `w_1..w_N` (paper section II) and the generators used to make
//! them and to draw the "true" noise during evaluation.
//!
//! Every family in [`NoiseDist`] has covariance exactly `cov * I_2`, so the paper's
//! `Sigma_w = 0.15 I_2` can be reproduced with differently shaped (heavier-tailed,
//! bounded, bimodal or biased) distributions of the same second moment:
//!
//! | family    | per-sample construction                                  | parameter from `cov`         |
//! |-----------|----------------------------------------------------------|------------------------------|
//! | Gaussian  | `w = sigma z`, `z ~ N(0, I)`                             | `sigma = sqrt(cov)`          |
//! | Laplace   | each axis Laplace(0, b), variance `2 b^2`                 | `b = sqrt(cov / 2)`          |
//! | Uniform   | each axis U(-a, a), variance `a^2 / 3`                    | `a = sqrt(3 cov)`            |
//! | Mixture   | `w = s m d + sqrt(cov - m^2) z1 d + sqrt(cov) z2 d_perp` | `m = sqrt(0.8 cov)`          |
//! | Drift     | `w = bias + sigma z` (mean `bias`, covariance `cov I`)   | `sigma = sqrt(cov)`          |
//! | Zero      | `w = 0`                                                  | -                            |
//!
//! Mixture: `d = (1, 1)/sqrt 2`, `d_perp = (-1, 1)/sqrt 2`, `s = +-1` with probability 1/2,
//! `z1, z2 ~ N(0, 1)`. It is the equal-weight mixture of `N(+-m d, cov I - m^2 d d^T)`; its
//! mean is 0 and its covariance `(m^2 + cov - m^2) d d^T + cov d_perp d_perp^T = cov I`.
//! With `m^2 = 0.8 cov` the inner standard deviation along `d` is `sqrt(0.2 cov)`, half of
//! `m`, so the two modes are clearly separated (a 1-D equal mixture is bimodal once
//! `m > sigma_inner`).
//!
//! Sampling uses only `next_u64` of the generator and explicit formulas (Box-Muller,
//! inverse CDF), so a seed gives the same samples on every platform and `rand` release
//! that keeps the generator's stream.

mod dist;
mod file;

use crate::rng::below;
use rand::Rng;
use std::fmt;
use std::path::PathBuf;

pub use dist::{NoiseDist, MIXTURE_MODE_FRACTION};
pub use file::NoiseSamples;

/// Errors from loading, generating or parsing noise specifications.
#[derive(Debug)]
#[non_exhaustive]
pub enum NoiseError {
    /// The file could not be read.
    Io {
        /// The file.
        file: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A CSV field is not a usable number.
    Field {
        /// The file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// `"w_x"` or `"w_y"`.
        field: &'static str,
        /// What is wrong with it.
        problem: FieldProblem,
    },
    /// A CSV line or JSON sample does not have exactly two values.
    Columns {
        /// The file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Number of values found.
        found: usize,
    },
    /// The JSON document is malformed or a JSON value is unusable.
    Json {
        /// The file.
        file: PathBuf,
        /// 1-based line number reported by `serde_json`.
        line: usize,
        /// 1-based column reported by `serde_json`.
        column: usize,
        /// `"w_x"`/`"w_y"` when the error sits in one coordinate.
        field: Option<&'static str>,
        /// 0-based index of the sample, when known.
        sample: Option<usize>,
        /// The parser's message.
        message: String,
    },
    /// The file holds no samples.
    Empty {
        /// The file.
        file: PathBuf,
    },
    /// A distribution parameter is out of range.
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f32,
    },
    /// A CLI noise specification could not be parsed.
    InvalidSpec {
        /// The specification as given.
        spec: String,
        /// Why it was rejected.
        reason: String,
    },
}

/// What is wrong with a single numeric field.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum FieldProblem {
    /// Not a number at all; holds the text found.
    Unparseable(String),
    /// Parsed to NaN.
    NotANumber,
    /// Parsed to +-infinity (including values beyond the `f32` range).
    Infinite,
}

impl fmt::Display for FieldProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Unparseable(text) => write!(f, "cannot parse {text:?} as a number"),
            Self::NotANumber => write!(f, "NaN is not allowed in noise samples"),
            Self::Infinite => write!(f, "infinite (or beyond f32 range) values are not allowed"),
        }
    }
}

impl fmt::Display for NoiseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { file, source } => write!(f, "{}: {source}", file.display()),
            Self::Field {
                file,
                line,
                field,
                problem,
            } => write!(
                f,
                "{}: line {line}, field `{field}`: {problem}",
                file.display()
            ),
            Self::Columns { file, line, found } => write!(
                f,
                "{}: line {line}: expected 2 values (w_x, w_y), found {found}",
                file.display()
            ),
            Self::Json {
                file,
                line,
                column,
                field,
                sample,
                message,
            } => {
                write!(f, "{}: line {line}, column {column}", file.display())?;
                if let Some(i) = sample {
                    write!(f, ", sample {i}")?;
                }
                if let Some(name) = field {
                    write!(f, ", field `{name}`")?;
                }
                write!(f, ": {message}")
            }
            Self::Empty { file } => write!(f, "{}: no noise samples found", file.display()),
            Self::InvalidParameter { name, value } => {
                write!(f, "noise parameter `{name}` = {value} is invalid")
            }
            Self::InvalidSpec { spec, reason } => write!(f, "noise spec {spec:?}: {reason}"),
        }
    }
}

impl std::error::Error for NoiseError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Where evaluation draws its "true" noise from.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum NoiseSource {
    /// Fresh i.i.d. draws from a distribution.
    Dist(NoiseDist),
    /// Uniform resampling, with replacement, of a fixed sample set.
    Samples(NoiseSamples),
}

impl NoiseSource {
    /// Checks the distribution parameters, or that the sample set is non-empty and finite.
    pub fn validate(&self) -> Result<(), NoiseError> {
        match self {
            Self::Dist(d) => d.validate(),
            Self::Samples(s) => {
                if s.is_empty() {
                    return Err(NoiseError::InvalidParameter {
                        name: "samples",
                        value: 0.0,
                    });
                }
                match s.samples.iter().flatten().find(|v| !v.is_finite()) {
                    Some(&value) => Err(NoiseError::InvalidParameter {
                        name: "samples",
                        value,
                    }),
                    None => Ok(()),
                }
            }
        }
    }

    /// One draw; an empty sample set (rejected by [`NoiseSource::validate`]) gives zero noise.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> [f32; 2] {
        match self {
            Self::Dist(d) => d.sample(rng),
            Self::Samples(s) => {
                if s.samples.is_empty() {
                    return [0.0, 0.0];
                }
                s.samples[below(rng, s.samples.len())]
            }
        }
    }
}
