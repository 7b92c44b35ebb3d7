//! `mantm train`: MAPPO training of the HTP. Without `--local` it starts a learner server and
//! actor processes on this machine ([`super::launch`]). `--local` trains in one process, after
//! an optional warm start (`--teacher`: behaviour cloning, then `--dagger-rounds`, see
//! [`crate::mappo::warm_start`]), through the one training loop ([`crate::training`]) over
//! episodes sampled here ([`LocalSource`]). The run folder `runs/<name>/` ends with
//! `metrics.csv`, `curves.png` (when it made updates), `htp.safetensors`, `checkpoints/`,
//! `config.json` and `report.md`; an existing run folder is resumed unless `--fresh`; a warm
//! start adds `warm-start.csv`, `warm-start.png` and one weight file per round.

use super::train_args::TrainArgs;
use crate::mappo::config::TrainConfig;
use crate::mappo::trainer::Trainer;
use crate::runlog::RunFolder;
use crate::training::local::LocalSource;
use crate::training::{self, Schedule};
use mantm_common::floorplan::{LoadOptions, catalog};
use mantm_common::sim::PlanSpace;
use mantm_htp::checkpoint;
use std::sync::Arc;
use std::time::Instant;

/// Runs training: in this process with `--local`, else as a learner and actor processes.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    anyhow::ensure!(!args.agents.is_empty() && args.agents.iter().all(|&n| (1..=8).contains(&n)), "--agents takes counts in 1..=8");
    anyhow::ensure!(args.dagger_rounds == 0 || args.teacher.is_some(), "--dagger-rounds needs a --teacher to label the HTP's states");
    if !args.local {
        return super::launch::run(&args);
    }
    let config = TrainConfig::load_with(args.config.as_deref(), args.replan)?;
    let plans = catalog::resolve_all(&args.plan_names(), &LoadOptions::default())?;
    let spaces: Vec<Arc<PlanSpace>> = plans.into_iter().map(|p| PlanSpace::new(p).map(Arc::new)).collect::<Result<_, _>>()?;
    anyhow::ensure!(!spaces.is_empty(), "no training plans");
    let dir = args.runs_dir.join(&args.name);
    let checkpoints = dir.join("checkpoints");
    let device = args.device.device();
    let resumed = if args.fresh { None } else { Trainer::load_latest(&checkpoints, &device)? };
    let mut env_steps = 0u64;
    let mut trainer = match resumed {
        Some((t, steps)) => {
            anyhow::ensure!(t.config == config, "{}: the checkpoint was trained with another config (use --fresh or another --name)", checkpoints.display());
            tracing::info!(updates = t.updates, env_steps = steps, "resuming from checkpoint");
            env_steps = steps;
            t
        }
        None => match &args.init {
            Some(path) => {
                let (model, network) = checkpoint::load(path, &device.clone().autodiff())?;
                anyhow::ensure!(network == config.network, "{}: its network config differs from the training config", path.display());
                Trainer::with_model(model, config.clone(), args.seed, &device)
            }
            None => Trainer::new(config.clone(), args.seed, &device)?,
        },
    };
    let mut folder = RunFolder::open(&dir, &config, trainer.updates)?;
    let started = Instant::now();
    let mut source = LocalSource::new(args.local_config(), spaces.clone(), args.run_info(), started);
    if let Some(warm) = args.warm_start_config().filter(|_| trainer.updates == 0) {
        env_steps += crate::mappo::warm_start::run(&mut trainer, &warm, &spaces, &dir)?;
    }
    let schedule = Schedule {
        checkpoint_every: args.eval_every.max(1),
        keep_checkpoints: args.keep_checkpoints,
        checkpoint_dir: checkpoints,
        eval_every: args.eval_every.max(1),
        eval_episodes: args.eval_episodes,
        eval_horizon: args.horizon,
        row_horizon: args.horizon,
        eval_picture: false,
    };
    let done = training::run(&mut trainer, env_steps, started, &mut source, &schedule, Some(&mut folder), &spaces)?;
    println!("trained {} updates, {} env steps in {:.0} s → {}", trainer.updates, done.env_steps, done.wall_s, dir.display());
    Ok(())
}
