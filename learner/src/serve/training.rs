//! The training thread: takes accepted episodes from the ingest queue, runs a MAPPO update
//! whenever `episodes_per_update` episodes of one team size are waiting (updates never mix team
//! sizes, as in `train --local`), publishes each new version, checkpoints every few updates and
//! on stop, and keeps the run folder's CSV, curves and report.
//!
//! A failed checkpoint write (disk full, read-only folder) is logged and counted in
//! `mantm_checkpoint_failures_total`; training goes on and the previous checkpoint stays the
//! latest. A failed update stops the learner.

use super::state::{Shared, Weights, Work};
use crate::mappo::trainer::Trainer;
use crate::runlog::{CsvLog, Row, RunInfo, draw_curves, evaluate, write_report};
use mantm_common::htp::checkpoint;
use mantm_common::rl::rollout::Rollout;
use mantm_common::sim::PlanSpace;
use std::collections::BTreeMap;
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

/// Runs until a [`Work::Stop`], the queue closing or the shared stop flag; then checkpoints,
/// writes the report and publishes the last version marked `stopping`.
pub fn run(
    mut trainer: Trainer,
    mut env_steps: u64,
    mut queue: mpsc::Receiver<Work>,
    shared: Arc<Shared>,
    weights: watch::Sender<Weights>,
    settings: TrainingSettings,
    eval_spaces: Vec<Arc<PlanSpace>>,
) -> anyhow::Result<()> {
    let start = Instant::now();
    let checkpoints = shared.checkpoint_dir.clone();
    let (mut csv, mut rows) = match &settings.run_dir {
        Some(dir) => {
            std::fs::create_dir_all(dir)?;
            std::fs::write(dir.join("config.json"), serde_json::to_string_pretty(&trainer.config)?)?;
            let (csv, rows) = CsvLog::resume(&dir.join("metrics.csv"), trainer.updates)?;
            (Some(csv), rows)
        }
        None => (None, Vec::new()),
    };
    let earlier_s = rows.last().map_or(0.0, |r| r.wall_s);
    let mut pending: BTreeMap<usize, Vec<Rollout>> = BTreeMap::new();
    let mut seen_maps: BTreeMap<String, u64> = BTreeMap::new();
    let mut last_checkpoint = trainer.updates;
    shared.updates.store(trainer.updates, Ordering::Relaxed);
    while let Some(work) = queue.blocking_recv() {
        let accepted = match work {
            Work::Stop => break,
            Work::Chunk(a) => a,
        };
        metrics::gauge!("mantm_queue_depth").set(shared.queue_depth() as f64);
        let agents = accepted.rollout.decisions.first().map_or(0, |d| d.acting.len());
        tracing::trace!(version = accepted.version, agents, "episode queued for update");
        *seen_maps.entry(accepted.map.clone()).or_default() += 1;
        let group = pending.entry(agents).or_default();
        group.push(accepted.rollout);
        if group.len() < settings.episodes_per_update {
            if shared.is_stopping() {
                break;
            }
            continue;
        }
        let batch = std::mem::take(group);
        let started = Instant::now();
        let stats = trainer.update(&batch)?;
        let update_secs = started.elapsed().as_secs_f64();
        env_steps += batch.iter().map(|r| r.env_steps).sum::<u64>();
        weights.send_replace(publish(&trainer, false)?);
        shared.updates.store(trainer.updates, Ordering::Relaxed);
        metrics::histogram!("mantm_update_seconds").record(update_secs);
        metrics::gauge!("mantm_policy_version").set(trainer.updates as f64);
        metrics::gauge!("mantm_policy_loss").set(stats.policy_loss);
        metrics::gauge!("mantm_value_loss").set(stats.value_loss);
        metrics::gauge!("mantm_entropy").set(stats.entropy);
        metrics::gauge!("mantm_approx_kl").set(stats.approx_kl);
        tracing::info!(version = trainer.updates, agents, samples = stats.samples, update_secs, entropy = stats.entropy, value_loss = stats.value_loss, "update published");
        if trainer.updates - last_checkpoint >= settings.checkpoint_every.max(1) {
            save_checkpoint(&trainer, &checkpoints, env_steps, settings.keep_checkpoints);
            last_checkpoint = trainer.updates;
        }
        let eval = if settings.eval_every > 0 && trainer.updates % settings.eval_every == 0 && !eval_spaces.is_empty() {
            Some(evaluate(&trainer, &eval_spaces, settings.eval_episodes, settings.eval_horizon, 3)?)
        } else {
            None
        };
        let row = Row::new(trainer.updates, env_steps, earlier_s + start.elapsed().as_secs_f64(), agents, &batch, &stats, eval, settings.info.horizon);
        if let Some(csv) = csv.as_mut() {
            csv.write(&row)?;
        }
        rows.push(row);
        if shared.is_stopping() {
            break;
        }
    }
    if trainer.updates > last_checkpoint || crate::mappo::checkpoint::kept_versions(&checkpoints).is_empty() {
        save_checkpoint(&trainer, &checkpoints, env_steps, settings.keep_checkpoints);
    }
    if let Some(dir) = &settings.run_dir {
        checkpoint::save(&dir.join("htp.safetensors"), &trainer.inference_model(), &trainer.config.network)?;
        if !rows.is_empty() {
            draw_curves(&rows, &dir.join("curves.png"))?;
        }
        let mut info = settings.info.clone();
        info.plans = seen_maps.iter().map(|(m, n)| format!("{m} ({n} episodes)")).collect::<Vec<_>>().join(", ");
        info.agents = pending.keys().copied().chain(rows.iter().map(|r| r.agents)).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
        write_report(dir, &rows, &info, env_steps, earlier_s + start.elapsed().as_secs_f64())?;
    }
    weights.send_replace(publish(&trainer, true)?);
    tracing::info!(version = trainer.updates, env_steps, "training stopped");
    Ok(())
}

/// Writes a trainer checkpoint; a failure is logged and counted, and training goes on.
fn save_checkpoint(trainer: &Trainer, root: &std::path::Path, env_steps: u64, keep: usize) {
    match trainer.save_checkpoint(root, env_steps, keep) {
        Ok(dir) => tracing::info!(dir = %dir.display(), "checkpoint written"),
        Err(e) => {
            metrics::counter!("mantm_checkpoint_failures_total").increment(1);
            tracing::error!(error = format!("{e:#}"), "checkpoint not written; the previous one stays the latest");
        }
    }
}
