//! The results page's provenance without machine paths: the absolute paths of a recorded
//! command line become relative to the repository the page is written into.
//!
//! A path inside the repository becomes relative to its root (`docs/x`), one beside it, under
//! the repository's parent, becomes `../name` (`../shared/authors-weights`), and any other
//! only its last component (`study-medium`), which the page says.

use std::path::{Component, Path, PathBuf};

use crate::reproduce::study::shell_words;

/// What the page's paths are relative to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PathBase {
    /// The directory (absolute).
    pub dir: PathBuf,
    /// How the page names it: "the repository" or "the page's directory".
    pub what: &'static str,
}

impl PathBase {
    /// The repository holding the page `page` (the nearest ancestor with a `.git`), or the
    /// page's own directory when it is in none.
    pub fn for_page(page: &Path) -> Self {
        let parent = page.parent().filter(|d| !d.as_os_str().is_empty());
        let dir = parent.unwrap_or(Path::new("."));
        let dir = absolute(dir);
        match dir.ancestors().find(|d| d.join(".git").exists()) {
            Some(repo) => Self {
                dir: repo.to_path_buf(),
                what: "the repository",
            },
            None => Self {
                dir,
                what: "the page's directory",
            },
        }
    }
}

/// `path` canonical if it exists, else made absolute against the current directory.
fn absolute(path: &Path) -> PathBuf {
    path.canonicalize().unwrap_or_else(|_| {
        std::env::current_dir()
            .map(|cwd| cwd.join(path))
            .unwrap_or_else(|_| path.to_path_buf())
    })
}

/// How one path of a command is shown.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShownPath {
    /// Relative to the base (or already relative): shown as it is.
    Relative(String),
    /// Outside the base and its parent: only its last component is shown.
    NameOnly(String),
}

/// `path` as the page shows it, against `base` (an absolute directory).
pub fn shown_path(path: &str, base: &Path) -> ShownPath {
    let p = Path::new(path);
    if !p.is_absolute() {
        return ShownPath::Relative(path.to_owned());
    }
    // The real path where it still exists (a symlinked /tmp), the path as given otherwise.
    let p = p.canonicalize().unwrap_or_else(|_| lexical(p));
    let joined = |rel: &Path, prefix: &str| {
        let rel = rel.to_string_lossy();
        match (prefix, rel.is_empty()) {
            ("", true) => ".".to_owned(),
            ("", false) => rel.into_owned(),
            (_, true) => "..".to_owned(),
            (_, false) => format!("{prefix}{rel}"),
        }
    };
    if let Ok(rel) = p.strip_prefix(base) {
        return ShownPath::Relative(joined(rel, ""));
    }
    if let Some(rel) = base.parent().and_then(|up| p.strip_prefix(up).ok()) {
        return ShownPath::Relative(joined(rel, "../"));
    }
    match p.file_name() {
        Some(name) => ShownPath::NameOnly(name.to_string_lossy().into_owned()),
        None => ShownPath::NameOnly(path.to_owned()),
    }
}

/// `p` with `.` and `..` components resolved without touching the file system.
fn lexical(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

/// `command` (a line [`shell_words`] wrote) with every absolute path, bare or as `--flag=PATH`,
/// shown against `base`; also the names of the paths that were outside it.
pub fn portable_command(command: &str, base: &Path) -> (String, Vec<String>) {
    let mut outside = Vec::new();
    let mut show = |path: &str| match shown_path(path, base) {
        ShownPath::Relative(s) => s,
        ShownPath::NameOnly(s) => {
            if !outside.contains(&s) {
                outside.push(s.clone());
            }
            s
        }
    };
    let words: Vec<String> = split_words(command)
        .into_iter()
        .map(|w| match w.split_once('=') {
            Some((flag, value)) if flag.starts_with("--") && value.starts_with('/') => {
                format!("{flag}={}", show(value))
            }
            _ if w.starts_with('/') => show(&w),
            _ => w,
        })
        .collect();
    (shell_words(&words), outside)
}

/// The words of a shell command line: blanks separate, single quotes and backslashes quote
/// (what [`shell_words`] writes).
pub fn split_words(line: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut word: Option<String> = None;
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        match c {
            '\'' => {
                let w = word.get_or_insert_with(String::new);
                for q in chars.by_ref() {
                    if q == '\'' {
                        break;
                    }
                    w.push(q);
                }
            }
            '\\' => {
                let w = word.get_or_insert_with(String::new);
                if let Some(next) = chars.next() {
                    w.push(next);
                }
            }
            c if c.is_whitespace() => words.extend(word.take()),
            c => word.get_or_insert_with(String::new).push(c),
        }
    }
    words.extend(word);
    words
}

/// The page's command line: `command` with its paths shown against `base`, and a note on
/// what they are relative to.
pub fn command_line(command: &str, base: &PathBase) -> String {
    let (shown, outside) = portable_command(command, &base.dir);
    let mut line = format!("`{shown}` (paths relative to {}", base.what);
    if !outside.is_empty() {
        let names: Vec<String> = outside.iter().map(|n| format!("`{n}`")).collect();
        let given = if names.len() == 1 {
            "its name is"
        } else {
            "their names are"
        };
        line.push_str(&format!(
            "; {} lay outside it: only {given} given",
            names.join(", ")
        ));
    }
    line.push(')');
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "/nonexistent-wdrq/work/repo";

    #[test]
    fn paths_inside_beside_and_outside_the_repository() {
        let base = Path::new(BASE);
        let shown = |p: &str| shown_path(p, base);
        assert_eq!(shown("rel/x"), ShownPath::Relative("rel/x".into()));
        assert_eq!(
            shown("/nonexistent-wdrq/work/repo/docs/r.json"),
            ShownPath::Relative("docs/r.json".into())
        );
        assert_eq!(shown(BASE), ShownPath::Relative(".".into()));
        assert_eq!(
            shown("/nonexistent-wdrq/work/shared/authors-weights"),
            ShownPath::Relative("../shared/authors-weights".into())
        );
        assert_eq!(
            shown("/nonexistent-wdrq/work"),
            ShownPath::Relative("..".into())
        );
        assert_eq!(
            shown("/nonexistent-wdrq/work/repo/../shared/w"),
            ShownPath::Relative("../shared/w".into())
        );
        assert_eq!(
            shown("/nonexistent-tmp/study-medium"),
            ShownPath::NameOnly("study-medium".into())
        );
    }

    #[test]
    fn a_command_keeps_its_words_and_loses_its_machine_paths() {
        let base = PathBase {
            dir: BASE.into(),
            what: "the repository",
        };
        let command = "wdrq reproduce --preset medium --out /nonexistent-tmp/study-medium \
                       --authors-weights /nonexistent-wdrq/work/shared/authors-weights";
        assert_eq!(
            command_line(command, &base),
            "`wdrq reproduce --preset medium --out study-medium --authors-weights \
             ../shared/authors-weights` (paths relative to the repository; `study-medium` \
             lay outside it: only its name is given)"
        );
        let quoted = "wdrq reproduce --out='/nonexistent-wdrq/work/repo/a b' --noise-file \
                      '/nonexistent-wdrq/work/repo/it'\\''s.csv'";
        assert_eq!(
            portable_command(quoted, &base.dir),
            (
                "wdrq reproduce '--out=a b' --noise-file 'it'\\''s.csv'".to_owned(),
                vec![]
            )
        );
        assert_eq!(
            command_line(
                "wdrq reproduce --out /nonexistent-a/x --noise-file /nonexistent-b/y",
                &base
            ),
            "`wdrq reproduce --out x --noise-file y` (paths relative to the repository; `x`, `y` \
             lay outside it: only their names are given)"
        );
        assert_eq!(
            command_line("wdrq reproduce --preset tiny --out study", &base),
            "`wdrq reproduce --preset tiny --out study` (paths relative to the repository)"
        );
    }

    #[test]
    fn shell_words_split_back() {
        let words: Vec<String> = ["wdrq", "a b", "it's", "x=y"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(split_words(&shell_words(&words)), words);
        assert_eq!(split_words("  a  b\tc "), ["a", "b", "c"]);
    }
}
