//! The Hierarchical Topological Planner (paper, HTP): observations built from the topological
//! map, padded batches, the burn network and critic, checkpoints, and the HTP as a
//! [`GlobalPlanner`](crate::planners::GlobalPlanner).
//!
//! | module | holds |
//! |---|---|
//! | [`checkpoint`] | safetensors weight files, written atomically |
//! | [`config`] | network sizes |
//! | [`device`] | backend choice (flex default; others behind features) |
//! | [`observation`] | the per-decision input as plain vectors, and its validation |
//! | [`batch`] | observations padded into tensors with masks |
//! | [`attention`] | fused masked attention with its own backward (burn extension) |
//! | [`layers`] | Individual Encoder, Memory Fusion cross-attention, Relation Encoder |
//! | [`network`] | the actor, the graph critic, the model pair |
//! | [`features`] | observations from the topological map, and the decision history |
//! | [`planner`] | the HTP as a global planner, with decision recording |
//! | [`imitation`] | a teacher planner's decisions recorded as labelled observations |

pub mod attention;
pub mod batch;
pub mod batcher;
pub mod checkpoint;
pub mod config;
pub mod device;
pub mod features;
pub mod imitation;
pub mod layers;
pub mod network;
pub mod observation;
pub mod planner;

pub use batch::HtpBatch;
pub use config::HtpConfig;
pub use network::{Critic, Htp, HtpModel, PolicyOutput};
pub use observation::HtpObservation;
pub use planner::{ActionMode, Decision, HtpPlanner, Recorder};

#[cfg(test)]
mod tests;
