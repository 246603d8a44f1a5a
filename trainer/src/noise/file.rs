//! Noise sample files: CSV (`w_x,w_y` per line) or JSON, with errors naming file, line and
//! field.

use serde::de::{self, IgnoredAny, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer};
use std::fmt;
use std::path::Path;

use super::{FieldProblem, NoiseError};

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
        let text = crate::files::read_regular_to_string(path).map_err(|source| NoiseError::Io {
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
        let fields: Vec<&str> = content.split(',').map(unquote).collect();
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

/// A CSV field without surrounding whitespace and, if it has them, its double quotes
/// (spreadsheets quote numbers, and a quoted first row must not pass for a header).
fn unquote(field: &str) -> &str {
    let f = field.trim();
    f.strip_prefix('"')
        .and_then(|f| f.strip_suffix('"'))
        .map_or(f, str::trim)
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
