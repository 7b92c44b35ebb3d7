//! `mantm-htp`: the Hierarchical Topological Planner (paper, HTP) in burn, and what trains it;
//! the same network struct, pipeline and planner also carry the paper's NCM, ANS-Merge and
//! MAANS baselines.
//! Observations built from the topological map, padded batches, the network and critic,
//! checkpoints, the HTP as a [`GlobalPlanner`](mantm_common::planners::GlobalPlanner), rollouts
//! for reinforcement learning, and the registry of every planner name. The only crate below the
//! learner and actor that compiles burn: `mantm-common` stays framework-free.
//!
//! Layers, each importing only from those above it in this list or from `mantm-common`:
//! `config`, `observation`, `flex_tensor`, `threads` → `attention`, `linear` → `batch`, `layers`, `map_policy` → `team_former` → `network` → `checkpoint`,
//! `device`, `map_image` → `features` → `batcher`, `planner` → `imitation` → `rl` → `registry`.
//!
//! | module | holds |
//! |---|---|
//! | [`checkpoint`] | safetensors weight files, written atomically |
//! | [`config`] | network sizes, and which network (HTP, NCM, ANS-Merge or MAANS) |
//! | [`device`] | backend choice (flex default; others behind features) |
//! | [`observation`] | the per-decision input as plain vectors, and its validation |
//! | [`batch`] | observations padded into tensors with masks |
//! | [`flex_tensor`] | flex tensors to and from `f32` slices, for the fused ops |
//! | [`threads`] | whether the fused ops spread over rayon or stay on the calling thread |
//! | [`attention`] | fused masked attention with its own backward (burn extension) |
//! | [`linear`] | linear layers fused with bias and ReLU, with their own backward (burn extension) |
//! | [`layers`] | Individual Encoder, Memory Fusion cross-attention, Relation Encoder |
//! | [`map_policy`] | ANS-Merge's CNN over map images |
//! | [`team_former`] | MAANS's Spatial-TeamFormer over map images |
//! | [`network`] | the actor (HTP, NCM, ANS-Merge or MAANS), the graph critic, the model pair |
//! | [`map_image`] | ANS-Merge's and MAANS's map images of the merged map, and their goal grid |
//! | [`features`] | observations from the topological map (NCM: the frontiers; ANS-Merge, MAANS: map images), and the decision history |
//! | [`planner`] | the HTP as a global planner, with decision recording |
//! | [`imitation`] | a teacher planner's decisions recorded as labelled observations |
//! | [`rl`] | rewards, advantages and HTP rollouts for training |
//! | [`registry`] | every planner and policy name: baselines, `htp`, `ncm`, `ans-merge`, `maans` (each also `NAME:PATH`, `NAME:fresh`), `ghosts:<planner>` |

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
pub mod map_image;
pub mod map_policy;
pub mod network;
pub mod observation;
pub mod planner;
pub mod registry;
pub mod rl;
pub mod team_former;
pub mod threads;

pub use batch::HtpBatch;
pub use config::HtpConfig;
pub use network::{Critic, Htp, HtpModel, PolicyOutput};
pub use observation::HtpObservation;
pub use planner::{ActionMode, Decision, HtpPlanner, Recorder};

#[cfg(test)]
mod tests;
