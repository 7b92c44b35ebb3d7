//! The multi-agent exploration simulator: a 2-D stand-in for the paper's Habitat task setting
//! (ANS noise models, 0.25 m / 10° actions, a 90° depth fan, collisions that slide).
//!
//! Use [`PlanSpace`] once per floor plan and [`Env`] per episode; [`Env::step`] takes one
//! [`Action`] per agent. Envs are `Send` and independent, so batches step in parallel with rayon.
//! The simulator never sees tensors: observations become tensors at the policy edge.

mod env;
pub mod motion;
pub mod noise;
pub mod spawn;

pub use env::{
    AgentState, Env, EnvConfig, LARGE_HORIZON_STEPS, LARGE_PLAN_AREA_M2, MAX_HORIZON_STEPS, MIDDLE_HORIZON_STEPS, PlanSpace,
    SPAWN_MAX_PAIR_M, StepReport, default_horizon,
};
pub use motion::Action;

/// Why an episode could not be built or stepped. All are permanent for their input.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SimError {
    /// The environment configuration is invalid.
    #[error("invalid env config: {0}")]
    Config(String),
    /// The plan has no cell where the robot fits.
    #[error("plan `{0}` has no explorable area for a 0.1 m robot")]
    NoExplorableArea(String),
    /// No spawn satisfying the distance rule was found.
    #[error("plan `{plan}`: could not place {n_agents} agents within {max_pair_m} m of each other")]
    SpawnFailed {
        /// Plan name.
        plan: String,
        /// Agents asked for.
        n_agents: usize,
        /// Pairwise geodesic limit, metres.
        max_pair_m: f64,
    },
    /// `step` got a different number of actions than there are agents.
    #[error("expected {expected} actions, got {got}")]
    WrongActionCount {
        /// Number of agents.
        expected: usize,
        /// Actions given.
        got: usize,
    },
    /// `step` was called after the horizon.
    #[error("episode is over (horizon {horizon})")]
    EpisodeOver {
        /// The episode's horizon.
        horizon: u32,
    },
}
