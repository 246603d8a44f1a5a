//! Atomic checkpoints: write to a temporary file, flush to disk, then rename over the old one.

use std::io::Write;
use std::path::Path;

use super::{TrainError, TrainerState};

/// First bytes of a checkpoint file.
pub const CHECKPOINT_MAGIC: &[u8; 8] = b"WDRQCKP1";

/// Writes `state` to `path` so that a kill at any moment leaves the old or the new file whole.
pub fn save(path: &Path, state: &TrainerState) -> Result<(), TrainError> {
    let body = postcard::to_stdvec(state)
        .map_err(|e| TrainError::Checkpoint(format!("encoding failed: {e}")))?;
    let tmp = path.with_extension("ckpt.tmp");
    let io = |e: std::io::Error| TrainError::Checkpoint(format!("{}: {e}", tmp.display()));
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(CHECKPOINT_MAGIC).map_err(io)?;
    f.write_all(&body).map_err(io)?;
    f.sync_all().map_err(io)?;
    drop(f);
    std::fs::rename(&tmp, path)
        .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))?;
    Ok(())
}

/// Reads a checkpoint written by [`save`].
pub fn load(path: &Path) -> Result<TrainerState, TrainError> {
    let bytes = std::fs::read(path)
        .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))?;
    let body = bytes
        .strip_prefix(CHECKPOINT_MAGIC.as_slice())
        .ok_or_else(|| {
            TrainError::Checkpoint(format!("{}: not a wdrq checkpoint", path.display()))
        })?;
    postcard::from_bytes(body).map_err(|e| {
        TrainError::Checkpoint(format!("{}: damaged checkpoint ({e})", path.display()))
    })
}
