//! MAPPO for the HTP, written once for the local trainer and the distributed learner.
//!
//! | module | holds |
//! |---|---|
//! | [`checkpoint`] | atomic, resumable trainer checkpoints |
//! | [`config`] | every hyper-parameter, official defaults |
//! | [`loss`] | clipped surrogate and clipped Huber value loss |
//! | [`parallel`] | data-parallel gradients: one shard per core, each with its own graph |
//! | [`trainer`] | advantages per agent, minibatch epochs, two Adams, behaviour cloning |
//! | [`warm_start`] | behaviour cloning of a teacher, then DAgger rounds, before MAPPO |

pub mod checkpoint;
pub mod config;
pub mod grad_norm;
pub mod loss;
pub mod parallel;
pub mod trainer;
pub mod warm_start;

#[cfg(test)]
mod tests;
