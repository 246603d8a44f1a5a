//! Fixed scenes from TOML or JSON files.
//!
//! Schema (TOML shown; JSON uses the same keys, see `fixtures/scenes/stitched.json`):
//!
//! ```toml
//! # Map box [lo, hi] (required).
//! [bounds]
//! lo = [-10.0, -10.0]
//! hi = [10.0, 10.0]
//!
//! # Goal disk (required); its centre must lie inside the map.
//! [goal]
//! center = [6.0, 5.0]
//! radius = 2.0
//!
//! # Obstacles in the order their centres enter the MDP state (at most 8).
//! [[obstacles]]
//! circle = { center = [-3.5, 0.0], radius = 2.0 }
//!
//! # A stitched obstacle: the union of 1..=4 rounded squares ||p - center||_q <= half_extent.
//! [[obstacles]]
//! stitched = [
//!   { center = [2.5, 0.0], half_extent = 1.0, q = 8 },
//!   { center = [4.5, 0.0], half_extent = 1.0, q = 8 },
//! ]
//!
//! # Optional: Assumption 1's L_min (default 0), dynamics x' = A x + B u + w as 2x2
//! # row-major arrays (default identity).
//! min_separation = 0.5
//! a = [[1.0, 0.0], [0.0, 1.0]]
//! b = [[1.0, 0.0], [0.0, 1.0]]
//! ```
//!
//! Unknown keys are rejected. Per-value problems (non-finite numbers, non-positive radii,
//! odd `q`, `lo >= hi`, too many pieces) are caught while parsing, so the error carries the
//! parser's line and the key path; cross-field checks (goal outside the map, Assumption 1)
//! are policy-core's [`SceneSpec::validate`] and name the field path, with the line for
//! TOML (from its spans) but not for JSON (`serde_json` keeps no spans).

use nalgebra::Matrix2;
use policy_core::dynamics::{Dynamics, DynamicsError};
use policy_core::scene::{
    Bounds, Disk, Obstacle, Point, QRect, Scene, SceneError, ScenePart, SceneSpec, MAX_OBSTACLES,
    MAX_PIECES,
};
use serde::{de, Deserialize, Deserializer, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

mod parse;

pub use parse::{parse, Format};

/// Errors from loading a scene file.
#[derive(Debug)]
#[non_exhaustive]
pub enum SceneFileError {
    /// The file could not be read.
    Io {
        /// The file.
        file: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Syntax, type or per-value error found while parsing.
    Parse {
        /// The file.
        file: PathBuf,
        /// 1-based line, when the parser reports one.
        line: Option<usize>,
        /// 1-based column, when the parser reports one.
        column: Option<usize>,
        /// Key path such as `obstacles[1].circle.radius` (empty for the document root).
        field: String,
        /// The parser's message.
        message: String,
    },
    /// The parsed scene fails policy-core's scene validation.
    Scene {
        /// The file.
        file: PathBuf,
        /// 1-based line of the offending entry (TOML only).
        line: Option<usize>,
        /// Key path of the offending entry.
        field: String,
        /// The validation error.
        source: SceneError,
    },
    /// The dynamics matrices fail policy-core's validation.
    Dynamics {
        /// The file.
        file: PathBuf,
        /// The validation error.
        source: DynamicsError,
    },
    /// The caller needs a fixed obstacle count and the file has another.
    ObstacleCount {
        /// The file.
        file: PathBuf,
        /// Count the caller needs.
        expected: usize,
        /// Count in the file.
        found: usize,
    },
}

impl fmt::Display for SceneFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let at = |f: &mut fmt::Formatter<'_>, file: &Path, line: &Option<usize>| {
            write!(f, "{}", file.display())?;
            match line {
                Some(l) => write!(f, ": line {l}"),
                None => Ok(()),
            }
        };
        match self {
            Self::Io { file, source } => write!(f, "{}: {source}", file.display()),
            Self::Parse {
                file,
                line,
                column,
                field,
                message,
            } => {
                at(f, file, line)?;
                if let Some(c) = column {
                    write!(f, ", column {c}")?;
                }
                if !field.is_empty() {
                    write!(f, ", field `{field}`")?;
                }
                write!(f, ": {message}")
            }
            Self::Scene {
                file,
                line,
                field,
                source,
            } => {
                at(f, file, line)?;
                write!(f, ", field `{field}`: {source}")
            }
            Self::Dynamics { file, source } => write!(f, "{}: {source}", file.display()),
            Self::ObstacleCount {
                file,
                expected,
                found,
            } => write!(
                f,
                "{}: the network needs exactly {expected} obstacles, the file has {found}",
                file.display()
            ),
        }
    }
}

impl std::error::Error for SceneFileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            Self::Scene { source, .. } => Some(source),
            Self::Dynamics { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// A number that is finite as `f32` and passes `ok`; `rule` completes the message.
fn number<'de, D: Deserializer<'de>>(
    d: D,
    ok: fn(f32) -> bool,
    rule: &str,
) -> Result<f32, D::Error> {
    let v = f64::deserialize(d)?;
    // f64 -> f32 saturates to infinity beyond f32::MAX, so finiteness is checked after it.
    let x = v as f32;
    if x.is_finite() && ok(x) {
        Ok(x)
    } else {
        Err(de::Error::custom(format!("{v} must be a finite f32{rule}")))
    }
}

fn finite<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
    number(d, |_| true, "")
}

fn positive<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
    number(d, |x| x > 0.0, " > 0")
}

fn non_negative<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
    number(d, |x| x >= 0.0, " >= 0")
}

/// A finite number that deserializes through [`finite`], for use inside arrays.
struct Finite(f32);

impl<'de> Deserialize<'de> for Finite {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        finite(d).map(Self)
    }
}

fn point<'de, D: Deserializer<'de>>(d: D) -> Result<[f32; 2], D::Error> {
    let [Finite(x), Finite(y)] = <[Finite; 2]>::deserialize(d)?;
    Ok([x, y])
}

fn matrix<'de, D: Deserializer<'de>>(d: D) -> Result<[[f32; 2]; 2], D::Error> {
    let [[Finite(a), Finite(b)], [Finite(c), Finite(e)]] = <[[Finite; 2]; 2]>::deserialize(d)?;
    Ok([[a, b], [c, e]])
}

fn exponent<'de, D: Deserializer<'de>>(d: D) -> Result<u8, D::Error> {
    let q = u8::deserialize(d)?;
    if q >= 2 && q % 2 == 0 {
        Ok(q)
    } else {
        Err(de::Error::custom(format!(
            "q = {q} must be an even integer >= 2"
        )))
    }
}

/// A list whose length must lie in `min..=max`.
fn sized<'de, D, T>(d: D, min: usize, max: usize, what: &str) -> Result<Vec<T>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    let v = Vec::<T>::deserialize(d)?;
    if (min..=max).contains(&v.len()) {
        Ok(v)
    } else {
        let n = v.len();
        Err(de::Error::custom(format!(
            "need {min}..={max} {what}, found {n}"
        )))
    }
}

fn pieces<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<PieceDef>, D::Error> {
    sized(d, 1, MAX_PIECES, "pieces in a stitched obstacle")
}

fn obstacles<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<ObstacleDef>, D::Error> {
    sized(d, 0, MAX_OBSTACLES, "obstacles")
}

fn identity() -> [[f32; 2]; 2] {
    [[1.0, 0.0], [0.0, 1.0]]
}

/// `[bounds]`: the map box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, try_from = "RawBounds")]
pub struct BoundsDef {
    /// Lower corner `[x, y]`.
    pub lo: [f32; 2],
    /// Upper corner `[x, y]`.
    pub hi: [f32; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBounds {
    #[serde(deserialize_with = "point")]
    lo: [f32; 2],
    #[serde(deserialize_with = "point")]
    hi: [f32; 2],
}

impl TryFrom<RawBounds> for BoundsDef {
    type Error = String;

    fn try_from(r: RawBounds) -> Result<Self, String> {
        if r.lo[0] < r.hi[0] && r.lo[1] < r.hi[1] {
            Ok(Self { lo: r.lo, hi: r.hi })
        } else {
            Err(format!(
                "need lo < hi on both axes, got lo = {:?}, hi = {:?}",
                r.lo, r.hi
            ))
        }
    }
}

/// A disk: the goal or a circular obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiskDef {
    /// Centre `[x, y]`.
    #[serde(deserialize_with = "point")]
    pub center: [f32; 2],
    /// Radius (> 0).
    #[serde(deserialize_with = "positive")]
    pub radius: f32,
}

/// One rounded-square piece of a stitched obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PieceDef {
    /// Centre `[x, y]`.
    #[serde(deserialize_with = "point")]
    pub center: [f32; 2],
    /// Half side length (> 0).
    #[serde(deserialize_with = "positive")]
    pub half_extent: f32,
    /// Even exponent >= 2.
    #[serde(deserialize_with = "exponent")]
    pub q: u8,
}

/// One obstacle entry: `{ circle = {...} }` or `{ stitched = [...] }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObstacleDef {
    /// A circular obstacle.
    Circle(DiskDef),
    /// The union of 1..=4 rounded squares.
    Stitched(#[serde(deserialize_with = "pieces")] Vec<PieceDef>),
}

/// The whole file; see the module docs for the layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Map box.
    pub bounds: BoundsDef,
    /// Goal disk.
    pub goal: DiskDef,
    /// Obstacles in state order.
    #[serde(deserialize_with = "obstacles")]
    pub obstacles: Vec<ObstacleDef>,
    /// Assumption 1's minimum goal/obstacle separation.
    #[serde(default, deserialize_with = "non_negative")]
    pub min_separation: f32,
    /// Dynamics matrix `A`, row-major.
    #[serde(default = "identity", deserialize_with = "matrix")]
    pub a: [[f32; 2]; 2],
    /// Input matrix `B`, row-major.
    #[serde(default = "identity", deserialize_with = "matrix")]
    pub b: [[f32; 2]; 2],
}

fn pt(p: [f32; 2]) -> Point {
    Point::new(p[0], p[1])
}

fn arr(p: &Point) -> [f32; 2] {
    [p.x, p.y]
}

fn mat(m: &[[f32; 2]; 2]) -> Matrix2<f32> {
    Matrix2::new(m[0][0], m[0][1], m[1][0], m[1][1])
}

fn rows(m: &Matrix2<f32>) -> [[f32; 2]; 2] {
    [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]
}

impl SceneFile {
    /// Builds the file form of a scene, its dynamics and `min_separation`.
    pub fn from_spec(spec: &SceneSpec, dynamics: &Dynamics, min_separation: f32) -> Self {
        let disk = |d: &Disk| DiskDef {
            center: arr(&d.center),
            radius: d.radius,
        };
        let obstacles = spec
            .obstacles
            .iter()
            .map(|o| match o {
                Obstacle::Circle(d) => ObstacleDef::Circle(disk(d)),
                Obstacle::Stitched(ps) => ObstacleDef::Stitched(
                    ps.iter()
                        .map(|r| PieceDef {
                            center: arr(&r.center),
                            half_extent: r.half_extent,
                            q: r.q,
                        })
                        .collect(),
                ),
            })
            .collect();
        Self {
            bounds: BoundsDef {
                lo: arr(&spec.bounds.lo),
                hi: arr(&spec.bounds.hi),
            },
            goal: disk(&spec.goal),
            obstacles,
            min_separation,
            a: rows(&dynamics.a),
            b: rows(&dynamics.b),
        }
    }

    /// The policy-core scene spec (capacities were checked while parsing).
    fn to_spec(&self) -> Option<SceneSpec> {
        let disk = |d: &DiskDef| Disk {
            center: pt(d.center),
            radius: d.radius,
        };
        let mut obstacles = heapless::Vec::new();
        for o in &self.obstacles {
            let obstacle = match o {
                ObstacleDef::Circle(d) => Obstacle::Circle(disk(d)),
                ObstacleDef::Stitched(ps) => {
                    let mut pieces = heapless::Vec::new();
                    for p in ps {
                        let piece = QRect {
                            center: pt(p.center),
                            half_extent: p.half_extent,
                            q: p.q,
                        };
                        pieces.push(piece).ok()?;
                    }
                    Obstacle::Stitched(pieces)
                }
            };
            obstacles.push(obstacle).ok()?;
        }
        Some(SceneSpec {
            bounds: Bounds {
                lo: pt(self.bounds.lo),
                hi: pt(self.bounds.hi),
            },
            goal: disk(&self.goal),
            obstacles,
        })
    }

    /// The dynamics `A`, `B`.
    pub fn dynamics(&self) -> Dynamics {
        Dynamics {
            a: mat(&self.a),
            b: mat(&self.b),
        }
    }
}

/// Reads, parses and validates a scene file (format by extension, else sniffed).
pub fn load_file(path: impl AsRef<Path>) -> Result<SceneFile, SceneFileError> {
    let path = path.as_ref();
    let text = crate::files::read_regular_to_string(path).map_err(|source| SceneFileError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    parse(&text, Format::detect(path, &text), path)
}

/// Loads a validated scene spec and its dynamics.
pub fn load(path: impl AsRef<Path>) -> Result<(SceneSpec, Dynamics), SceneFileError> {
    let path = path.as_ref();
    let f = load_file(path)?;
    let spec = f.to_spec().ok_or_else(|| SceneFileError::ObstacleCount {
        file: path.to_path_buf(),
        expected: MAX_OBSTACLES,
        found: f.obstacles.len(),
    })?;
    Ok((spec, f.dynamics()))
}

/// Loads a scene with exactly two obstacles, the network's input size.
pub fn load_scene2(path: impl AsRef<Path>) -> Result<(Scene<2>, Dynamics), SceneFileError> {
    let path = path.as_ref();
    let (spec, dynamics) = load(path)?;
    let scene = Scene::<2>::try_from(&spec).map_err(|_| SceneFileError::ObstacleCount {
        file: path.to_path_buf(),
        expected: 2,
        found: spec.obstacles.len(),
    })?;
    Ok((scene, dynamics))
}
