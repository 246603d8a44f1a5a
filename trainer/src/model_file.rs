//! A model file as the trainer's commands use it: read and checked, loaded as policy-core's
//! [`Network`], or wrapped as a policy (state to move).

use std::path::Path;

use policy_core::model::ModelView;
use policy_core::network::Network;

/// Reads a model file, naming the file in any error.
pub fn read_model(path: &Path) -> Result<Vec<u8>, String> {
    let bytes = crate::files::read_regular(path).map_err(|e| format!("{}: {e}", path.display()))?;
    ModelView::from_bytes(&bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(bytes)
}

/// A policy over model bytes through the inference path the file's scheme selects.
pub fn with_policy<T>(
    bytes: &[u8],
    f: impl FnOnce(&(dyn Fn(&[f32; 8]) -> usize + Sync)) -> T,
) -> Result<T, String> {
    let net = load_network(bytes)?;
    Ok(f(&|s: &[f32; 8]| net.action(s)))
}

/// The network in model bytes (policy-core's one dispatch over the file's format), with the
/// loader's error as a message.
pub fn load_network(bytes: &[u8]) -> Result<Network<'_>, String> {
    Network::from_bytes(bytes).map_err(|e| e.to_string())
}
