//! `mantm-htp`: the Hierarchical Topological Planner (paper, HTP) in burn, and what trains it;
//! the same network struct, pipeline and planner also carry the paper's NCM baseline.
//! Observations built from the topological map, padded batches, the network and critic,
//! checkpoints, the HTP as a [`GlobalPlanner`](mantm_common::planners::GlobalPlanner), rollouts
//! for reinforcement learning, and the registry of every planner name. The only crate below the
//! learner and actor that compiles burn: `mantm-common` stays framework-free.
//!
//! Layers, each importing only from those above it in this list or from `mantm-common`:
//! `config`, `observation`, `flex_tensor`, `threads` → `attention`, `linear` → `batch`, `layers` → `network` → `checkpoint`,
//! `device` → `features` → `batcher`, `planner` → `imitation` → `rl` → `registry`.
//!
//! | module | holds |
//! |---|---|
//! | [`checkpoint`] | safetensors weight files, written atomically |
//! | [`config`] | network sizes, and which network (HTP or NCM) |
//! | [`device`] | backend choice (flex default; others behind features) |
//! | [`observation`] | the per-decision input as plain vectors, and its validation |
//! | [`batch`] | observations padded into tensors with masks |
//! | [`flex_tensor`] | flex tensors to and from `f32` slices, for the fused ops |
//! | [`threads`] | whether the fused ops spread over rayon or stay on the calling thread |
//! | [`attention`] | fused masked attention with its own backward (burn extension) |
//! | [`linear`] | linear layers fused with bias and ReLU, with their own backward (burn extension) |
//! | [`layers`] | Individual Encoder, Memory Fusion cross-attention, Relation Encoder |
//! | [`network`] | the actor (HTP or NCM), the graph critic, the model pair |
//! | [`features`] | observations from the topological map (NCM: the frontiers), and the decision history |
//! | [`planner`] | the HTP as a global planner, with decision recording |
//! | [`imitation`] | a teacher planner's decisions recorded as labelled observations |
//! | [`rl`] | rewards, advantages and HTP rollouts for training |
//! | [`registry`] | every planner and policy name: baselines, `htp`, `htp:PATH`, `ncm`, `ncm:PATH`, `ghosts:<planner>` |

pub mod attention;
pub mod batch;
pub mod batcher;
pub mod checkpoint;
pub mod config;
pub mod device;
pub mod features;
pub mod flex_tensor;
pub mod imitation;
pub mod layers;
pub mod linear;
pub mod network;
pub mod observation;
pub mod planner;
pub mod registry;
pub mod rl;
pub mod threads;

pub use batch::HtpBatch;
pub use config::HtpConfig;
pub use network::{Critic, Htp, HtpModel, PolicyOutput};
pub use observation::HtpObservation;
pub use planner::{ActionMode, Decision, HtpPlanner, Recorder};

#[cfg(test)]
mod tests;
