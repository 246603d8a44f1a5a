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

use crate::env::rng::{below, laplace, normal_pair, unit_f64, SimRng};
use rand::{Rng, SeedableRng};
use serde::de::{self, IgnoredAny, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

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

const FIELDS: [&str; 2] = ["w_x", "w_y"];

/// A finite set of 2-D noise samples (the paper's `w_hat_1..w_hat_N`).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct NoiseSamples {
    /// The samples `(w_x, w_y)`; all finite.
    pub samples: Vec<[f32; 2]>,
}

impl NoiseSamples {
    /// Loads a CSV (`.csv`) or JSON (`.json`) file; other extensions are sniffed by content.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, NoiseError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| NoiseError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let json = match ext.as_deref() {
            Some("json") => true,
            Some("csv") => false,
            _ => matches!(text.trim_start().chars().next(), Some('[' | '{')),
        };
        let samples = if json {
            parse_json(&text, path)?
        } else {
            parse_csv(&text, path)?
        };
        if samples.is_empty() {
            return Err(NoiseError::Empty {
                file: path.to_path_buf(),
            });
        }
        Ok(Self { samples })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Writes the samples as `w_x,w_y` CSV with a header; floats round-trip exactly.
    pub fn to_csv(&self) -> String {
        let mut out = String::from("w_x,w_y\n");
        for [x, y] in &self.samples {
            out.push_str(&format!("{x:?},{y:?}\n"));
        }
        out
    }
}

/// Parses `w_x,w_y` lines; `#` starts a comment, blank lines are skipped, and the first
/// content line is a header when none of its fields parses as a number.
fn parse_csv(text: &str, file: &Path) -> Result<Vec<[f32; 2]>, NoiseError> {
    let mut samples = Vec::new();
    let mut seen_content = false;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let fields: Vec<&str> = content.split(',').map(str::trim).collect();
        let first = !seen_content;
        seen_content = true;
        // Rust's float parser accepts "nan"/"inf", so a header is recognised only when no
        // field parses at all; a NaN row is then still rejected below.
        if first && fields.iter().all(|f| f.parse::<f32>().is_err()) {
            continue;
        }
        if fields.len() != 2 {
            return Err(NoiseError::Columns {
                file: file.to_path_buf(),
                line,
                found: fields.len(),
            });
        }
        let mut w = [0.0_f32; 2];
        for ((slot, text), field) in w.iter_mut().zip(&fields).zip(FIELDS) {
            let problem = match text.parse::<f32>() {
                Ok(v) if v.is_finite() => {
                    *slot = v;
                    continue;
                }
                Ok(v) if v.is_nan() => FieldProblem::NotANumber,
                Ok(_) => FieldProblem::Infinite,
                Err(_) => FieldProblem::Unparseable((*text).to_string()),
            };
            return Err(NoiseError::Field {
                file: file.to_path_buf(),
                line,
                field,
                problem,
            });
        }
        samples.push(w);
    }
    Ok(samples)
}

/// One coordinate: any JSON number, rejected unless finite as `f32`.
struct Coord(f32);

impl<'de> Deserialize<'de> for Coord {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = f64::deserialize(d)?;
        // f64 -> f32 saturates to infinity beyond f32::MAX, which must not slip through.
        let x = v as f32;
        if x.is_finite() {
            Ok(Self(x))
        } else if x.is_nan() {
            Err(de::Error::custom(FieldProblem::NotANumber))
        } else {
            Err(de::Error::custom(FieldProblem::Infinite))
        }
    }
}

/// One `[w_x, w_y]` pair; counts extra elements so the error can say how many there were.
struct Sample([f32; 2]);

impl<'de> Deserialize<'de> for Sample {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Sample;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a [w_x, w_y] pair of numbers")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Sample, A::Error> {
                let mut w = [0.0_f32; 2];
                let mut n = 0;
                for slot in &mut w {
                    match seq.next_element::<Coord>()? {
                        Some(Coord(v)) => *slot = v,
                        None => break,
                    }
                    n += 1;
                }
                while seq.next_element::<IgnoredAny>()?.is_some() {
                    n += 1;
                }
                if n != 2 {
                    return Err(de::Error::custom(format!(
                        "expected 2 values (w_x, w_y), found {n}"
                    )));
                }
                Ok(Sample(w))
            }
        }
        d.deserialize_seq(V)
    }
}

/// The wrapped JSON layout `{"samples": [[w_x, w_y], ...]}`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Wrapped {
    samples: Vec<Sample>,
}

/// Parses `[[w_x, w_y], ...]` or `{"samples": [...]}`.
fn parse_json(text: &str, file: &Path) -> Result<Vec<[f32; 2]>, NoiseError> {
    let json_error = |inner: serde_json::Error, sample, field| NoiseError::Json {
        file: file.to_path_buf(),
        line: inner.line(),
        column: inner.column(),
        field,
        sample,
        message: strip_position(&inner.to_string()),
    };
    // An untagged enum would replace precise errors by a generic one, so dispatch on the
    // first character and deserialize the concrete layout with path tracking.
    let mut de = serde_json::Deserializer::from_str(text);
    let result = if text.trim_start().starts_with('{') {
        serde_path_to_error::deserialize::<_, Wrapped>(&mut de).map(|w| w.samples)
    } else {
        serde_path_to_error::deserialize::<_, Vec<Sample>>(&mut de)
    };
    let samples = result.map_err(|e| {
        let (sample, field) = locate(e.path());
        json_error(e.into_inner(), sample, field)
    })?;
    de.end().map_err(|e| json_error(e, None, None))?;
    Ok(samples.into_iter().map(|Sample(w)| w).collect())
}

/// Maps a path such as `samples[3][1]` to (sample 3, `w_y`).
fn locate(path: &serde_path_to_error::Path) -> (Option<usize>, Option<&'static str>) {
    let idx: Vec<usize> = path
        .iter()
        .filter_map(|s| match s {
            serde_path_to_error::Segment::Seq { index } => Some(*index),
            _ => None,
        })
        .collect();
    let sample = idx.first().copied();
    let field = idx.get(1).and_then(|&i| FIELDS.get(i).copied());
    (sample, field)
}

/// `serde_json` appends " at line L column C"; the error reports those separately.
fn strip_position(msg: &str) -> String {
    match msg.rfind(" at line ") {
        Some(pos) => msg[..pos].to_string(),
        None => msg.to_string(),
    }
}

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
