//! Local mode: a fixed batch of seeded episodes of one named policy, metrics printed as JSON.

use crate::args::Args;
use anyhow::Context;
use mantm_common::episodes::{EpisodeSpec, Summary};
use mantm_htp::registry::{NamedPolicy, run_named};
use mantm_common::floorplan::LoadOptions;
use mantm_common::floorplan::catalog::resolve_all;
use mantm_common::sim::{EnvConfig, PlanSpace};
use std::sync::Arc;
use std::time::Instant;

/// Runs `args.episodes` episodes and prints one JSON report.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(args.envs).build().context("building the env thread pool")?;
    let plans = resolve_all(&args.maps, &LoadOptions::default())?;
    let spaces: Vec<Arc<PlanSpace>> = plans.into_iter().map(|p| PlanSpace::new(p).map(Arc::new)).collect::<Result<_, _>>()?;
    let specs: Vec<EpisodeSpec> = (0..args.episodes).map(|k| EpisodeSpec { plan: k as usize % spaces.len(), seed: args.seed + k }).collect();
    let agents = args.agents[0];
    let base = EnvConfig { n_agents: agents, ..EnvConfig::default() };
    let start = Instant::now();
    let outcomes = pool.install(|| {
        let device = args.device.device();
        let policy = NamedPolicy { name: &args.policy, device: &device, replan: args.replan.rule };
        run_named(&spaces, &specs, &policy, base, args.horizon, &|o| {
            tracing::info!(map = %o.map, seed = o.seed, steps = o.metrics.steps, coverage = o.metrics.coverage, mutual_overlap = o.metrics.mutual_overlap, "episode done");
        })
    })?;
    let elapsed = start.elapsed().as_secs_f64();
    let agent_steps: f64 = outcomes.iter().map(|o| f64::from(o.horizon) * agents as f64).sum();
    let report = serde_json::json!({
        "policy": args.policy,
        "agents": agents,
        "envs": args.envs,
        "episodes": outcomes,
        "summary": Summary::of(&outcomes),
        "agent_steps_per_s": agent_steps / elapsed,
    });
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
