//! Follows the learner's weights: one `WatchWeights` stream, pieces assembled in order into a
//! weight file, each complete version decoded into an HTP actor and published.

use crate::link::Client;
use burn::tensor::Device;
use mantm_htp::{Htp, checkpoint};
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

/// Assembles one version's weight file from its pieces, which must arrive in order.
#[derive(Debug, Default)]
pub struct Assembler {
    buf: Vec<u8>,
}

impl Assembler {
    /// Adds a piece; the whole file once the last piece is in, `None` before. A piece out of
    /// order, past its declared size, or of a file larger than [`MAX_WEIGHTS_BYTES`] is an error
    /// (the stream is then dropped and watched again from scratch).
    pub fn push(&mut self, piece: &v1::WeightsChunk) -> Result<Option<Vec<u8>>, String> {
        let held = self.buf.len() as u64;
        if piece.total_bytes > MAX_WEIGHTS_BYTES {
            return Err(format!("a weight file of {} bytes is larger than the {MAX_WEIGHTS_BYTES} accepted", piece.total_bytes));
        }
        if piece.offset != held {
            return Err(format!("weights piece at offset {} of {} bytes does not follow the {held} bytes held", piece.offset, piece.total_bytes));
        }
        if held + piece.data.len() as u64 > piece.total_bytes {
            return Err(format!("weights piece of {} bytes at offset {held} runs past the file's {} bytes", piece.data.len(), piece.total_bytes));
        }
        self.buf.extend_from_slice(&piece.data);
        if !piece.last {
            return Ok(None);
        }
        if self.buf.len() as u64 != piece.total_bytes {
            return Err(format!("the last weights piece ends at {} of {} bytes", self.buf.len(), piece.total_bytes));
        }
        Ok(Some(std::mem::take(&mut self.buf)))
    }
}

/// How the stream ended.
#[derive(Debug, PartialEq, Eq)]
pub enum WatchEnd {
    /// The learner said it is stopping.
    LearnerStopping,
    /// The stream broke or ended.
    Lost(String),
}

/// Streams versions into `latest`, decoded onto `device`, until the stream ends.
pub async fn follow(mut client: Client, latest: watch::Sender<Option<Arc<Policy>>>, device: Device) -> WatchEnd {
    let (have_version, have_incarnation) = latest.borrow().as_ref().map(|p| (p.version, p.incarnation)).unzip();
    let mut stream = match client.watch_weights(v1::WatchWeightsRequest { have_version, have_incarnation }).await {
        Ok(r) => r.into_inner(),
        Err(s) => return WatchEnd::Lost(s.message().to_string()),
    };
    let mut assembler = Assembler::default();
    loop {
        let piece = match stream.message().await {
            Ok(Some(p)) => p,
            Ok(None) => return WatchEnd::Lost("the weights stream ended".into()),
            Err(s) => return WatchEnd::Lost(s.message().to_string()),
        };
        let bytes = match assembler.push(&piece) {
            Ok(Some(bytes)) => bytes,
            Ok(None) => continue,
            Err(e) => return WatchEnd::Lost(e),
        };
        let (version, incarnation) = (piece.version, piece.incarnation);
        let on = device.clone();
        let decoded = tokio::task::spawn_blocking(move || checkpoint::from_bytes(std::path::Path::new("<learner weights>"), bytes, &on)).await;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn piece(offset: u64, data: &[u8], total: u64, last: bool) -> v1::WeightsChunk {
        v1::WeightsChunk { version: 7, total_bytes: total, offset, data: data.to_vec().into(), last, ..Default::default() }
    }

    #[test]
    fn pieces_in_order_make_the_file_and_the_next_version_starts_afresh() {
        let mut a = Assembler::default();
        assert_eq!(a.push(&piece(0, b"abc", 5, false)), Ok(None));
        assert_eq!(a.push(&piece(3, b"de", 5, true)), Ok(Some(b"abcde".to_vec())));
        assert_eq!(a.push(&piece(0, b"xy", 2, true)), Ok(Some(b"xy".to_vec())), "the next version starts at offset 0");
    }

    #[test]
    fn out_of_order_oversized_and_short_pieces_are_refused() {
        let mut a = Assembler::default();
        a.push(&piece(0, b"abc", 6, false)).expect("first piece");
        assert!(a.push(&piece(4, b"d", 6, false)).expect_err("a gap").contains("does not follow"));
        let mut a = Assembler::default();
        assert!(a.push(&piece(0, b"abcdef", 4, true)).expect_err("past the size").contains("runs past"));
        let mut a = Assembler::default();
        assert!(a.push(&piece(0, b"ab", 4, true)).expect_err("short").contains("ends at 2 of 4"));
        let mut a = Assembler::default();
        assert!(a.push(&piece(0, b"", MAX_WEIGHTS_BYTES + 1, false)).expect_err("too large").contains("larger than"));
    }
}
