//! The training thread: the one training loop ([`crate::training`]) over a [`QueueSource`],
//! which takes accepted episodes from the ingest queue and hands over a batch whenever
//! `episodes_per_update` episodes of one team size are waiting (updates never mix team sizes,
//! as in `train --local`), and publishes each new version to every watcher. On stop the loop
//! closes the queue and trains on every episode it accepted (the partly filled groups too),
//! then checkpoints and writes the report; the last version is published marked `stopping`.

use super::state::{Accepted, Shared, Weights, Work};
use crate::greedy::Evaluation;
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
    Ok(Weights { version: trainer.updates, bytes: bytes.into(), stopping, published_unix_micros: crate::clock::unix_micros() })
}

/// Episodes from the ingest queue, grouped by team size.
pub struct QueueSource {
    queue: mpsc::Receiver<Work>,
    shared: Arc<Shared>,
    weights: watch::Sender<Weights>,
    episodes_per_update: usize,
    pending: BTreeMap<usize, Vec<Rollout>>,
    /// Stopping: the queue is closed and drained into `pending`.
    draining: bool,
    seen_maps: BTreeMap<String, u64>,
    info: RunInfo,
}

/// Distinct map names the report lists; episodes of further names count under [`OTHER_MAPS`]
/// (names come from clients, so they must not grow the table without bound).
const MAX_MAP_NAMES: usize = 256;
/// Where episodes of maps past [`MAX_MAP_NAMES`] are counted.
const OTHER_MAPS: &str = "(other maps)";

impl QueueSource {
    /// Files an accepted episode under its team size; a full group is the next update.
    fn file(&mut self, accepted: Accepted) -> Option<UpdateSet> {
        let agents = accepted.rollout.agents();
        tracing::trace!(version = accepted.version, agents, "episode queued for update");
        if self.seen_maps.len() < MAX_MAP_NAMES || self.seen_maps.contains_key(&accepted.map) {
            *self.seen_maps.entry(accepted.map).or_default() += 1;
        } else {
            *self.seen_maps.entry(OTHER_MAPS.to_string()).or_default() += 1;
        }
        // Its share of the queue's byte budget is given back here: pending groups are bounded
        // by `episodes_per_update` per team size.
        drop(accepted.memory);
        let group = self.pending.entry(agents).or_default();
        group.push(accepted.rollout);
        (group.len() >= self.episodes_per_update).then(|| UpdateSet { agents, rollouts: std::mem::take(group) })
    }

    /// Once stopping: closes the queue (later pushes are refused, so their actors resend to
    /// the next learner) and files what it still holds.
    fn close_and_drain(&mut self) {
        self.queue.close();
        while let Some(work) = self.queue.blocking_recv() {
            if let Work::Chunk(accepted) = work {
                // A full group waits in `pending` like the others.
                if let Some(set) = self.file(*accepted) {
                    self.pending.entry(set.agents).or_default().extend(set.rollouts);
                }
            }
        }
        let left: usize = self.pending.values().map(Vec::len).sum();
        tracing::info!(episodes = left, "stopping: training on the accepted episodes not trained on yet");
        self.draining = true;
    }
}

impl RolloutSource for QueueSource {
    fn next_update(&mut self, _trainer: &Trainer) -> anyhow::Result<Option<UpdateSet>> {
        if !self.draining {
            while !self.shared.is_stopping() {
                let Some(Work::Chunk(accepted)) = self.queue.blocking_recv() else { break };
                metrics::gauge!("mantm_queue_depth").set(self.shared.queue_depth() as f64);
                if let Some(set) = self.file(*accepted) {
                    return Ok(Some(set));
                }
            }
            self.close_and_drain();
        }
        // Every accepted episode is trained on before the final checkpoint: the rest of each
        // group, in updates of at most `episodes_per_update`.
        let Some(mut entry) = self.pending.first_entry() else { return Ok(None) };
        let agents = *entry.key();
        let group = entry.get_mut();
        let rest = group.split_off(group.len().saturating_sub(self.episodes_per_update));
        if group.is_empty() {
            entry.remove();
        }
        Ok(if rest.is_empty() { None } else { Some(UpdateSet { agents, rollouts: rest }) })
    }

    fn updated(&mut self, trainer: &Trainer, stats: &UpdateStats, update_secs: f64) -> anyhow::Result<()> {
        self.weights.send_replace(publish(trainer, false)?);
        // Fault injection for the tests, compiled into debug builds only.
        #[cfg(debug_assertions)]
        if std::env::var_os("MANTM_TEST_PANIC_AFTER_UPDATE").is_some_and(|v| v.to_str().and_then(|v| v.parse().ok()) == Some(trainer.updates)) {
            panic!("MANTM_TEST_PANIC_AFTER_UPDATE: injected panic after update {}", trainer.updates);
        }
        self.shared.updates.store(trainer.updates, Ordering::Relaxed);
        self.shared.counters.trained_transitions.fetch_add(stats.samples as u64, Ordering::Relaxed);
        metrics::counter!("mantm_trained_transitions_total").increment(stats.samples as u64);
        metrics::histogram!("mantm_update_seconds").record(update_secs);
        metrics::gauge!("mantm_policy_version").set(trainer.updates as f64);
        metrics::gauge!("mantm_policy_loss").set(stats.policy_loss);
        metrics::gauge!("mantm_value_loss").set(stats.value_loss);
        metrics::gauge!("mantm_entropy").set(stats.entropy);
        metrics::gauge!("mantm_approx_kl").set(stats.approx_kl);
        self.shared.board.published(trainer.updates, update_secs, stats.samples);
        tracing::info!(version = trainer.updates, samples = stats.samples, update_secs, entropy = stats.entropy, value_loss = stats.value_loss, "update published");
        Ok(())
    }

    fn recorded(&mut self, row: &Row) {
        metrics::gauge!("mantm_reward").set(row.reward);
        metrics::gauge!("mantm_train_coverage").set(row.train_coverage);
        self.shared.board.row(row);
    }

    fn evaluated(&mut self, update: u64, evaluation: &Evaluation, picture: Option<Vec<u8>>) {
        metrics::gauge!("mantm_eval_steps").set(evaluation.steps);
        metrics::gauge!("mantm_eval_coverage").set(evaluation.coverage);
        self.shared.board.greedy(update, *evaluation, picture);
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
        eval_picture: true,
    };
    let mut source = QueueSource {
        queue,
        shared,
        weights,
        episodes_per_update: settings.episodes_per_update,
        pending: BTreeMap::new(),
        draining: false,
        seen_maps: BTreeMap::new(),
        info: settings.info,
    };
    let done = training::run(&mut trainer, env_steps, started, &mut source, &schedule, folder.as_mut(), &eval_spaces)?;
    source.weights.send_replace(publish(&trainer, true)?);
    let c = &source.shared.counters;
    tracing::info!(
        version = trainer.updates,
        env_steps = done.env_steps,
        accepted_transitions = c.accepted_transitions.load(Ordering::Relaxed),
        trained_transitions = c.trained_transitions.load(Ordering::Relaxed),
        "training stopped"
    );
    Ok(())
}
