//! Parsing scene files and pointing at the offending line and field when they are wrong.

use super::*;

/// File format of a scene file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Format {
    /// TOML.
    Toml,
    /// JSON.
    Json,
}

impl Format {
    /// By extension (`.toml` / `.json`), else by content (a leading `{` means JSON).
    pub fn detect(path: &Path, text: &str) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("json") => Self::Json,
            Some(e) if e.eq_ignore_ascii_case("toml") => Self::Toml,
            _ if text.trim_start().starts_with('{') => Self::Json,
            _ => Self::Toml,
        }
    }
}

/// 1-based (line, column) of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let col = before.len() - before.rfind('\n').map_or(0, |p| p + 1) + 1;
    (line, col)
}

fn path_string(path: &serde_path_to_error::Path) -> String {
    let s = path.to_string();
    if s == "." {
        String::new()
    } else {
        s
    }
}

/// Parses and validates scene-file text; `file` is only used in error messages.
pub fn parse(text: &str, format: Format, file: &Path) -> Result<SceneFile, SceneFileError> {
    let parse_err = |line, column, field, message| SceneFileError::Parse {
        file: file.to_path_buf(),
        line,
        column,
        field,
        message,
    };
    let parsed: SceneFile = match format {
        Format::Toml => {
            let toml_err = |e: &toml::de::Error, field: String| {
                let (line, col) = e.span().map(|s| line_col(text, s.start)).unzip();
                parse_err(line, col, field, e.message().trim().to_string())
            };
            let de = toml::Deserializer::parse(text).map_err(|e| toml_err(&e, String::new()))?;
            serde_path_to_error::deserialize(de).map_err(|e| {
                let field = path_string(e.path());
                toml_err(e.inner(), field)
            })?
        }
        Format::Json => {
            let mut de = serde_json::Deserializer::from_str(text);
            let json_err = |e: &serde_json::Error, field: String| {
                let msg = e.to_string();
                let msg = msg.rfind(" at line ").map_or(msg.as_str(), |p| &msg[..p]);
                let known = e.line() > 0;
                parse_err(
                    known.then_some(e.line()),
                    known.then_some(e.column()),
                    field,
                    msg.to_string(),
                )
            };
            let v = serde_path_to_error::deserialize(&mut de).map_err(|e| {
                let field = path_string(e.path());
                json_err(e.inner(), field)
            })?;
            de.end().map_err(|e| json_err(&e, String::new()))?;
            v
        }
    };
    validate(&parsed, text, format, file)?;
    Ok(parsed)
}

/// Runs policy-core's scene and dynamics validation on a parsed file.
fn validate(f: &SceneFile, text: &str, format: Format, file: &Path) -> Result<(), SceneFileError> {
    let Some(spec) = f.to_spec() else {
        // Unreachable after parsing (capacities are checked there); report rather than panic.
        return Err(SceneFileError::Parse {
            file: file.to_path_buf(),
            line: None,
            column: None,
            field: "obstacles".into(),
            message: "too many obstacles or pieces".into(),
        });
    };
    spec.validate(f.min_separation).map_err(|source| {
        let segs = error_path(&source, f);
        let line = match format {
            Format::Toml => toml_line(text, &segs),
            Format::Json => None,
        };
        SceneFileError::Scene {
            file: file.to_path_buf(),
            line,
            field: join(&segs),
            source,
        }
    })?;
    f.dynamics()
        .validate()
        .map_err(|source| SceneFileError::Dynamics {
            file: file.to_path_buf(),
            source,
        })
}

/// A key-path segment.
enum Seg {
    Key(&'static str),
    Index(usize),
}

fn join(segs: &[Seg]) -> String {
    let mut s = String::new();
    for seg in segs {
        match seg {
            Seg::Key(k) if s.is_empty() => s.push_str(k),
            Seg::Key(k) => {
                s.push('.');
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// The key path a validation error refers to.
fn error_path(e: &SceneError, f: &SceneFile) -> Vec<Seg> {
    let obstacle = |i: usize| {
        let kind = match f.obstacles.get(i) {
            Some(ObstacleDef::Stitched(_)) => "stitched",
            _ => "circle",
        };
        vec![Seg::Key("obstacles"), Seg::Index(i), Seg::Key(kind)]
    };
    let part_path = |part: &ScenePart| match *part {
        ScenePart::Bounds => vec![Seg::Key("bounds")],
        ScenePart::Goal => vec![Seg::Key("goal")],
        ScenePart::Obstacle(i) => obstacle(i),
        ScenePart::Piece { obstacle: i, piece } => {
            let mut p = obstacle(i);
            p.push(Seg::Index(piece));
            p
        }
        _ => Vec::new(),
    };
    match e {
        SceneError::NonFinite { part, field } => {
            let mut p = part_path(part);
            p.push(Seg::Key(field));
            p
        }
        SceneError::InvalidRadius { part, .. } | SceneError::InvalidExponent { part, .. } => {
            part_path(part)
        }
        SceneError::EmptyObstacle { obstacle: i } => obstacle(*i),
        SceneError::InvalidBounds | SceneError::MapTooLarge { .. } => vec![Seg::Key("bounds")],
        SceneError::GoalOutOfBounds => vec![Seg::Key("goal"), Seg::Key("center")],
        SceneError::InvalidMinSeparation { .. } => vec![Seg::Key("min_separation")],
        SceneError::SeparationViolated { obstacle: i, .. } => obstacle(*i),
        _ => vec![Seg::Key("obstacles")],
    }
}

/// Line of the deepest TOML node on `segs` that exists.
fn toml_line(text: &str, segs: &[Seg]) -> Option<usize> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let Some(Seg::Key(first)) = segs.first() else {
        return None;
    };
    let mut node = root.get_ref().get(*first)?;
    for seg in &segs[1..] {
        let next = match seg {
            Seg::Key(k) => node.get_ref().get(*k),
            Seg::Index(i) => node.get_ref().get(*i),
        };
        match next {
            Some(n) => node = n,
            None => break,
        }
    }
    Some(line_col(text, node.span().start).0)
}
