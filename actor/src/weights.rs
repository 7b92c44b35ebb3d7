//! Follows the learner's weights: one `WatchWeights` stream, pieces assembled in order into a
//! weight file, each complete version decoded into an HTP actor and published.

use crate::link::Client;
use burn::tensor::Device;
use mantm_common::htp::{Htp, checkpoint};
use mantm_proto::v1;
use std::sync::Arc;
use tokio::sync::watch;

/// Largest weight file accepted, bytes.
const MAX_WEIGHTS_BYTES: u64 = 256 << 20;

/// One policy version, ready to act.
#[derive(Clone)]
pub struct Policy {
    /// Version.
    pub version: u64,
    /// The learner incarnation that published it (versions are unique only within one).
    pub incarnation: u64,
    /// The actor network.
    pub actor: Htp,
}

/// How the stream ended.
#[derive(Debug, PartialEq, Eq)]
pub enum WatchEnd {
    /// The learner said it is stopping.
    LearnerStopping,
    /// The stream broke or ended.
    Lost(String),
}

/// Streams versions into `latest` until the stream ends.
pub async fn follow(mut client: Client, latest: watch::Sender<Option<Arc<Policy>>>) -> WatchEnd {
    let (have_version, have_incarnation) = latest.borrow().as_ref().map(|p| (p.version, p.incarnation)).unzip();
    let mut stream = match client.watch_weights(v1::WatchWeightsRequest { have_version, have_incarnation }).await {
        Ok(r) => r.into_inner(),
        Err(s) => return WatchEnd::Lost(s.message().to_string()),
    };
    let mut buf: Vec<u8> = Vec::new();
    loop {
        let piece = match stream.message().await {
            Ok(Some(p)) => p,
            Ok(None) => return WatchEnd::Lost("the weights stream ended".into()),
            Err(s) => return WatchEnd::Lost(s.message().to_string()),
        };
        if piece.total_bytes > MAX_WEIGHTS_BYTES || piece.offset != buf.len() as u64 {
            return WatchEnd::Lost(format!("weights piece at offset {} of {} bytes does not follow the {} bytes held", piece.offset, piece.total_bytes, buf.len()));
        }
        buf.extend_from_slice(&piece.data);
        if !piece.last {
            continue;
        }
        let bytes = std::mem::take(&mut buf);
        let (version, incarnation) = (piece.version, piece.incarnation);
        let decoded = tokio::task::spawn_blocking(move || checkpoint::from_bytes(std::path::Path::new("<learner weights>"), bytes, &Device::flex())).await;
        match decoded {
            Ok(Ok((model, _))) => {
                tracing::info!(version, incarnation, "new policy version");
                latest.send_replace(Some(Arc::new(Policy { version, incarnation, actor: model.actor })));
            }
            Ok(Err(e)) => return WatchEnd::Lost(format!("version {version}: {e}")),
            Err(e) => return WatchEnd::Lost(format!("decoding version {version}: {e}")),
        }
        if piece.learner_stopping {
            return WatchEnd::LearnerStopping;
        }
    }
}
