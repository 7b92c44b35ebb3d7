//! `mantm-actor`: runs exploration episodes on K parallel envs (rayon) and reports each episode's
//! metrics as it finishes. This is the actor's env loop; streaming trajectories to a learner
//! over gRPC attaches to the same loop.

use anyhow::Context;
use clap::Parser;
use mantm_common::batch::{EpisodeSpec, Summary, run_batch};
use mantm_common::floorplan::LoadOptions;
use mantm_common::floorplan::catalog::resolve_all;
use mantm_common::sim::{EnvConfig, PlanSpace};
use std::sync::Arc;
use std::time::Instant;

/// Steps seeded exploration episodes in parallel and prints their metrics.
#[derive(Debug, Parser)]
#[command(name = "mantm-actor", version, about)]
struct Args {
    /// Plans: files, folders, bundled ids, `bundled` or `proc:<seed>` (default: all bundled).
    #[arg(long = "maps", num_args = 1.., env = "MANTM_MAPS", value_delimiter = ',')]
    maps: Vec<String>,
    /// Parallel envs (rayon worker threads).
    #[arg(long, default_value_t = 2, env = "MANTM_ENVS")]
    envs: usize,
    /// Episodes to run in total; plans are used round-robin.
    #[arg(long, default_value_t = 4)]
    episodes: u64,
    /// Agents per episode (1..=8).
    #[arg(long, default_value_t = 3)]
    agents: usize,
    /// Policy: `walker` or `random`.
    #[arg(long, default_value = "walker")]
    policy: String,
    /// Base seed; episode k uses seed + k.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Env steps per episode (default: 300, or 600 on plans ≥ 200 m²).
    #[arg(long)]
    horizon: Option<u32>,
    /// Log filter.
    #[arg(long, env = "MANTM_LOG", default_value = "info")]
    log: String,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_new(&args.log).unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")))
        .with_writer(std::io::stderr)
        .init();
    anyhow::ensure!(args.envs >= 1, "--envs must be at least 1");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.envs)
        .build()
        .context("building the env thread pool")?;
    let plans = resolve_all(&args.maps, &LoadOptions::default())?;
    let spaces: Vec<Arc<PlanSpace>> = plans
        .into_iter()
        .map(|p| PlanSpace::new(p).map(Arc::new))
        .collect::<Result<_, _>>()?;
    let specs: Vec<EpisodeSpec> = (0..args.episodes)
        .map(|k| EpisodeSpec { plan: k as usize % spaces.len(), seed: args.seed + k })
        .collect();
    let base = EnvConfig { n_agents: args.agents, ..EnvConfig::default() };
    let start = Instant::now();
    let outcomes = pool.install(|| {
        run_batch(&spaces, &specs, &args.policy, base, args.horizon, &|o| {
            tracing::info!(map = %o.map, seed = o.seed, steps = o.metrics.steps, coverage = o.metrics.coverage, mutual_overlap = o.metrics.mutual_overlap, "episode done");
        })
    })?;
    let elapsed = start.elapsed().as_secs_f64();
    let agent_steps: f64 = outcomes.iter().map(|o| f64::from(o.horizon) * args.agents as f64).sum();
    let report = serde_json::json!({
        "policy": args.policy,
        "agents": args.agents,
        "envs": args.envs,
        "episodes": outcomes,
        "summary": Summary::of(&outcomes),
        "agent_steps_per_s": agent_steps / elapsed,
    });
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
