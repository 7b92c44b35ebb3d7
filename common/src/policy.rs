//! Action policies that need no map reasoning: uniform random actions, and a scripted walker
//! that goes straight until blocked and then turns away. Both are seeded; the map-based planners
//! build on the simulator the same way, through [`ActionPolicy`].

use crate::sim::{Action, Env};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Chooses one action per agent from the current episode state.
pub trait ActionPolicy {
    /// Actions for every agent of `env`, in agent order.
    fn act(&mut self, env: &Env) -> Vec<Action>;
}

/// Uniformly random actions.
#[derive(Debug, Clone)]
pub struct RandomActions {
    rng: ChaCha8Rng,
}

impl RandomActions {
    /// A random policy with its own seed.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl ActionPolicy for RandomActions {
    fn act(&mut self, env: &Env) -> Vec<Action> {
        (0..env.agents().len())
            .map(|_| Action::ALL[self.rng.random_range(0..Action::ALL.len())])
            .collect()
    }
}

/// Longest turn sequence the walker makes after a collision, in 10° turns.
const MAX_TURNS: u32 = 18;

/// A bouncing walker: forward until a collision is detected from odometry, then a random number
/// of turns (1..=18) in a random direction, then forward again.
#[derive(Debug, Clone)]
pub struct BounceWalker {
    rng: ChaCha8Rng,
    pending: Vec<(Action, u32)>,
}

impl BounceWalker {
    /// A walker with its own seed.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            pending: Vec::new(),
        }
    }
}

impl ActionPolicy for BounceWalker {
    fn act(&mut self, env: &Env) -> Vec<Action> {
        let n = env.agents().len();
        self.pending.resize(n, (Action::Forward, 0));
        (0..n)
            .map(|i| {
                if self.pending[i].1 == 0 && env.agents()[i].collision_detected {
                    let turn = if self.rng.random_bool(0.5) { Action::TurnLeft } else { Action::TurnRight };
                    self.pending[i] = (turn, self.rng.random_range(1..=MAX_TURNS));
                }
                let (action, left) = self.pending[i];
                if left > 0 {
                    self.pending[i].1 = left - 1;
                    action
                } else {
                    Action::Forward
                }
            })
            .collect()
    }
}

/// Steps `env` with `policy` until the horizon, calling `on_step` after each step; returns the
/// episode's metrics.
pub fn run_to_horizon(
    env: &mut Env,
    policy: &mut dyn ActionPolicy,
    mut on_step: impl FnMut(&Env),
) -> Result<crate::metrics::EpisodeMetrics, crate::sim::SimError> {
    while !env.is_done() {
        let actions = policy.act(env);
        env.step(&actions)?;
        on_step(env);
    }
    Ok(env.metrics())
}
