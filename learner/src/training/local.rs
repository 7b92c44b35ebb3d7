//! [`LocalSource`]: the training loop's episodes sampled in this process, in parallel (rayon),
//! with the trainer's current actor under its config's episode rules: `mantm train --local`.

use super::{UpdateSet, RolloutSource};
use crate::greedy::episode_config;
use crate::mappo::trainer::Trainer;
use crate::runlog::{Row, RunInfo};
use burn::tensor::Device;
use indicatif::{ProgressBar, ProgressStyle};
use mantm_common::sim::PlanSpace;
use mantm_htp::rl::rollout::{Rollout, rollout, training_episode_seed};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What a local run samples and for how long.
#[derive(Debug, Clone)]
pub struct LocalConfig {
    /// Agent counts, cycled one per update.
    pub agents: Vec<usize>,
    /// Episode length in env steps (0: each plan's own).
    pub horizon: u32,
    /// Episodes per update.
    pub episodes_per_update: u64,
    /// Wall-clock budget of the loop.
    pub budget: Duration,
    /// Stop once the trainer has made this many updates.
    pub max_updates: Option<u64>,
    /// Seed of the run's episodes.
    pub seed: u64,
}

/// Episodes sampled here, cycling through the training plans.
pub struct LocalSource {
    config: LocalConfig,
    spaces: Vec<Arc<PlanSpace>>,
    info: RunInfo,
    start: Instant,
    bar: ProgressBar,
}

impl LocalSource {
    /// Samples on `spaces` (non-empty; checked by the caller) as `config` says, its budget
    /// counted from `started`; `info` is what the report will say of the run.
    pub fn new(config: LocalConfig, spaces: Vec<Arc<PlanSpace>>, info: RunInfo, started: Instant) -> Self {
        let bar = ProgressBar::new(config.budget.as_secs()).with_style(
            ProgressStyle::with_template("{bar:30} {elapsed}/{len}s {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        Self { config, spaces, info, start: started, bar }
    }
}

impl RolloutSource for LocalSource {
    fn next_update(&mut self, trainer: &Trainer) -> anyhow::Result<Option<UpdateSet>> {
        let update = trainer.updates;
        if self.start.elapsed() >= self.config.budget || self.config.max_updates.is_some_and(|m| update >= m) {
            self.bar.finish_and_clear();
            super::warn_if_budget_cut(self.config.budget, update, self.config.max_updates);
            return Ok(None);
        }
        let c = &self.config;
        let agents = c.agents[(update as usize) % c.agents.len()];
        let actor = trainer.inference_model().actor;
        let rules = trainer.config.episode_rules();
        let rollouts: Vec<Rollout> = (0..c.episodes_per_update)
            .into_par_iter()
            .map(|i| {
                let k = update * c.episodes_per_update + i;
                let space = self.spaces[(k as usize) % self.spaces.len()].clone();
                let cfg = episode_config(&space, agents, c.horizon);
                rollout(space, cfg, training_episode_seed(c.seed, k), actor.clone(), Device::flex(), &rules)
            })
            .collect::<Result<_, _>>()?;
        Ok(Some(UpdateSet { agents, rollouts }))
    }

    fn recorded(&mut self, row: &Row) {
        tracing::info!(update = row.update, env_steps = row.env_steps, reward = row.reward, entropy = row.entropy, value_loss = row.value_loss, "update");
        let elapsed = self.start.elapsed();
        self.bar.set_position(elapsed.as_secs().min(self.config.budget.as_secs()));
        self.bar.set_message(format!("update {} · {:.0} env steps/s · reward {:.3}", row.update, row.env_steps as f64 / elapsed.as_secs_f64(), row.reward));
    }

    fn info(&self, _rows: &[Row]) -> RunInfo {
        self.info.clone()
    }
}
