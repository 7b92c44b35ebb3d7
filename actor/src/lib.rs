//! `mantm-actor`: the actor process as a library (its parts unit-tested; the binary is a thin
//! dispatcher). Layers: `args`, `link` → `weights` → `remote`, `local`.
//!
//! | module | holds |
//! |---|---|
//! | [`args`] | the command-line flags |
//! | [`link`] | connect + register with exponential backoff and seeded jitter; status classes |
//! | [`weights`] | assembling `WatchWeights` pieces into a policy |
//! | [`remote`] | batches of rollouts → chunks; unacknowledged chunks survive reconnects |
//! | [`local`] | the dry run without a learner |

pub mod args;
pub mod link;
pub mod local;
pub mod remote;
pub mod weights;
