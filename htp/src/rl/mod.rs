//! Reinforcement-learning pieces both sides share: rewards, advantages, and rollouts of the
//! HTP that turn episodes into training samples.
//!
//! | module | holds |
//! |---|---|
//! | [`reward`] | the official reward terms, per agent and step |
//! | [`advantage`] | GAE and the running value normaliser |
//! | [`rollout`] | one sampled HTP episode → per-agent decision sequences with rewards |

pub mod advantage;
pub mod reward;
pub mod rollout;
