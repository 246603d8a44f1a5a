//! Writing files so that nothing is ever half there: temporary names, atomic replacement, and
//! the names of the files that go next to a model.

use std::path::{Path, PathBuf};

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

/// Writes a file through a temporary name and a rename, so readers never see half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    let tmp = temporary_path(path);
    std::fs::write(&tmp, bytes).map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}

/// Extensions of the files written next to the model (`m.json`, `m.ckpt`, `m.curves/`).
pub const SIDE_EXTENSIONS: [&str; 3] = ["json", "ckpt", "curves"];

/// The side file `ext` of model `out`: its name with the extension replaced.
pub fn side_file(out: &Path, ext: &str) -> PathBuf {
    out.with_extension(ext)
}
