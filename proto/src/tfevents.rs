//! TensorBoard event files (`events.out.tfevents.*`): the `Event`/`Summary` messages of
//! TensorFlow's `event.proto` and `summary.proto` (only the fields scalars need, same numbers)
//! and the TFRecord framing around each: length (u64 LE), masked CRC-32C of the length, the
//! bytes, masked CRC-32C of the bytes. `tensorboard --logdir` reads what [`scalars_record`]
//! writes; [`read_records`] reads it back and checks every CRC.

use prost::Message;

/// The version record TensorBoard expects first in every event file.
pub const FILE_VERSION: &str = "brain.Event:2";

/// `tensorflow.Event`: one record of an event file.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    /// The x value of every scalar in `summary`.
    #[prost(int64, tag = "2")]
    pub step: i64,
    /// `file_version` (3) or `summary` (5), TensorFlow's `oneof what`.
    #[prost(oneof = "What", tags = "3, 5")]
    pub what: Option<What>,
}

/// What an [`Event`] carries.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum What {
    /// The file's format, [`FILE_VERSION`].
    #[prost(string, tag = "3")]
    FileVersion(String),
    /// Tagged values.
    #[prost(message, tag = "5")]
    Summary(Summary),
}

/// `tensorflow.Summary`: tagged values at one step.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    /// The values.
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value` with its `simple_value` (a scalar).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    /// The curve's name (`reward`, `eval_steps`).
    #[prost(string, tag = "1")]
    pub tag: String,
    /// The scalar.
    #[prost(float, tag = "2")]
    pub simple_value: f32,
}

/// An event file that does not read back.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum TfEventsError {
    /// The file ends inside a record.
    #[error("record at byte {0} is cut short")]
    Truncated(usize),
    /// A length or data CRC does not match.
    #[error("record at byte {0}: CRC mismatch")]
    Crc(usize),
    /// The record is not an `Event`.
    #[error("record at byte {offset}: {reason}")]
    Decode {
        /// Where the record starts.
        offset: usize,
        /// prost's error.
        reason: String,
    },
}

/// TFRecord's masked CRC-32C (Castagnoli), so CRCs of CRCs do not look like data.
fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    (crc.rotate_right(15)).wrapping_add(0xa282_ead8)
}

/// One event framed as a TFRecord.
pub fn record(event: &Event) -> Vec<u8> {
    let data = event.encode_to_vec();
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(&data);
    out.extend_from_slice(&masked_crc(&data).to_le_bytes());
    out
}

/// The record that opens a file written at `wall_time`.
pub fn file_version_record(wall_time: f64) -> Vec<u8> {
    record(&Event { wall_time, step: 0, what: Some(What::FileVersion(FILE_VERSION.into())) })
}

/// One record holding every `(tag, value)` scalar at `step`.
pub fn scalars_record(wall_time: f64, step: i64, scalars: &[(&str, f64)]) -> Vec<u8> {
    let value = scalars.iter().map(|&(tag, v)| SummaryValue { tag: tag.to_string(), simple_value: v as f32 }).collect();
    record(&Event { wall_time, step, what: Some(What::Summary(Summary { value })) })
}

/// Every event of an event file's bytes, each CRC checked.
pub fn read_records(mut bytes: &[u8]) -> Result<Vec<Event>, TfEventsError> {
    let mut events = Vec::new();
    let mut offset = 0usize;
    while !bytes.is_empty() {
        let cut = TfEventsError::Truncated(offset);
        let (len, rest) = bytes.split_first_chunk::<8>().ok_or(cut.clone())?;
        let (len_crc, rest) = rest.split_first_chunk::<4>().ok_or(cut.clone())?;
        if masked_crc(len.as_slice()) != u32::from_le_bytes(*len_crc) {
            return Err(TfEventsError::Crc(offset));
        }
        let n = usize::try_from(u64::from_le_bytes(*len)).map_err(|_| cut.clone())?;
        if rest.len() < n.saturating_add(4) {
            return Err(cut);
        }
        let (data, rest) = rest.split_at(n);
        let (data_crc, rest) = rest.split_first_chunk::<4>().ok_or(cut)?;
        if masked_crc(data) != u32::from_le_bytes(*data_crc) {
            return Err(TfEventsError::Crc(offset));
        }
        events.push(Event::decode(data).map_err(|e| TfEventsError::Decode { offset, reason: e.to_string() })?);
        offset += 16 + n;
        bytes = rest;
    }
    Ok(events)
}

impl Event {
    /// The scalars of a summary event, `(tag, value)`.
    pub fn scalars(&self) -> Vec<(&str, f32)> {
        match &self.what {
            Some(What::Summary(s)) => s.value.iter().map(|v| (v.tag.as_str(), v.simple_value)).collect(),
            _ => Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_read_back_and_a_flipped_bit_is_caught() {
        let mut file = file_version_record(1.5);
        file.extend(scalars_record(2.0, 7, &[("reward", 0.25), ("eval_steps", 140.0)]));
        let events = read_records(&file).expect("reads");
        assert_eq!(events.len(), 2);
        assert_eq!(events[0].what, Some(What::FileVersion(FILE_VERSION.into())));
        assert_eq!(events[1].step, 7);
        assert_eq!(events[1].scalars(), vec![("reward", 0.25), ("eval_steps", 140.0)]);
        let last = file.len() - 6;
        file[last] ^= 1;
        assert!(matches!(read_records(&file), Err(TfEventsError::Crc(_))));
        assert!(matches!(read_records(&file[..file.len() - 3]), Err(TfEventsError::Truncated(_))));
    }

    #[test]
    fn the_masked_crc_matches_tensorboards() {
        // Reference values from TensorBoard's own `masked_crc32c`
        // (tensorboard.compat.tensorflow_stub.pywrap_tensorflow).
        assert_eq!(masked_crc(&[0; 8]), 0x0798_0329);
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }
}
