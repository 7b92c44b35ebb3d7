//! The warm start of `mantm train --local --teacher P` ([`WarmStartConfig`]): behaviour cloning of the teacher's goal
//! choices on the teacher's own episodes, then DAgger rounds (Ross et al. 2011): the current
//! HTP drives (evaluation decoding), the teacher labels every decision on the HTP's own states,
//! the labels join the data set and the actor is cloned again on all of it. Cloning alone only
//! sees the teacher's states, so the clone's own mistakes lead it where it has no labels.

use super::trainer::Trainer;
use crate::chart::draw_panels;
use crate::greedy::{Evaluation, episode_config, evaluate};
use anyhow::Context;
use burn::tensor::Device;
use mantm_htp::{ActionMode, Decision, checkpoint};
use mantm_common::metrics::EpisodeMetrics;
use mantm_common::planners::Replan;
use mantm_htp::registry::planner_by_name;
use mantm_htp::config::Architecture;
use mantm_htp::rl::rollout::{student_episode, teacher_episode};
use mantm_common::sim::PlanSpace;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

/// Observations per behaviour-cloning step.
const MINIBATCH: usize = 16;
/// Seeds of the teacher's episodes start here (apart from training and evaluation seeds).
const TEACHER_SEED: u64 = 2_000_000;
/// Seeds of DAgger round `r` start at `DAGGER_SEED + r · DAGGER_ROUND_SEEDS`.
const DAGGER_SEED: u64 = 3_000_000;
/// Seeds set aside per DAgger round.
const DAGGER_ROUND_SEEDS: u64 = 10_000;
/// Bit at which the run's `--seed` enters the warm start's episode seeds, so runs with
/// different seeds clone on different episodes and their ranges never meet.
const RUN_SEED_SHIFT: u32 = 32;

/// Seed of warm-start episode `offset` past `base` in a run with seed `run_seed` (wrapping):
/// `--seed 0` keeps the seeds the shipped weights were cloned with.
fn episode_seed(base: u64, run_seed: u64, offset: u64) -> u64 {
    base.wrapping_add(run_seed.wrapping_shl(RUN_SEED_SHIFT)).wrapping_add(offset)
}

/// What a warm start clones and for how long.
#[derive(Debug, Clone)]
pub struct WarmStartConfig {
    /// The teacher planner's name (any of the registry's).
    pub teacher: String,
    /// Teacher episodes to clone.
    pub bc_episodes: u64,
    /// Passes over the teacher's decisions.
    pub bc_epochs: usize,
    /// DAgger rounds after cloning.
    pub dagger_rounds: u64,
    /// Episodes per DAgger round.
    pub dagger_episodes: u64,
    /// Passes over all labels so far after each DAgger round.
    pub dagger_epochs: usize,
    /// Agent counts, cycled per episode.
    pub agents: Vec<usize>,
    /// Episode length in env steps (0: each plan's own).
    pub horizon: u32,
    /// Episodes of the greedy evaluation after each round.
    pub eval_episodes: u64,
    /// The run's seed.
    pub seed: u64,
}

/// One labelled episode: decisions, metrics, env steps.
type Labelled = (Vec<Decision>, EpisodeMetrics, u64);

/// What one round did: the episodes it added (the teacher's in round 0, the HTP's after), the
/// fit on all labels so far and the greedy evaluation set afterwards.
#[derive(Debug, Clone, Copy)]
struct Round {
    round: u64,
    decisions: usize,
    episode_steps: f64,
    episode_coverage: f64,
    loss: f64,
    accuracy: f64,
    eval_steps: f64,
    eval_coverage: f64,
}

impl Round {
    const CSV_HEADER: &'static str = "round,decisions,episode_steps,episode_coverage,loss,accuracy,eval_steps,eval_coverage";
}

/// Runs the warm start into `trainer`, writing `htp-cloned.safetensors`, one
/// `htp-dagger-<round>.safetensors` per round, `warm-start.csv` and `warm-start.png` into
/// `dir`; returns the env steps it took.
pub fn run(trainer: &mut Trainer, args: &WarmStartConfig, spaces: &[Arc<PlanSpace>], dir: &Path) -> anyhow::Result<u64> {
    let teacher = args.teacher.as_str();
    planner_by_name(teacher, 0)?;
    let network = trainer.config.network.clone();
    let mut rounds: Vec<Round> = Vec::new();
    let mut env_steps = 0;
    let mut data: Vec<Decision> = Vec::new();
    for round in 0..=args.dagger_rounds {
        let (episodes, count) = if round == 0 { (teacher_episodes(args, teacher, spaces, network.architecture, trainer.config.replan)?, args.bc_episodes) } else { (student_episodes(trainer, args, teacher, spaces, round)?, args.dagger_episodes) };
        if count == 0 {
            continue;
        }
        env_steps += episodes.iter().map(|e| e.2).sum::<u64>();
        let n = episodes.len().max(1) as f64;
        let episode_steps = episodes.iter().map(|e| f64::from(e.1.steps)).sum::<f64>() / n;
        let episode_coverage = episodes.iter().map(|e| e.1.coverage).sum::<f64>() / n;
        data.extend(episodes.into_iter().flat_map(|e| e.0));
        let epochs = if round == 0 { args.bc_epochs } else { args.dagger_epochs };
        let (loss, accuracy) = trainer.imitate(&data, epochs, MINIBATCH)?;
        let Evaluation { steps: eval_steps, coverage: eval_coverage, .. } = evaluate(&trainer.inference_model().actor, spaces, args.eval_episodes, args.horizon, trainer.config.replan)?;
        tracing::info!(teacher, round, decisions = data.len(), episode_steps, loss, accuracy, eval_steps, eval_coverage, "warm-start round");
        rounds.push(Round { round, decisions: data.len(), episode_steps, episode_coverage, loss, accuracy, eval_steps, eval_coverage });
        let name = if round == 0 { "htp-cloned.safetensors".to_string() } else { format!("htp-dagger-{round}.safetensors") };
        checkpoint::save(&dir.join(name), &trainer.inference_model(), &network)?;
        write_rounds(dir, &rounds)?;
    }
    Ok(env_steps)
}

/// `warm-start.csv` and `warm-start.png`: Steps of each round's episodes and of the evaluation
/// set, and the fit (loss, label accuracy).
fn write_rounds(dir: &Path, rounds: &[Round]) -> anyhow::Result<()> {
    let mut csv = format!("{}\n", Round::CSV_HEADER);
    for r in rounds {
        writeln!(csv, "{},{},{:.2},{:.4},{:.5},{:.4},{:.4},{:.4}", r.round, r.decisions, r.episode_steps, r.episode_coverage, r.loss, r.accuracy, r.eval_steps, r.eval_coverage)?;
    }
    let path = dir.join("warm-start.csv");
    std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
    draw_panels(&dir.join("warm-start.png"), rounds, ("round (0: the teacher's episodes)", |r| r.round as f64), (1, 2), vec![
        ("Steps to 90 % coverage", vec![("the round's episodes", |r| Some(r.episode_steps)), ("evaluation set (greedy, N = 3)", |r| Some(r.eval_steps))]),
        ("imitation of all labels so far", vec![("loss", |r| Some(r.loss)), ("label accuracy", |r| Some(r.accuracy))]),
    ])
}

/// The teacher's own episodes (behaviour cloning data) under the run's replan rule, team sizes
/// and plans cycled.
fn teacher_episodes(args: &WarmStartConfig, teacher: &str, spaces: &[Arc<PlanSpace>], architecture: Architecture, replan: Replan) -> anyhow::Result<Vec<Labelled>> {
    (0..args.bc_episodes)
        .into_par_iter()
        .map(|i| {
            let space = spaces[i as usize % spaces.len()].clone();
            let cfg = episode_config(&space, args.agents[i as usize % args.agents.len()], args.horizon);
            let planner = planner_by_name(teacher, episode_seed(0, args.seed, i))?;
            Ok(teacher_episode(space, cfg, episode_seed(TEACHER_SEED, args.seed, i), replan, planner, architecture)?)
        })
        .collect()
}

/// Round `round`'s episodes driven by the current actor under the run's replan rule and
/// labelled by the teacher.
fn student_episodes(trainer: &Trainer, args: &WarmStartConfig, teacher: &str, spaces: &[Arc<PlanSpace>], round: u64) -> anyhow::Result<Vec<Labelled>> {
    let (actor, replan) = (trainer.inference_model().actor, trainer.config.replan);
    (0..args.dagger_episodes)
        .into_par_iter()
        .map(|i| {
            let k = round * args.dagger_episodes + i;
            let space = spaces[k as usize % spaces.len()].clone();
            let cfg = episode_config(&space, args.agents[k as usize % args.agents.len()], args.horizon);
            let student = (actor.clone(), Device::flex(), ActionMode::EVALUATION);
            let seed = episode_seed(DAGGER_SEED, args.seed, round * DAGGER_ROUND_SEEDS + i);
            Ok(student_episode(space, cfg, seed, replan, student, planner_by_name(teacher, seed)?)?)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::{DAGGER_ROUND_SEEDS, DAGGER_SEED, TEACHER_SEED, episode_seed};

    #[test]
    fn the_run_seed_moves_the_warm_start_episodes() {
        assert_eq!(episode_seed(TEACHER_SEED, 0, 7), TEACHER_SEED + 7, "--seed 0 keeps the seeds of the shipped warm start");
        assert_ne!(episode_seed(TEACHER_SEED, 1, 7), episode_seed(TEACHER_SEED, 0, 7));
        // Seed 1's teacher episodes lie past every DAgger seed of seed 0 (rounds 0..100).
        assert!(episode_seed(TEACHER_SEED, 1, 0) > episode_seed(DAGGER_SEED, 0, 100 * DAGGER_ROUND_SEEDS));
        assert_eq!(episode_seed(TEACHER_SEED, u64::MAX, 0), TEACHER_SEED.wrapping_add(u64::MAX << 32), "wraps, never panics");
    }
}
