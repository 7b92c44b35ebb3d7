//! Sets of independent seeded episodes run in parallel with rayon: one entry per (plan, seed), each
//! with its own env and policy, so results do not depend on the thread count.

use crate::metrics::{EpisodeMetrics, MeanCi};
use crate::policy::{ActionPolicy, run_to_horizon};
use crate::sim::{Env, EnvConfig, PlanSpace, SimError, default_horizon};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// One episode to run: which plan (index into the run's plans) and which seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeSpec {
    /// Index of the plan.
    pub plan: usize,
    /// Episode seed (spawn, noise and policy).
    pub seed: u64,
}

/// The result of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeOutcome {
    /// Plan name.
    pub map: String,
    /// Episode seed.
    pub seed: u64,
    /// The horizon the episode ran to.
    pub horizon: u32,
    /// The paper's metrics.
    #[serde(flatten)]
    pub metrics: EpisodeMetrics,
}

/// Why a run of episodes failed.
#[derive(Debug, thiserror::Error)]
pub enum EpisodesError {
    /// An episode's policy could not be built (an unknown name, unreadable weights).
    #[error(transparent)]
    Policy(Box<dyn std::error::Error + Send + Sync>),
    /// An episode could not be built or stepped.
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// Mean and 95 % CI of each paper metric over a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Steps to 90 % coverage.
    pub steps: MeanCi,
    /// Coverage at the horizon.
    pub coverage: MeanCi,
    /// Mutual overlap at 90 % (or the horizon).
    pub mutual_overlap: MeanCi,
}

impl Summary {
    /// Summarises outcomes.
    pub fn of(outcomes: &[EpisodeOutcome]) -> Self {
        let col = |f: fn(&EpisodeMetrics) -> f64| outcomes.iter().map(|o| f(&o.metrics)).collect::<Vec<_>>();
        Self {
            steps: MeanCi::of(&col(|m| f64::from(m.steps))),
            coverage: MeanCi::of(&col(|m| m.coverage)),
            mutual_overlap: MeanCi::of(&col(|m| m.mutual_overlap)),
        }
    }
}

/// Builds the policy of one episode from its seed.
pub type PolicyFactory<'a> = dyn Fn(u64) -> Result<Box<dyn ActionPolicy + Send>, EpisodesError> + Sync + 'a;

/// Runs every spec with a policy from `make` (by name through the registry, or an HTP whose
/// weights live in memory); `horizon` `None` picks the paper's horizon per plan. `on_done` is
/// called once per finished episode (from worker threads).
pub fn run_episodes(
    spaces: &[Arc<PlanSpace>],
    specs: &[EpisodeSpec],
    make: &PolicyFactory<'_>,
    base: EnvConfig,
    horizon: Option<u32>,
    on_done: &(dyn Fn(&EpisodeOutcome) + Sync),
) -> Result<Vec<EpisodeOutcome>, EpisodesError> {
    specs
        .par_iter()
        .map(|spec| {
            let space = spaces[spec.plan].clone();
            let horizon = horizon.unwrap_or_else(|| default_horizon(space.plan()));
            let cfg = EnvConfig { horizon, ..base };
            let mut env = Env::new(space, cfg, spec.seed)?;
            let mut p = make(spec.seed)?;
            let metrics = run_to_horizon(&mut env, p.as_mut(), |_| {})?;
            let outcome = EpisodeOutcome {
                map: env.space().plan().name().to_string(),
                seed: spec.seed,
                horizon,
                metrics,
            };
            on_done(&outcome);
            Ok(outcome)
        })
        .collect()
}
