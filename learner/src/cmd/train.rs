//! `mantm train`: MAPPO training of the HTP. Without `--local` it starts a learner server and
//! actor processes on this machine ([`super::launch`]). `--local` trains in one process, after
//! an optional warm start (`--teacher`: behaviour cloning, then `--dagger-rounds`, see
//! [`super::warm_start`]). Each update samples a batch
//! of episodes in parallel (rayon) with the current actor, runs one [`Trainer::update`], and
//! logs a CSV row; every few updates a fixed greedy evaluation set is run and the weights are
//! written atomically with a resumable trainer checkpoint (an existing run folder is resumed
//! unless `--fresh`). The run folder `runs/<name>/` ends with `metrics.csv`, `curves.png` (when
//! it made updates), `htp.safetensors`, `checkpoints/`, `config.json` and `report.md`; a warm
//! start adds `warm-start.csv`, `warm-start.png` and one weight file per round.

use crate::mappo::config::TrainConfig;
use crate::mappo::trainer::{Trainer, UpdateStats};
use crate::runlog::{CsvLog, Row, RunInfo, draw_curves, episode_config, evaluate, write_report};
use anyhow::Context;
use burn::tensor::Device;
use indicatif::{ProgressBar, ProgressStyle};
use mantm_common::floorplan::{LoadOptions, catalog};
use mantm_common::htp::checkpoint;
use mantm_common::rl::rollout::{Rollout, rollout};
use mantm_common::sim::PlanSpace;
use rayon::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// Arguments of `mantm train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Train in this process (default: a learner server and `--actors` actor processes).
    #[arg(long)]
    pub local: bool,
    /// Actor processes to start (without `--local`).
    #[arg(long, default_value_t = 2)]
    pub actors: usize,
    /// Envs per actor process (without `--local`).
    #[arg(long, default_value_t = 1)]
    pub envs_per_actor: usize,
    /// Run name: results go to `<runs-dir>/<name>/`.
    #[arg(long, default_value = "run")]
    pub name: String,
    /// Folder of runs.
    #[arg(long, default_value = "runs")]
    pub runs_dir: PathBuf,
    /// Training config (YAML or JSON `TrainConfig`); defaults are the official settings.
    #[arg(long, env = "MANTM_CONFIG")]
    pub config: Option<PathBuf>,
    /// Training plans: files, folders, bundled ids, `bundled`, `proc:<seed>` (never `test/`).
    #[arg(long, num_args = 1.., default_values_t = ["bundled".to_string()])]
    pub maps: Vec<String>,
    /// Also train on this many procedural plans (`proc:1000..`).
    #[arg(long, default_value_t = 0)]
    pub procedural: u64,
    /// Agent counts, cycled one per update (a curriculum over team sizes).
    #[arg(long, value_delimiter = ',', default_values_t = [2usize, 3, 4])]
    pub agents: Vec<usize>,
    /// Episode length in env steps (0: the plan's default horizon).
    #[arg(long, default_value_t = 300)]
    pub horizon: u32,
    /// Episodes per update.
    #[arg(long, default_value_t = 4)]
    pub episodes_per_update: u64,
    /// Wall-clock budget, minutes.
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Stop after this many updates (whichever of the two comes first).
    #[arg(long)]
    pub max_updates: Option<u64>,
    /// Greedy evaluation (and a weight file) every this many updates.
    #[arg(long, default_value_t = 5)]
    pub eval_every: u64,
    /// Episodes in the fixed evaluation set.
    #[arg(long, default_value_t = 4)]
    pub eval_episodes: u64,
    /// Start from these HTP weights (a safetensors file, e.g. `models/htp.safetensors`) instead of fresh ones.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Warm start: clone this planner's goal choices first (e.g. `coscan`; see
    /// [`super::warm_start`]), then run MAPPO.
    #[arg(long)]
    pub teacher: Option<String>,
    /// Teacher episodes for the warm start.
    #[arg(long, default_value_t = 32)]
    pub bc_episodes: u64,
    /// Passes over the teacher's decisions.
    #[arg(long, default_value_t = 8)]
    pub bc_epochs: usize,
    /// DAgger rounds after cloning: the HTP drives, the teacher labels its states, and the actor
    /// is cloned again on all labels so far (with `--teacher`).
    #[arg(long, default_value_t = 0)]
    pub dagger_rounds: u64,
    /// Episodes per DAgger round.
    #[arg(long, default_value_t = 32)]
    pub dagger_episodes: u64,
    /// Passes over all labels so far after each DAgger round.
    #[arg(long, default_value_t = 2)]
    pub dagger_epochs: usize,
    /// Start afresh even if the run folder holds a checkpoint (it is otherwise resumed).
    #[arg(long)]
    pub fresh: bool,
    /// Trainer checkpoints kept.
    #[arg(long, default_value_t = 3)]
    pub keep_checkpoints: usize,
    /// Seed of weights, episodes and minibatches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}


/// Runs training: in this process with `--local`, else as a learner and actor processes.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    anyhow::ensure!(!args.agents.is_empty() && args.agents.iter().all(|&n| (1..=8).contains(&n)), "--agents takes counts in 1..=8");
    anyhow::ensure!(args.dagger_rounds == 0 || args.teacher.is_some(), "--dagger-rounds needs a --teacher to label the HTP's states");
    if !args.local {
        return super::launch::run(&args);
    }
    let config = TrainConfig::load(args.config.as_deref())?;
    let mut names = args.maps.clone();
    names.extend((0..args.procedural).map(|i| format!("proc:{}", 1000 + i)));
    let plans = catalog::resolve_all(&names, &LoadOptions::default())?;
    let spaces: Vec<Arc<PlanSpace>> = plans.into_iter().map(|p| PlanSpace::new(p).map(Arc::new)).collect::<Result<_, _>>()?;
    anyhow::ensure!(!spaces.is_empty(), "no training plans");
    let dir = args.runs_dir.join(&args.name);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    std::fs::write(dir.join("config.json"), serde_json::to_string_pretty(&config)?)?;
    let checkpoints = dir.join("checkpoints");
    let resumed = if args.fresh { None } else { Trainer::load_latest(&checkpoints)? };
    let mut env_steps = 0u64;
    let mut update = 0u64;
    let mut trainer = match resumed {
        Some((t, steps)) => {
            anyhow::ensure!(t.config == config, "{}: the checkpoint was trained with another config (use --fresh or another --name)", checkpoints.display());
            tracing::info!(updates = t.updates, env_steps = steps, "resuming from checkpoint");
            (env_steps, update) = (steps, t.updates);
            t
        }
        None => match &args.init {
            Some(path) => {
                let device = Device::flex().autodiff();
                let (model, network) = checkpoint::load(path, &device)?;
                anyhow::ensure!(network == config.network, "{}: its network config differs from the training config", path.display());
                Trainer::with_model(model, config.clone(), args.seed, device)
            }
            None => Trainer::new(config.clone(), args.seed)?,
        },
    };
    let (mut csv, mut rows) = CsvLog::resume(&dir.join("metrics.csv"), update)?;
    let earlier_s = rows.last().map_or(0.0, |r| r.wall_s);
    let start = Instant::now();
    let budget = std::time::Duration::from_secs_f64(args.minutes * 60.0);
    let bar = ProgressBar::new(budget.as_secs()).with_style(
        ProgressStyle::with_template("{bar:30} {elapsed}/{len}s {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    if let Some(teacher) = args.teacher.as_deref().filter(|_| update == 0) {
        env_steps += super::warm_start::run(&mut trainer, &args, teacher, &spaces, &dir)?;
    }
    while start.elapsed() < budget && args.max_updates.is_none_or(|m| update < m) {
        let agents = args.agents[(update as usize) % args.agents.len()];
        let actor = trainer.inference_model().actor;
        let rollouts: Vec<Rollout> = (0..args.episodes_per_update)
            .into_par_iter()
            .map(|i| {
                let k = update * args.episodes_per_update + i;
                let space = spaces[(k as usize) % spaces.len()].clone();
                let cfg = episode_config(&space, agents, args.horizon);
                rollout(space, cfg, args.seed.wrapping_mul(1_000_003).wrapping_add(k), actor.clone(), Device::flex(), &config.rewards)
            })
            .collect::<Result<_, _>>()?;
        env_steps += rollouts.iter().map(|r| r.env_steps).sum::<u64>();
        let stats: UpdateStats = trainer.update(&rollouts)?;
        update += 1;
        let eval = if update % args.eval_every.max(1) == 0 {
            checkpoint::save(&dir.join("htp.safetensors"), &trainer.inference_model(), &config.network)?;
            trainer.save_checkpoint(&checkpoints, env_steps, args.keep_checkpoints)?;
            Some(evaluate(&trainer, &spaces, args.eval_episodes, args.horizon, 3)?)
        } else {
            None
        };
        let row = Row::new(update, env_steps, earlier_s + start.elapsed().as_secs_f64(), agents, &rollouts, &stats, eval, args.horizon);
        csv.write(&row)?;
        tracing::info!(update, env_steps, reward = row.reward, entropy = row.entropy, value_loss = row.value_loss, "update");
        bar.set_position(start.elapsed().as_secs().min(budget.as_secs()));
        bar.set_message(format!("update {update} · {:.0} env steps/s · reward {:.3}", env_steps as f64 / start.elapsed().as_secs_f64(), row.reward));
        rows.push(row);
    }
    bar.finish_and_clear();
    checkpoint::save(&dir.join("htp.safetensors"), &trainer.inference_model(), &config.network)?;
    trainer.save_checkpoint(&checkpoints, env_steps, args.keep_checkpoints)?;
    if !rows.is_empty() {
        draw_curves(&rows, &dir.join("curves.png"))?;
    }
    let info = RunInfo {
        name: args.name.clone(),
        mode: "local".into(),
        seed: args.seed,
        plans: format!("{} (+{} procedural)", args.maps.join(", "), args.procedural),
        agents: args.agents.clone(),
        horizon: args.horizon,
        episodes_per_update: args.episodes_per_update,
    };
    write_report(&dir, &rows, &info, env_steps, earlier_s + start.elapsed().as_secs_f64())?;
    println!("trained {update} updates, {env_steps} env steps in {:.0} s → {}", start.elapsed().as_secs_f64(), dir.display());
    Ok(())
}

