//! Limits checked on a `TrajectoryChunk`'s wire bytes before prost decodes them, so a hostile
//! message cannot make the learner allocate far more than it sent: a 2-byte empty `Decision`
//! decodes into a struct of a few hundred bytes, and 16 MiB of them into gigabytes.
//!
//! [`check_chunk`] walks the fields without allocating, counts decisions and samples against
//! their caps and bounds the decoded size; prost then decodes only what passed.

use crate::v1;
use mantm_htp::observation::MAX_AGENTS;
use mantm_htp::rl::rollout::MAX_DECISIONS;
use prost::encoding::{WireType, decode_key, decode_varint};

/// Most samples in one chunk: one per agent per decision.
pub const MAX_SAMPLES: usize = MAX_DECISIONS * MAX_AGENTS;

/// A chunk may decode into at most this many bytes per byte on the wire (plus
/// [`DECODED_ALLOWANCE_BYTES`]); real chunks are mostly packed floats, about 1.
pub const MAX_DECODED_PER_WIRE_BYTE: usize = 2;

/// Decoded bytes every chunk may use whatever its wire size: the structs of [`MAX_DECISIONS`]
/// empty decisions, sized from the struct so a new `Decision` field cannot push them over, plus
/// 1 MiB for the rest of the fixed-size structs.
pub const DECODED_ALLOWANCE_BYTES: usize = MAX_DECISIONS * std::mem::size_of::<v1::Decision>() + (1 << 20);

/// Why a chunk's wire bytes were refused before decoding.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireLimitError {
    /// Not valid protobuf.
    #[error("not a valid protobuf message: {0}")]
    Malformed(String),
    /// Too many elements of a repeated message field.
    #[error("more than {max} {field}")]
    TooMany {
        /// The field.
        field: &'static str,
        /// Its cap.
        max: usize,
    },
    /// It would decode into too much memory for its size.
    #[error("{wire_bytes} bytes would decode into about {decoded_bytes} bytes (at most {max_bytes} allowed)")]
    Expands {
        /// Its size on the wire.
        wire_bytes: usize,
        /// The decoded size it asks for.
        decoded_bytes: usize,
        /// The largest decoded size allowed for that wire size.
        max_bytes: usize,
    },
}

impl WireLimitError {
    /// The chunk field the refusal is about (`malformed` for broken protobuf).
    pub fn field(&self) -> &'static str {
        match self {
            Self::Malformed(_) => "malformed",
            Self::TooMany { field, .. } => field,
            Self::Expands { .. } => "size",
        }
    }
}

/// One field's value, borrowed from the buffer.
enum Value<'a> {
    Varint,
    Fixed,
    Bytes(&'a [u8]),
}

/// Calls `visit` with each field of one message's bytes, in wire order.
fn each_field<'a>(mut buf: &'a [u8], mut visit: impl FnMut(u32, Value<'a>) -> Result<(), WireLimitError>) -> Result<(), WireLimitError> {
    let malformed = |e: prost::DecodeError| WireLimitError::Malformed(e.to_string());
    while !buf.is_empty() {
        let (tag, wire_type) = decode_key(&mut buf).map_err(malformed)?;
        let value = match wire_type {
            WireType::Varint => {
                decode_varint(&mut buf).map_err(malformed)?;
                Value::Varint
            }
            WireType::ThirtyTwoBit | WireType::SixtyFourBit => {
                let width = if wire_type == WireType::ThirtyTwoBit { 4 } else { 8 };
                if buf.len() < width {
                    return Err(WireLimitError::Malformed("truncated fixed-width field".into()));
                }
                buf = &buf[width..];
                Value::Fixed
            }
            WireType::LengthDelimited => {
                let len = usize::try_from(decode_varint(&mut buf).map_err(malformed)?).unwrap_or(usize::MAX);
                if buf.len() < len {
                    return Err(WireLimitError::Malformed("truncated length-delimited field".into()));
                }
                let (value, rest) = buf.split_at(len);
                buf = rest;
                Value::Bytes(value)
            }
            WireType::StartGroup | WireType::EndGroup => return Err(WireLimitError::Malformed("groups are not used by mantm.v1".into())),
        };
        visit(tag, value)?;
    }
    Ok(())
}

/// Elements of a repeated scalar field occurrence: one unpacked value, or a packed run of
/// `width`-byte values (`None`: varints, one per byte without the continuation bit).
fn elements(value: &Value<'_>, width: Option<usize>) -> usize {
    match (value, width) {
        (Value::Bytes(b), Some(w)) => b.len() / w,
        (Value::Bytes(b), None) => b.iter().filter(|&&x| x < 0x80).count(),
        _ => 1,
    }
}

/// Decoded bytes of one `Observation`.
fn observation_bytes(buf: &[u8]) -> Result<usize, WireLimitError> {
    let mut bytes = 0;
    each_field(buf, |tag, value| {
        bytes += match tag {
            // nodes, agent_main_distance, agent_ghost_distance, globals: floats.
            7 | 9 | 10 | 11 => 4 * elements(&value, Some(4)),
            // ghost_parent: uint32 varints.
            8 => 4 * elements(&value, None),
            // maps: bytes.
            12 => elements(&value, Some(1)),
            _ => 0,
        };
        Ok(())
    })?;
    Ok(bytes)
}

/// Decoded bytes of one `Decision` beyond its struct.
fn decision_bytes(buf: &[u8]) -> Result<usize, WireLimitError> {
    let mut bytes = 0;
    each_field(buf, |tag, value| {
        bytes += match (tag, &value) {
            (2, Value::Bytes(b)) => observation_bytes(b)?,
            // acting: bools, one byte each.
            (3, _) => elements(&value, None),
            // actions: uint32 varints.
            (4, _) => 4 * elements(&value, None),
            // log_probs: floats.
            (5, _) => 4 * elements(&value, Some(4)),
            // regions: varints, 4 bytes each decoded.
            (6, _) => 4 * elements(&value, None),
            _ => 0,
        };
        Ok(())
    })?;
    Ok(bytes)
}

/// Checks a `TrajectoryChunk`'s wire bytes: at most [`MAX_DECISIONS`] decisions and
/// [`MAX_SAMPLES`] samples, and a decoded size within [`MAX_DECODED_PER_WIRE_BYTE`] times the
/// wire size (plus [`DECODED_ALLOWANCE_BYTES`]). Returns the decoded size it bounds.
pub fn check_chunk(buf: &[u8]) -> Result<usize, WireLimitError> {
    let (mut decisions, mut samples) = (0usize, 0usize);
    let mut decoded = std::mem::size_of::<v1::TrajectoryChunk>();
    each_field(buf, |tag, value| {
        match (tag, &value) {
            (5, Value::Bytes(b)) => {
                decisions += 1;
                if decisions > MAX_DECISIONS {
                    return Err(WireLimitError::TooMany { field: "decisions", max: MAX_DECISIONS });
                }
                decoded += std::mem::size_of::<v1::Decision>() + decision_bytes(b)?;
            }
            (6, Value::Bytes(_)) => {
                samples += 1;
                if samples > MAX_SAMPLES {
                    return Err(WireLimitError::TooMany { field: "samples", max: MAX_SAMPLES });
                }
                decoded += std::mem::size_of::<v1::Sample>();
            }
            // The tail observation.
            (10, Value::Bytes(b)) => decoded += observation_bytes(b)?,
            // actor_id, and the metrics' map name.
            (1 | 7, Value::Bytes(b)) => decoded += b.len(),
            _ => {}
        }
        Ok(())
    })?;
    let max_bytes = MAX_DECODED_PER_WIRE_BYTE * buf.len() + DECODED_ALLOWANCE_BYTES;
    if decoded > max_bytes {
        return Err(WireLimitError::Expands { wire_bytes: buf.len(), decoded_bytes: decoded, max_bytes });
    }
    Ok(decoded)
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    fn chunk(decisions: usize, nodes: usize) -> v1::TrajectoryChunk {
        let decision = v1::Decision {
            step: 15,
            observation: Some(v1::Observation { nodes: vec![0.5; nodes], ghost_parent: vec![1, 2, 3], globals: vec![0.0; 4], ..Default::default() }),
            acting: vec![true, false],
            actions: vec![3],
            log_probs: vec![-1.0],
            regions: Vec::new(),
        };
        v1::TrajectoryChunk {
            actor_id: "a".into(),
            decisions: vec![decision; decisions],
            samples: vec![v1::Sample { terms: Some(v1::RewardTerms::default()), ..Default::default() }; decisions],
            metrics: Some(v1::EpisodeResult { map: "m".into(), ..Default::default() }),
            ..Default::default()
        }
    }

    #[test]
    fn a_real_sized_chunk_passes_and_its_decoded_size_is_bounded() {
        let c = chunk(120, 2000);
        let bytes = c.encode_to_vec();
        let decoded = check_chunk(&bytes).expect("passes");
        // The floats alone are 120 × 2000 × 4 bytes.
        assert!(decoded >= 120 * 2000 * 4 && decoded <= 2 * bytes.len(), "{decoded} for {} wire bytes", bytes.len());
        assert_eq!(v1::TrajectoryChunk::decode(bytes.as_slice()).expect("decodes"), c);
    }

    #[test]
    fn empty_decisions_past_the_cap_are_refused_before_decoding() {
        // The memory bomb: `0x2A 0x00` (field 5, length 0) repeated.
        let bomb: Vec<u8> = std::iter::repeat_n([0x2A, 0x00], MAX_DECISIONS + 1).flatten().collect();
        assert_eq!(check_chunk(&bomb), Err(WireLimitError::TooMany { field: "decisions", max: MAX_DECISIONS }));
        let samples: Vec<u8> = std::iter::repeat_n([0x32, 0x00], MAX_SAMPLES + 1).flatten().collect();
        assert_eq!(check_chunk(&samples).expect_err("samples").field(), "samples");
    }

    #[test]
    fn small_messages_that_decode_large_are_refused() {
        // Under the decision cap, but each 2-byte decision is a struct of hundreds of bytes.
        let small: Vec<u8> = std::iter::repeat_n([0x2A, 0x00], MAX_DECISIONS).flatten().collect();
        assert!(check_chunk(&small).is_ok(), "within the fixed allowance");
        let mut ghost_parents = vec![0x2A];
        // Each 1-byte varint decodes into 4 bytes: 4 A against the 2 A + A allowed.
        let parents: Vec<u8> = vec![0x01; DECODED_ALLOWANCE_BYTES];
        let observation = [&[0x42][..], &encode_len(parents.len()), &parents].concat();
        let decision = [&[0x12][..], &encode_len(observation.len()), &observation].concat();
        ghost_parents.extend(encode_len(decision.len()));
        ghost_parents.extend(decision);
        assert_eq!(check_chunk(&ghost_parents).expect_err("1-byte varints that decode into 4 bytes each").field(), "size");
    }

    #[test]
    fn broken_protobuf_is_refused() {
        assert_eq!(check_chunk(&[0x2A, 0x05, 0x00]).expect_err("truncated").field(), "malformed");
        assert_eq!(check_chunk(&[0x2B]).expect_err("group").field(), "malformed");
    }

    fn encode_len(n: usize) -> Vec<u8> {
        let mut out = Vec::new();
        prost::encoding::encode_varint(n as u64, &mut out);
        out
    }
}
