//! HTP weight files: safetensors (through burn-store) holding the actor and critic, with the
//! [`HtpConfig`] as JSON in the header metadata, so a file alone rebuilds its network. Writes go
//! to a temporary file in the same folder and are renamed into place, so a reader (or a crash)
//! sees the old file or the new one, never a torn one.

use crate::config::HtpConfig;
use crate::network::HtpModel;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Metadata key holding the network config.
pub const CONFIG_KEY: &str = "mantm.htp.config";
/// Metadata key holding the file-format version.
pub const FORMAT_KEY: &str = "mantm.htp.format";
/// Current weight-file format version.
pub const FORMAT_VERSION: &str = "1";
/// Largest safetensors header we accept, bytes.
const MAX_HEADER_BYTES: u64 = 16 << 20;

/// Why a weight file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The IO error.
        source: std::io::Error,
    },
    /// The file is not a safetensors file we wrote.
    #[error("{path}: not an HTP weight file: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The file holds another network than the one asked for (`ncm:` given an HTP file).
    #[error("{path}: holds an {found} network, not {expected}")]
    Architecture {
        /// The file.
        path: PathBuf,
        /// The network asked for.
        expected: &'static str,
        /// The network in the file.
        found: &'static str,
    },
    /// The tensors do not fit the network the config describes.
    #[error("{path}: weights do not match the network: {reason}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// Missing, unused or misshapen tensors.
        reason: String,
    },
}

fn format_error(path: &Path, reason: impl Into<String>) -> CheckpointError {
    CheckpointError::Format { path: path.to_path_buf(), reason: reason.into() }
}

/// The model as safetensors bytes, with its config in the metadata. The same weights always
/// give the same bytes, so a rerun with the same seed makes the same file to the checksum.
pub fn to_bytes(model: &HtpModel, config: &HtpConfig) -> Result<Vec<u8>, String> {
    let config = serde_json::to_string(config).map_err(|e| e.to_string())?;
    let mut store = SafetensorsStore::from_bytes(None).metadata(CONFIG_KEY, config).metadata(FORMAT_KEY, FORMAT_VERSION);
    model.save_into(&mut store).map_err(|e| e.to_string())?;
    sort_header(store.get_bytes().map_err(|e| e.to_string())?)
}

/// Rewrites a safetensors header with its keys in sorted order (burn-store writes them in hash
/// order, which changes from run to run), padded with spaces to its old length so that the
/// tensors' offsets stay where they are.
fn sort_header(mut bytes: Vec<u8>) -> Result<Vec<u8>, String> {
    let header = header_of(&bytes)?;
    let len = header.len();
    // serde_json's map is a BTreeMap (no `preserve_order`), so serialising sorts every object.
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|e| format!("header is not JSON: {e}"))?;
    let mut sorted = serde_json::to_vec(&value).map_err(|e| e.to_string())?;
    if sorted.len() > len {
        return Err(format!("the sorted header has {} bytes, more than the {len} written", sorted.len()));
    }
    sorted.resize(len, b' ');
    bytes[8..8 + len].copy_from_slice(&sorted);
    Ok(bytes)
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let io = |source| CheckpointError::Io { path: path.to_path_buf(), source };
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io)?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(io)?;
    tmp.write_all(bytes).map_err(io)?;
    // Temporary files are private (0600); a weight file is meant to be read by other users.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file().set_permissions(std::fs::Permissions::from_mode(0o644)).map_err(io)?;
    }
    tmp.as_file().sync_all().map_err(io)?;
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

/// Saves the model and its config to `path` atomically.
pub fn save(path: &Path, model: &HtpModel, config: &HtpConfig) -> Result<(), CheckpointError> {
    let bytes = to_bytes(model, config).map_err(|reason| format_error(path, reason))?;
    write_atomic(path, &bytes)
}

/// The JSON header of a safetensors buffer, after its length prefix is checked against the
/// buffer and [`MAX_HEADER_BYTES`].
fn header_of(bytes: &[u8]) -> Result<&[u8], String> {
    let len_bytes: [u8; 8] = bytes.get(..8).and_then(|b| b.try_into().ok()).ok_or("shorter than a header")?;
    let len = u64::from_le_bytes(len_bytes);
    if len > MAX_HEADER_BYTES || len + 8 > bytes.len() as u64 {
        return Err(format!("header length {len} does not fit the file"));
    }
    Ok(&bytes[8..8 + len as usize])
}

/// The metadata map of a safetensors buffer.
fn metadata(path: &Path, bytes: &[u8]) -> Result<serde_json::Map<String, serde_json::Value>, CheckpointError> {
    let header = header_of(bytes).map_err(|reason| format_error(path, reason))?;
    let header: serde_json::Value = serde_json::from_slice(header).map_err(|e| format_error(path, format!("header is not JSON: {e}")))?;
    match header.get("__metadata__") {
        Some(serde_json::Value::Object(m)) => Ok(m.clone()),
        _ => Err(format_error(path, "no metadata")),
    }
}

/// Reads a model and its config from safetensors bytes (`path` names it in errors).
pub fn from_bytes(path: &Path, bytes: Vec<u8>, device: &Device) -> Result<(HtpModel, HtpConfig), CheckpointError> {
    let meta = metadata(path, &bytes)?;
    match meta.get(FORMAT_KEY).and_then(|v| v.as_str()) {
        Some(FORMAT_VERSION) => {}
        other => return Err(format_error(path, format!("format version {other:?}, expected {FORMAT_VERSION}"))),
    }
    let config_json = meta.get(CONFIG_KEY).and_then(|v| v.as_str()).ok_or_else(|| format_error(path, format!("no `{CONFIG_KEY}`")))?;
    let config = HtpConfig::from_file_json(config_json).map_err(|e| format_error(path, format!("bad config: {e}")))?;
    let mut model = HtpModel::new(&config, device).map_err(|e| format_error(path, e.to_string()))?;
    let mut store = SafetensorsStore::from_bytes(Some(bytes));
    let applied = model.load_from(&mut store).map_err(|e| CheckpointError::Mismatch { path: path.to_path_buf(), reason: e.to_string() })?;
    if !applied.missing.is_empty() || !applied.unused.is_empty() || !applied.errors.is_empty() {
        return Err(CheckpointError::Mismatch {
            path: path.to_path_buf(),
            reason: format!(
                "{} missing, {} unused, {} errors (first: {:?})",
                applied.missing.len(),
                applied.unused.len(),
                applied.errors.len(),
                applied.errors.first().map(|e| e.to_string()).or_else(|| applied.missing.first().map(|m| m.0.clone()))
            ),
        });
    }
    Ok((model, config))
}

/// Loads a model and its config from `path`.
pub fn load(path: &Path, device: &Device) -> Result<(HtpModel, HtpConfig), CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io { path: path.to_path_buf(), source })?;
    from_bytes(path, bytes, device)
}
