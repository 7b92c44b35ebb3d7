//! The training thread: the one training loop ([`crate::training`]) over a [`QueueSource`],
//! which takes accepted episodes from the ingest queue and hands over a batch whenever
//! `episodes_per_update` episodes of one team size are waiting (updates never mix team sizes,
//! as in `train --local`), and publishes each new version to every watcher. On stop the loop
//! checkpoints and writes the report; the last version is then published marked `stopping`.

use super::state::{Shared, Weights, Work};
use crate::mappo::trainer::{Trainer, UpdateStats};
use crate::runlog::{Row, RunFolder, RunInfo};
use crate::training::{self, UpdateSet, RolloutSource, Schedule};
use mantm_common::sim::PlanSpace;
use mantm_htp::checkpoint;
use mantm_htp::rl::rollout::Rollout;
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;
use tokio::sync::{mpsc, watch};

/// How the training thread runs.
#[derive(Debug, Clone)]
pub struct TrainingSettings {
    /// Episodes of one team size per update.
    pub episodes_per_update: usize,
    /// Trainer checkpoints every this many updates.
    pub checkpoint_every: u64,
    /// Trainer checkpoints kept.
    pub keep_checkpoints: usize,
    /// Greedy evaluation on the fixed set every this many updates (0: never).
    pub eval_every: u64,
    /// Episodes in that set.
    pub eval_episodes: u64,
    /// Their length, env steps.
    pub eval_horizon: u32,
    /// Where the run's CSV, curves, report and weights go (none: not kept).
    pub run_dir: Option<PathBuf>,
    /// What the report says about the run.
    pub info: RunInfo,
}

/// The weights of the trainer's current model as a published version.
pub fn publish(trainer: &Trainer, stopping: bool) -> anyhow::Result<Weights> {
    let bytes = checkpoint::to_bytes(&trainer.inference_model(), &trainer.config.network).map_err(|e| anyhow::anyhow!("serialising weights: {e}"))?;
    Ok(Weights { version: trainer.updates, bytes: bytes.into(), stopping, published_unix_micros: super::state::unix_micros() })
}

/// Episodes from the ingest queue, grouped by team size.
pub struct QueueSource {
    queue: mpsc::Receiver<Work>,
    shared: Arc<Shared>,
    weights: watch::Sender<Weights>,
    episodes_per_update: usize,
    pending: BTreeMap<usize, Vec<Rollout>>,
    seen_maps: BTreeMap<String, u64>,
    info: RunInfo,
}

impl RolloutSource for QueueSource {
    fn next_update(&mut self, _trainer: &Trainer) -> anyhow::Result<Option<UpdateSet>> {
        if self.shared.is_stopping() {
            return Ok(None);
        }
        while let Some(work) = self.queue.blocking_recv() {
            let accepted = match work {
                Work::Stop => return Ok(None),
                Work::Chunk(a) => a,
            };
            metrics::gauge!("mantm_queue_depth").set(self.shared.queue_depth() as f64);
            let agents = accepted.rollout.agents();
            tracing::trace!(version = accepted.version, agents, "episode queued for update");
            *self.seen_maps.entry(accepted.map.clone()).or_default() += 1;
            let group = self.pending.entry(agents).or_default();
            group.push(accepted.rollout);
            if group.len() >= self.episodes_per_update {
                return Ok(Some(UpdateSet { agents, rollouts: std::mem::take(group) }));
            }
            if self.shared.is_stopping() {
                return Ok(None);
            }
        }
        Ok(None)
    }

    fn updated(&mut self, trainer: &Trainer, stats: &UpdateStats, update_secs: f64) -> anyhow::Result<()> {
        self.weights.send_replace(publish(trainer, false)?);
        // Fault injection for the tests, compiled into debug builds only.
        #[cfg(debug_assertions)]
        if std::env::var_os("MANTM_TEST_PANIC_AFTER_UPDATE").is_some_and(|v| v.to_str().and_then(|v| v.parse().ok()) == Some(trainer.updates)) {
            panic!("MANTM_TEST_PANIC_AFTER_UPDATE: injected panic after update {}", trainer.updates);
        }
        self.shared.updates.store(trainer.updates, Ordering::Relaxed);
        metrics::histogram!("mantm_update_seconds").record(update_secs);
        metrics::gauge!("mantm_policy_version").set(trainer.updates as f64);
        metrics::gauge!("mantm_policy_loss").set(stats.policy_loss);
        metrics::gauge!("mantm_value_loss").set(stats.value_loss);
        metrics::gauge!("mantm_entropy").set(stats.entropy);
        metrics::gauge!("mantm_approx_kl").set(stats.approx_kl);
        tracing::info!(version = trainer.updates, samples = stats.samples, update_secs, entropy = stats.entropy, value_loss = stats.value_loss, "update published");
        Ok(())
    }

    fn info(&self, rows: &[Row]) -> RunInfo {
        let mut info = self.info.clone();
        info.plans = self.seen_maps.iter().map(|(m, n)| format!("{m} ({n} episodes)")).collect::<Vec<_>>().join(", ");
        info.agents = self.pending.keys().copied().chain(rows.iter().map(|r| r.agents)).collect::<BTreeSet<_>>().into_iter().collect();
        info
    }
}

/// Runs until a [`Work::Stop`], the queue closing or the shared stop flag; then checkpoints,
/// writes the report and publishes the last version marked `stopping`.
pub fn run(
    mut trainer: Trainer,
    env_steps: u64,
    queue: mpsc::Receiver<Work>,
    shared: Arc<Shared>,
    weights: watch::Sender<Weights>,
    settings: TrainingSettings,
    eval_spaces: Vec<Arc<PlanSpace>>,
) -> anyhow::Result<()> {
    let started = Instant::now();
    let mut folder = match &settings.run_dir {
        Some(dir) => Some(RunFolder::open(dir, &trainer.config, trainer.updates)?),
        None => None,
    };
    shared.updates.store(trainer.updates, Ordering::Relaxed);
    let schedule = Schedule {
        checkpoint_every: settings.checkpoint_every,
        keep_checkpoints: settings.keep_checkpoints,
        checkpoint_dir: shared.checkpoint_dir.clone(),
        eval_every: settings.eval_every,
        eval_episodes: settings.eval_episodes,
        eval_horizon: settings.eval_horizon,
        row_horizon: settings.info.horizon,
    };
    let mut source = QueueSource {
        queue,
        shared,
        weights,
        episodes_per_update: settings.episodes_per_update,
        pending: BTreeMap::new(),
        seen_maps: BTreeMap::new(),
        info: settings.info,
    };
    let done = training::run(&mut trainer, env_steps, started, &mut source, &schedule, folder.as_mut(), &eval_spaces)?;
    source.weights.send_replace(publish(&trainer, true)?);
    tracing::info!(version = trainer.updates, env_steps = done.env_steps, "training stopped");
    Ok(())
}
