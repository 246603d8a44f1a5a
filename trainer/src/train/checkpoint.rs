//! Atomic, checksummed checkpoints: write to a temporary file, flush to disk, then rename
//! over the old one.
//!
//! A file is `magic (8 bytes) | CRC-32 of the body (4 bytes, little-endian) | postcard body`.
//! The checksum turns a damaged file into an error instead of a run that resumes from
//! silently wrong numbers.

use std::io::Write;
use std::path::Path;

use policy_core::model::crc32;
use serde::de::DeserializeOwned;
use serde::Serialize;

use super::{TrainError, TrainerState};
use crate::files::temporary_path;

/// First bytes of a checkpoint of the paper recipe ([`TrainerState`]).
pub const CHECKPOINT_MAGIC: &[u8; 8] = b"WDRQCKP3";
/// First bytes of a checkpoint of the fitted recipe ([`crate::fitted::FittedState`]).
pub const FITTED_MAGIC: &[u8; 8] = b"WDRQFIT2";

/// Writes `state` to `path` so that a kill at any moment leaves the old or the new file whole.
pub fn save(path: &Path, state: &TrainerState) -> Result<(), TrainError> {
    save_with(path, CHECKPOINT_MAGIC, state)
}

/// Reads a checkpoint written by [`save`].
pub fn load(path: &Path) -> Result<TrainerState, TrainError> {
    load_with(path, CHECKPOINT_MAGIC)
}

/// [`save`] for any state under its own magic.
pub fn save_with<T: Serialize>(path: &Path, magic: &[u8; 8], state: &T) -> Result<(), TrainError> {
    let bytes = encode_with(magic, state)?;
    let tmp = temporary_path(path);
    let written = write_synced(&tmp, &bytes)
        .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", tmp.display())))
        .and_then(|()| {
            std::fs::rename(&tmp, path)
                .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))
        });
    if written.is_err() {
        // No temporary outlives a failed save.
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Writes `bytes` to a new file `path` and flushes it to disk.
fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut f = std::fs::File::create(path)?;
    f.write_all(bytes)?;
    f.sync_all()
}

/// [`load`] for any state under its own magic; checks the magic and the checksum.
pub fn load_with<T: DeserializeOwned>(path: &Path, magic: &[u8; 8]) -> Result<T, TrainError> {
    let bytes = crate::files::read_regular(path)
        .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))?;
    decode_with(&bytes, magic)
        .map_err(|m| TrainError::Checkpoint(format!("{}: {m}", path.display())))
}

/// Whether `path` holds a whole checkpoint of either recipe (its magic and a matching
/// checksum): only such a file is ours to replace or delete.
pub fn is_checkpoint(path: &Path) -> bool {
    crate::files::read_regular(path).is_ok_and(|bytes| {
        [CHECKPOINT_MAGIC, FITTED_MAGIC]
            .iter()
            .any(|magic| checked_body(&bytes, magic).is_ok())
    })
}

/// The state in checkpoint bytes (magic, checksum, body); the error says what is wrong.
pub fn decode_with<T: DeserializeOwned>(bytes: &[u8], magic: &[u8; 8]) -> Result<T, String> {
    let body = checked_body(bytes, magic)?;
    postcard::from_bytes(body).map_err(|e| format!("damaged checkpoint ({e})"))
}

/// The body of checkpoint bytes once their magic and checksum are checked.
fn checked_body<'a>(bytes: &'a [u8], magic: &[u8; 8]) -> Result<&'a [u8], String> {
    let rest = bytes.strip_prefix(magic.as_slice()).ok_or_else(|| {
        format!(
            "not a checkpoint of this recipe (expected magic {:?})",
            String::from_utf8_lossy(magic)
        )
    })?;
    if rest.len() < 4 {
        return Err("truncated checkpoint (no checksum)".into());
    }
    let (sum, body) = rest.split_at(4);
    let stored = u32::from_le_bytes([sum[0], sum[1], sum[2], sum[3]]);
    let actual = crc32(body);
    if stored != actual {
        return Err(format!(
            "damaged checkpoint (checksum {actual:08x}, stored {stored:08x}); delete it to \
             start over"
        ));
    }
    Ok(body)
}

/// Checkpoint bytes for `state` under `magic` (what [`save_with`] writes).
pub fn encode_with<T: Serialize>(magic: &[u8; 8], state: &T) -> Result<Vec<u8>, TrainError> {
    let body = postcard::to_stdvec(state)
        .map_err(|e| TrainError::Checkpoint(format!("encoding failed: {e}")))?;
    let mut out = Vec::with_capacity(12 + body.len());
    out.extend_from_slice(magic);
    out.extend_from_slice(&crc32(&body).to_le_bytes());
    out.extend_from_slice(&body);
    Ok(out)
}
