//! `mantm render`: one seeded episode to a PNG.

use mantm_common::floorplan::catalog::resolve_one;
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use mantm_common::floorplan::LoadOptions;
use mantm_common::planners::Explorer;
use mantm_common::policy::{ActionPolicy, run_to_horizon};
use mantm_htp::registry::{self, PlannerError, SHIPPED_HTP, policy_by_name as by_name};
use mantm_common::render::{Overlay, episode_title, render_png};
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `mantm render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// Plan: a file (HouseExpo .png/.json, ROS .yaml), a bundled id, `proc:<seed>` or `proc-office:<seed>`.
    #[arg(long, default_value = "06bc4317")]
    plan: String,
    /// Number of agents (1..=8).
    #[arg(long, default_value_t = 3)]
    agents: usize,
    /// Episode seed (spawn, noise and policy).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Env steps to run.
    #[arg(long, default_value_t = 300)]
    steps: u32,
    /// Planner (`htp`: the shipped weights, `htp:PATH`, `htp:fresh`; `ncm`, `ans-merge` and
    /// `maans` the same ways; `nearest`, `utility`, `coscan`, `voronoi`, `tf`, `random`) or map-free policy
    /// (`walker`, `random-actions`).
    #[arg(long, alias = "planner", default_value = SHIPPED_HTP)]
    policy: String,
    #[command(flatten)]
    replan: mantm_htp::registry::ReplanArgs,
    /// Output PNG.
    #[arg(long, default_value = "map.png")]
    out: PathBuf,
}

/// Runs the episode and writes the picture.
pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    let plan = resolve_one(&args.plan, &LoadOptions::default())?;
    let space = Arc::new(PlanSpace::new(plan)?);
    let cfg = EnvConfig {
        n_agents: args.agents,
        horizon: args.steps,
        ..EnvConfig::default()
    };
    let mut env = Env::new(space, cfg, args.seed)?;
    // Planners are driven directly so their goals and the frontiers can be drawn.
    let mut explorer = match registry::planner_by_name(&args.policy, args.seed) {
        Ok(p) => Some(Explorer::with_replan(p, args.replan.rule)),
        Err(PlannerError::Unknown(_)) => None,
        Err(e) => return Err(e.into()),
    };
    let mut walker = match explorer {
        Some(_) => None,
        None => Some(by_name(&args.policy, args.seed)?),
    };
    let policy: &mut dyn ActionPolicy = match (&mut explorer, &mut walker) {
        (Some(e), _) => e,
        (None, Some(w)) => w.as_mut(),
        (None, None) => anyhow::bail!("no policy"),
    };
    let bar = ProgressBar::new(u64::from(args.steps)).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let metrics = run_to_horizon(&mut env, policy, |e| {
        bar.set_position(u64::from(e.tracker().step()));
        bar.set_message(format!("coverage {:.1}%", e.tracker().coverage() * 100.0));
    })?;
    bar.finish_and_clear();
    let title = episode_title(&env, args.seed, &args.policy);
    let overlay = explorer.as_ref().map_or_else(Overlay::default, |e| Overlay::of_explorer(&env, e));
    render_png(&env, &title, &overlay, &args.out).with_context(|| format!("writing {}", args.out.display()))?;
    tracing::info!(
        out = %args.out.display(),
        steps = metrics.steps,
        coverage = metrics.coverage,
        mutual_overlap = metrics.mutual_overlap,
        fingerprint = format!("{:016x}", env.fingerprint()),
        "rendered episode"
    );
    Ok(())
}
