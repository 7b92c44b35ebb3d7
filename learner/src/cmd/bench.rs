//! `mantm bench`: simulator throughput on this machine, single-threaded and across all cores.

use mantm_common::floorplan::{LoadOptions, bundled};
use mantm_common::policy::{BounceWalker, run_to_horizon};
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// Arguments of `mantm bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Episodes per measurement.
    #[arg(long, default_value_t = 8)]
    episodes: u64,
    /// Agents per episode.
    #[arg(long, default_value_t = 3)]
    agents: usize,
    /// Env steps per episode.
    #[arg(long, default_value_t = 300)]
    steps: u32,
}

fn run_episodes(spaces: &[Arc<PlanSpace>], args: &BenchArgs, parallel: bool) -> anyhow::Result<f64> {
    let cfg = EnvConfig { n_agents: args.agents, horizon: args.steps, ..EnvConfig::default() };
    let one = |seed: u64| -> anyhow::Result<()> {
        let space = spaces[seed as usize % spaces.len()].clone();
        let mut env = Env::new(space, cfg, seed)?;
        run_to_horizon(&mut env, &mut BounceWalker::new(seed), |_| {})?;
        Ok(())
    };
    let start = Instant::now();
    if parallel {
        (0..args.episodes).into_par_iter().try_for_each(one)?;
    } else {
        (0..args.episodes).try_for_each(one)?;
    }
    let agent_steps = args.episodes as f64 * f64::from(args.steps) * args.agents as f64;
    Ok(agent_steps / start.elapsed().as_secs_f64())
}

/// Prints agent-steps/s (sensing + mapping + metrics every step) on the bundled plans.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let spaces: Vec<Arc<PlanSpace>> = bundled::all(&LoadOptions::default())?
        .into_iter()
        .map(|p| PlanSpace::new(p).map(Arc::new))
        .collect::<Result<_, _>>()?;
    let single = run_episodes(&spaces, &args, false)?;
    let all = run_episodes(&spaces, &args, true)?;
    let threads = rayon::current_num_threads();
    println!("sim agent-steps/s, 1 thread: {single:.0}");
    println!("sim agent-steps/s, {threads} threads: {all:.0} ({:.0} per core)", all / threads as f64);
    Ok(())
}
