//! The addresses a learner actually bound, as a small JSON file: whoever starts `mantm serve`
//! with port 0 (the `train` launcher, the integration tests) learns its ports from it instead of
//! guessing a free port beforehand, which another process can take in between.

use mantm_htp::checkpoint::write_atomic;
use std::net::SocketAddr;
use std::path::Path;

/// The learner's bound gRPC and HTTP (metrics and dashboard) addresses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct BoundAddresses {
    /// gRPC (Learner, Evaluation, health, reflection).
    pub grpc: SocketAddr,
    /// Prometheus `/metrics` and the dashboard.
    pub metrics: SocketAddr,
}

impl BoundAddresses {
    /// Writes the file atomically, so a reader sees all of it or none.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let text = serde_json::to_string(self)?;
        write_atomic(path, text.as_bytes()).map_err(|e| anyhow::anyhow!("writing the address file: {e}"))
    }

    /// Reads the file: `None` while it does not exist yet, an error when it is not ours.
    pub fn read(path: &Path) -> anyhow::Result<Option<Self>> {
        match std::fs::read(path) {
            Ok(bytes) => Ok(Some(serde_json::from_slice(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(anyhow::anyhow!("reading {}: {e}", path.display())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_file_round_trips_and_is_absent_until_written() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("addr.json");
        assert_eq!(BoundAddresses::read(&path).expect("absent is fine"), None);
        let bound = BoundAddresses { grpc: "127.0.0.1:5001".parse().expect("addr"), metrics: "[::1]:9".parse().expect("addr") };
        bound.write(&path).expect("write");
        assert_eq!(BoundAddresses::read(&path).expect("read"), Some(bound));
        std::fs::write(&path, "{\"grpc\": 5}").expect("garbage");
        assert!(BoundAddresses::read(&path).is_err(), "a foreign file is an error, not a wait");
    }
}
