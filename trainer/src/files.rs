//! Reading and writing files so that nothing blocks and nothing is ever half there: one checked
//! reader for every file the CLI reads, temporary names, atomic replacement, and the names of
//! the files that go next to a model.

use std::io::Read;
use std::path::{Path, PathBuf};

/// Opens `path` for reading without waiting on it and refuses anything but a regular file: a
/// FIFO would block the CLI forever, a directory or device would mislead. The open does not
/// block (`O_NONBLOCK`), and the check looks at the opened file (`fstat`), so nothing can swap
/// the path between the check and the read.
pub fn open_regular(path: &Path) -> std::io::Result<std::fs::File> {
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // On a regular file O_NONBLOCK changes nothing, so reads stay ordinary.
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path)?;
    let kind = file.metadata()?.file_type();
    if kind.is_file() {
        Ok(file)
    } else {
        Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("not a regular file ({})", file_kind(kind)),
        ))
    }
}

/// What a non-regular file is, for the message that refuses it.
fn file_kind(kind: std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if kind.is_fifo() {
            return "a FIFO, which would block";
        }
        if kind.is_socket() {
            return "a socket";
        }
        if kind.is_char_device() || kind.is_block_device() {
            return "a device";
        }
    }
    if kind.is_dir() {
        "a directory"
    } else {
        "not a file"
    }
}

/// The whole of the regular file `path` ([`open_regular`]); every file the CLI reads comes
/// through here or [`read_regular_to_string`].
pub fn read_regular(path: &Path) -> std::io::Result<Vec<u8>> {
    let mut file = open_regular(path)?;
    let mut bytes = Vec::new();
    file.read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// The regular file `path` as UTF-8 text ([`open_regular`]).
pub fn read_regular_to_string(path: &Path) -> std::io::Result<String> {
    let mut file = open_regular(path)?;
    let mut text = String::new();
    file.read_to_string(&mut text)?;
    Ok(text)
}

/// The temporary name a file is written under before its rename: the full name plus
/// `.<pid>.<n>.tmp`, so it can never be the file itself or one it sits next to.
pub fn temporary_path(path: &Path) -> PathBuf {
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut name = path.as_os_str().to_owned();
    // Unique per process and write: two workers finishing the same job each rename a whole
    // file of their own into place, never one they both wrote into.
    name.push(format!(".{}.{n}.tmp", std::process::id()));
    PathBuf::from(name)
}

/// Writes a file through a temporary name and a rename, so readers never see half a file;
/// a failed write or rename leaves no temporary behind.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    let mut staged = StagedFiles::default();
    staged.write(path, bytes)?;
    staged.commit()
}

/// What an output path must be if it is already there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputKind {
    /// A file, replaced by a rename (a regular file or a symbolic link may stand there).
    File,
    /// A directory files are written into (created when missing).
    Dir,
}

/// Refuses an output path that something other than an earlier output of its kind stands
/// in: a directory where a file goes, a file where a directory goes, a FIFO or device.
/// Commands call it for every output before any work starts, so a long run cannot fail at
/// its end on a path it could have refused at once.
pub fn check_output(path: &Path, kind: OutputKind) -> Result<(), String> {
    let found = match kind {
        // A rename replaces a link itself, so only what stands at the name matters.
        OutputKind::File => std::fs::symlink_metadata(path),
        OutputKind::Dir => std::fs::metadata(path),
    };
    let meta = match found {
        Ok(meta) => meta,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let kind_found = meta.file_type();
    let fits = match kind {
        OutputKind::File => kind_found.is_file() || kind_found.is_symlink(),
        OutputKind::Dir => kind_found.is_dir(),
    };
    if fits {
        return Ok(());
    }
    let wanted = match kind {
        OutputKind::File => "a file",
        OutputKind::Dir => "a directory",
    };
    let there = if kind_found.is_dir() {
        "a directory"
    } else if kind_found.is_file() {
        "a file"
    } else {
        file_kind(kind_found)
    };
    Err(format!(
        "{}: is {there}, but {wanted} is written there; move it away or choose another output \
         name",
        path.display()
    ))
}

/// Files written together: each first under its temporary name ([`StagedFiles::write`]),
/// then all renamed into place in the order they were written ([`StagedFiles::commit`]), so
/// the one that must replace its old file last (a model after its side files) goes last.
/// Whatever fails, no temporary stays behind, and a failure before the renames leaves every
/// old file as it was.
#[derive(Debug, Default)]
pub struct StagedFiles {
    /// (temporary, final name) of each file written and not yet renamed.
    staged: Vec<(PathBuf, PathBuf)>,
    /// Directories created for the files, removed again (if still empty) on failure.
    created: Vec<PathBuf>,
    committed: bool,
}

impl StagedFiles {
    /// Creates directory `dir` (and its parents) for files to come, unless it is there.
    pub fn create_dir(&mut self, dir: &Path) -> Result<(), String> {
        let mut missing = Vec::new();
        let mut at = Some(dir);
        while let Some(d) = at.filter(|d| !d.as_os_str().is_empty() && !d.exists()) {
            missing.push(d.to_path_buf());
            at = d.parent();
        }
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        // Innermost first, the order they can be removed in.
        self.created.extend(missing);
        Ok(())
    }

    /// Writes `bytes` under the temporary name of `path`.
    pub fn write(&mut self, path: &Path, bytes: &[u8]) -> Result<(), String> {
        let tmp = temporary_path(path);
        if let Err(e) = std::fs::write(&tmp, bytes) {
            let _ = std::fs::remove_file(&tmp);
            return Err(format!("{}: {e}", tmp.display()));
        }
        self.staged.push((tmp, path.to_path_buf()));
        Ok(())
    }

    /// Renames every file into place in the order written; stops at the first failure,
    /// leaving that file's old version and those of every later one.
    pub fn commit(mut self) -> Result<(), String> {
        while !self.staged.is_empty() {
            // The files not yet renamed stay listed, so dropping `self` removes theirs.
            let (tmp, path) = self.staged.remove(0);
            if let Err(e) = std::fs::rename(&tmp, &path) {
                let _ = std::fs::remove_file(&tmp);
                return Err(format!("{}: {e}", path.display()));
            }
        }
        self.committed = true;
        Ok(())
    }
}

impl Drop for StagedFiles {
    fn drop(&mut self) {
        for (tmp, _) in &self.staged {
            let _ = std::fs::remove_file(tmp);
        }
        if !self.committed {
            for dir in &self.created {
                // Only an empty directory goes: anything put there since is kept.
                let _ = std::fs::remove_dir(dir);
            }
        }
    }
}

/// Extensions of the files written next to the model (`m.json`, `m.ckpt`, `m.curves/`).
pub const SIDE_EXTENSIONS: [&str; 3] = ["json", "ckpt", "curves"];

/// The side file `ext` of model `out`: its name with the extension replaced.
pub fn side_file(out: &Path, ext: &str) -> PathBuf {
    out.with_extension(ext)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("wdrq-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_failed_commit_keeps_the_later_old_files_and_leaves_no_temporary() {
        let dir = scratch("staged");
        std::fs::write(dir.join("model"), b"old model").unwrap();
        std::fs::create_dir(dir.join("side")).unwrap();
        let mut staged = StagedFiles::default();
        staged.write(&dir.join("first"), b"first").unwrap();
        staged.write(&dir.join("side"), b"side").unwrap();
        staged.write(&dir.join("model"), b"new model").unwrap();
        let err = staged.commit().unwrap_err();
        assert!(err.contains("side"), "{err}");
        assert_eq!(std::fs::read(dir.join("model")).unwrap(), b"old model");
        assert_eq!(names(&dir), ["first", "model", "side"]);
        // Dropped before its commit: nothing of it stays, a directory it made included.
        let mut staged = StagedFiles::default();
        staged.create_dir(&dir.join("new/deeper")).unwrap();
        staged.write(&dir.join("new/deeper/x"), b"x").unwrap();
        drop(staged);
        assert_eq!(names(&dir), ["first", "model", "side"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn write_atomic_onto_a_directory_leaves_no_temporary() {
        let dir = scratch("atomic");
        std::fs::create_dir(dir.join("m.json")).unwrap();
        let err = write_atomic(&dir.join("m.json"), b"{}").unwrap_err();
        assert!(err.contains("m.json"), "{err}");
        assert_eq!(names(&dir), ["m.json"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn only_regular_files_are_read_and_outputs_must_fit_their_kind() {
        let dir = scratch("regular");
        let err = read_regular(&dir).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("a directory"), "{err}");
        std::fs::write(dir.join("f"), b"bytes").unwrap();
        assert_eq!(read_regular(&dir.join("f")).unwrap(), b"bytes");
        let err = check_output(&dir, OutputKind::File).unwrap_err();
        assert!(err.contains("is a directory, but a file"), "{err}");
        let err = check_output(&dir.join("f"), OutputKind::Dir).unwrap_err();
        assert!(err.contains("is a file, but a directory"), "{err}");
        check_output(&dir.join("f"), OutputKind::File).unwrap();
        check_output(&dir.join("absent"), OutputKind::Dir).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
