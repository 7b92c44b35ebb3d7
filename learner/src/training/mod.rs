//! The one MAPPO training loop, for `mantm train --local` and the learner server alike: take a
//! batch of episodes of one team size from a [`RolloutSource`] (rayon rollouts in this process,
//! or the ingest queue), run one [`Trainer::update`], let the source publish, checkpoint and
//! evaluate on schedule, and record a row in the run folder; at the end, a last checkpoint,
//! the weights, curves and report.
//!
//! A failed checkpoint or run-folder write (disk full, read-only folder) is logged and counted
//! (`mantm_checkpoint_failures_total`, `mantm_run_folder_failures_total`); training goes on and
//! the previous checkpoint stays the latest. A failed update or evaluation stops the loop.

pub mod local;

use crate::greedy::{Evaluation, evaluate_drawing};
use crate::mappo::trainer::{Trainer, UpdateStats};
use crate::runlog::{Row, RunFolder, RunInfo};
use mantm_common::sim::PlanSpace;
use mantm_htp::rl::rollout::Rollout;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Warns when the wall-clock `budget` (`--minutes`) ended a run before its `max_updates`:
/// the run folder resumes, so the fix is a rerun with more minutes (`train --local` and the
/// distributed `train` both stop on whichever limit comes first).
pub fn warn_if_budget_cut(budget: Duration, updates: u64, max_updates: Option<u64>) {
    if let Some(max) = max_updates.filter(|&max| updates < max) {
        let minutes = budget.as_secs_f64() / 60.0;
        tracing::warn!("the {minutes} min budget (--minutes) ran out after {updates} of {max} updates; rerun with a larger --minutes to resume");
    }
}

/// The episodes of one update, all of one team size.
#[derive(Debug)]
pub struct UpdateSet {
    /// Team size of every episode.
    pub agents: usize,
    /// The episodes.
    pub rollouts: Vec<Rollout>,
}

/// Where the loop's episodes come from, and who hears of its updates.
pub trait RolloutSource {
    /// The next update's episodes, or `None` to stop (budget spent, queue closed, stop asked).
    fn next_update(&mut self, trainer: &Trainer) -> anyhow::Result<Option<UpdateSet>>;

    /// Right after each update, before its evaluation and row (the server publishes here).
    fn updated(&mut self, _trainer: &Trainer, _stats: &UpdateStats, _update_secs: f64) -> anyhow::Result<()> {
        Ok(())
    }

    /// After each update's row is recorded (progress display).
    fn recorded(&mut self, _row: &Row) {}

    /// After each greedy evaluation, with the picture of its first episode when the schedule
    /// asks for one (the server's dashboard shows it).
    fn evaluated(&mut self, _update: u64, _evaluation: &Evaluation, _picture: Option<Vec<u8>>) {}

    /// What the report says about the run whose rows (resumed ones included) are `rows`.
    fn info(&self, rows: &[Row]) -> RunInfo;
}

/// When the loop checkpoints and evaluates.
#[derive(Debug, Clone)]
pub struct Schedule {
    /// Trainer checkpoints (and the run folder's weights) every this many updates.
    pub checkpoint_every: u64,
    /// Trainer checkpoints kept.
    pub keep_checkpoints: usize,
    /// Where trainer checkpoints go.
    pub checkpoint_dir: PathBuf,
    /// Greedy evaluation on the fixed set every this many updates (0: never).
    pub eval_every: u64,
    /// Episodes in that set.
    pub eval_episodes: u64,
    /// Their length in env steps (0: each plan's own).
    pub eval_horizon: u32,
    /// The training episodes' length the rows record (0: per plan).
    pub row_horizon: u32,
    /// Draw the first episode of each greedy evaluation for [`RolloutSource::evaluated`].
    pub eval_picture: bool,
}

/// What a finished loop did.
#[derive(Debug, Clone, Copy)]
pub struct Outcome {
    /// Updates made by this loop.
    pub updates: u64,
    /// Env steps of the run in all (those it started with included).
    pub env_steps: u64,
    /// Wall time since `started`, seconds.
    pub wall_s: f64,
}

/// Runs the loop until `source` runs dry; `env_steps` is the run's count so far (a resumed or
/// warm-started run), `started` when this process's part of the run began (before a warm
/// start), `eval_spaces` the fixed evaluation plans.
pub fn run(
    trainer: &mut Trainer,
    mut env_steps: u64,
    started: Instant,
    source: &mut dyn RolloutSource,
    schedule: &Schedule,
    mut folder: Option<&mut RunFolder>,
    eval_spaces: &[Arc<PlanSpace>],
) -> anyhow::Result<Outcome> {
    let earlier_s = folder.as_ref().map_or(0.0, |f| f.earlier_s());
    let first_update = trainer.updates;
    let mut last_checkpoint = trainer.updates;
    while let Some(batch) = source.next_update(trainer)? {
        let update_start = Instant::now();
        let stats = trainer.update(&batch.rollouts)?;
        let update_secs = update_start.elapsed().as_secs_f64();
        env_steps += batch.rollouts.iter().map(|r| r.env_steps()).sum::<u64>();
        source.updated(trainer, &stats, update_secs)?;
        if trainer.updates - last_checkpoint >= schedule.checkpoint_every.max(1) {
            checkpoint(trainer, schedule, env_steps, folder.as_deref());
            last_checkpoint = trainer.updates;
        }
        let eval = if schedule.eval_every > 0 && trainer.updates % schedule.eval_every == 0 && !eval_spaces.is_empty() {
            let actor = trainer.inference_model().actor;
            let (evaluation, picture) = evaluate_drawing(&actor, eval_spaces, schedule.eval_episodes, schedule.eval_horizon, trainer.config.replan, schedule.eval_picture)?;
            source.evaluated(trainer.updates, &evaluation, picture);
            Some(evaluation)
        } else {
            None
        };
        let wall_s = earlier_s + started.elapsed().as_secs_f64();
        let row = Row::new(trainer.updates, env_steps, wall_s, batch.agents, &batch.rollouts, &stats, eval, schedule.row_horizon);
        source.recorded(&row);
        if let Some(f) = folder.as_deref_mut() {
            f.record(row);
        }
    }
    if trainer.updates > last_checkpoint || crate::mappo::checkpoint::kept_versions(&schedule.checkpoint_dir, trainer.run).is_empty() {
        checkpoint(trainer, schedule, env_steps, None);
    }
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(f) = folder {
        f.finish(trainer, &source.info(f.rows()), env_steps, earlier_s + wall_s);
    }
    Ok(Outcome { updates: trainer.updates - first_update, env_steps, wall_s })
}

/// Writes a trainer checkpoint (and the folder's weights); a failure is logged and counted.
fn checkpoint(trainer: &Trainer, schedule: &Schedule, env_steps: u64, folder: Option<&RunFolder>) {
    if let Some(f) = folder {
        f.save_weights(trainer);
    }
    match trainer.save_checkpoint(&schedule.checkpoint_dir, env_steps, schedule.keep_checkpoints) {
        Ok(dir) => tracing::info!(dir = %dir.display(), "checkpoint written"),
        Err(e) => {
            metrics::counter!("mantm_checkpoint_failures_total").increment(1);
            tracing::error!(error = format!("{e:#}"), "checkpoint not written; the previous one stays the latest");
        }
    }
}
