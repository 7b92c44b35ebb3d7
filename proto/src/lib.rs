//! `mantm-proto`: the `mantm.v1` wire protocol and its conversions to and from domain types.
//!
//! Only this crate sees prost types: services convert with the `From`/`TryFrom` impls here, and a
//! failed conversion names the message and the field.

#![warn(missing_docs)]

use mantm_common::metrics::{EpisodeMetrics, MeanCi};

/// Generated code for package `mantm.v1`.
#[allow(missing_docs, clippy::all)]
pub mod v1 {
    tonic::include_proto!("mantm.v1");
}

/// The shared byte buffer of `bytes` fields that are not copied (weight pieces).
pub use prost::bytes::Bytes;

pub mod auth;
pub mod codec;
pub mod refusal;
pub mod stop_signal;
pub mod tfevents;
pub mod trajectory;
pub mod wire_limits;

/// Encoded `FileDescriptorSet` of every `mantm.v1` file, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("mantm_v1_descriptor");

/// A wire message that does not make a valid domain value.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{message}.{field}: {reason}")]
pub struct ConversionError {
    /// Message type name.
    pub message: &'static str,
    /// Field name.
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: String,
}

impl ConversionError {
    fn new(message: &'static str, field: &'static str, reason: impl Into<String>) -> Self {
        Self {
            message,
            field,
            reason: reason.into(),
        }
    }
}

/// One evaluated episode, as a domain value: where it ran and what it measured.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRecord {
    /// Map name.
    pub map: String,
    /// Episode seed.
    pub seed: u64,
    /// The paper's metrics.
    pub metrics: EpisodeMetrics,
}

impl From<&EpisodeRecord> for v1::EpisodeResult {
    fn from(r: &EpisodeRecord) -> Self {
        Self {
            map: r.map.clone(),
            seed: r.seed,
            steps: r.metrics.steps,
            coverage: r.metrics.coverage,
            mutual_overlap: r.metrics.mutual_overlap,
        }
    }
}

fn unit_ratio(field: &'static str, v: f64) -> Result<f64, ConversionError> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(ConversionError::new("EpisodeResult", field, format!("must be a ratio in [0, 1], got {v}")))
    }
}

/// Coverage at which an episode counts as having reached its target.
const TARGET_COVERAGE: f64 = mantm_common::metrics::TARGET_COVERAGE;

impl TryFrom<&v1::EpisodeResult> for EpisodeRecord {
    type Error = ConversionError;

    fn try_from(r: &v1::EpisodeResult) -> Result<Self, Self::Error> {
        if r.map.is_empty() {
            return Err(ConversionError::new("EpisodeResult", "map", "must not be empty"));
        }
        let coverage = unit_ratio("coverage", r.coverage)?;
        let mutual_overlap = unit_ratio("mutual_overlap", r.mutual_overlap)?;
        Ok(Self {
            map: r.map.clone(),
            seed: r.seed,
            metrics: EpisodeMetrics {
                steps: r.steps,
                coverage,
                mutual_overlap,
                reached_target: coverage >= TARGET_COVERAGE,
            },
        })
    }
}

impl From<MeanCi> for v1::MetricSummary {
    fn from(m: MeanCi) -> Self {
        Self {
            mean: m.mean,
            ci95: m.ci95,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    #[test]
    fn episode_result_round_trips_through_bytes() {
        let record = EpisodeRecord {
            map: "06bc4317".into(),
            seed: 42,
            metrics: EpisodeMetrics {
                steps: 211,
                coverage: 0.93,
                mutual_overlap: 0.31,
                reached_target: true,
            },
        };
        let wire = v1::EpisodeResult::from(&record);
        let bytes = wire.encode_to_vec();
        let decoded = v1::EpisodeResult::decode(bytes.as_slice()).expect("decode");
        assert_eq!(EpisodeRecord::try_from(&decoded).expect("valid"), record);
    }

    #[test]
    fn invalid_ratios_name_the_field() {
        let wire = v1::EpisodeResult {
            map: "m".into(),
            seed: 0,
            steps: 1,
            coverage: f64::NAN,
            mutual_overlap: 0.0,
        };
        let err = EpisodeRecord::try_from(&wire).expect_err("NaN");
        assert_eq!(err.field, "coverage");
        assert!(err.to_string().starts_with("EpisodeResult.coverage"));
    }

    #[test]
    fn descriptor_set_lists_the_evaluation_service() {
        let fds = prost_types::FileDescriptorSet::decode(FILE_DESCRIPTOR_SET).expect("decode");
        let file = fds.file.iter().find(|f| f.package() == "mantm.v1").expect("mantm.v1");
        assert!(file.service.iter().any(|s| s.name() == "Evaluation"));
    }
}
