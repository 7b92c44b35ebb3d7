//! `mantm report`: the default job on a fresh machine. Runs seeded episodes of every planner on the chosen plans (all bundled plans by default) in parallel and writes a folder with
//! a Markdown report, a JSON file of every episode, and one rendered episode per plan.

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use mantm_common::episodes::{EpisodeOutcome, Summary};
use mantm_htp::registry::{NamedPolicy, policy_by_name as by_name, run_named};
use mantm_common::planners::{PLANNER_NAMES, Replan};
use mantm_common::policy::run_to_horizon;
use mantm_common::render::{Overlay, render_png};
use mantm_common::sim::{Env, EnvConfig, PlanSpace, default_horizon};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `mantm report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    #[command(flatten)]
    set: super::EpisodeSet,
    /// Planners and policies to compare (default: every planner); the first is rendered.
    #[arg(long, num_args = 1.., default_values_t = PLANNER_NAMES.iter().map(|s| s.to_string()).collect::<Vec<_>>())]
    planners: Vec<String>,
    /// Output folder.
    #[arg(long, default_value = "runs/report")]
    out: PathBuf,
}

/// Runs the batch and writes the report.
pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    let (spaces, specs) = args.set.prepare()?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let (agents, episodes, seed) = (args.set.agents, args.set.episodes, args.set.seed);
    let base = EnvConfig { n_agents: agents, ..EnvConfig::default() };
    for p in &args.planners {
        by_name(p, 0)?;
    }
    let bar = ProgressBar::new((specs.len() * args.planners.len()) as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes {elapsed}").unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut results: Vec<(&str, Vec<EpisodeOutcome>)> = Vec::new();
    for policy in &args.planners {
        let policy = policy.as_str();
        let named = NamedPolicy { name: policy, device: &burn::tensor::Device::flex(), replan: Replan::default() };
        let outcomes = run_named(&spaces, &specs, &named, base, None, &|_| bar.inc(1))?;
        results.push((policy, outcomes));
    }
    bar.finish_and_clear();
    let mut md = String::new();
    writeln!(md, "# mantm report\n")?;
    writeln!(md, "{} plans × {} episodes, N = {} agents, seeds {}..{}, horizon 300 (600 for plans ≥ 200 m²).\n", spaces.len(), episodes, agents, seed, seed + episodes)?;
    writeln!(md, "| policy | Steps ↓ | Coverage ↑ | Mutual Overlap ↓ |\n|---|---|---|---|")?;
    for (policy, outcomes) in &results {
        let s = Summary::of(outcomes);
        writeln!(
            md,
            "| {policy} | {:.1} ± {:.1} | {:.3} ± {:.3} | {:.3} ± {:.3} |",
            s.steps.mean, s.steps.ci95, s.coverage.mean, s.coverage.ci95, s.mutual_overlap.mean, s.mutual_overlap.ci95
        )?;
    }
    writeln!(md, "\n## Per plan (first policy: {})\n", args.planners[0])?;
    writeln!(md, "| plan | free m² | Steps | Coverage | Mutual Overlap | picture |\n|---|---|---|---|---|---|")?;
    for space in &spaces {
        let name = space.plan().name();
        let mine: Vec<EpisodeOutcome> = results[0].1.iter().filter(|o| o.map == name).cloned().collect();
        let s = Summary::of(&mine);
        let picture = format!("{name}.png");
        render_episode(space, &base, &args.planners[0], seed, &args.out.join(&picture))?;
        writeln!(
            md,
            "| {name} | {:.1} | {:.1} | {:.3} | {:.3} | ![]({picture}) |",
            space.plan().free_area_m2(),
            s.steps.mean,
            s.coverage.mean,
            s.mutual_overlap.mean
        )?;
    }
    std::fs::write(args.out.join("report.md"), md)?;
    let json = serde_json::json!({
        "agents": agents,
        "policies": results.iter().map(|(p, o)| serde_json::json!({"policy": p, "episodes": o, "summary": Summary::of(o)})).collect::<Vec<_>>(),
    });
    std::fs::write(args.out.join("episodes.json"), serde_json::to_string_pretty(&json)?)?;
    tracing::info!(out = %args.out.display(), plans = spaces.len(), "report written");
    Ok(())
}

fn render_episode(space: &Arc<PlanSpace>, base: &EnvConfig, policy_name: &str, seed: u64, out: &std::path::Path) -> anyhow::Result<()> {
    let cfg = EnvConfig { horizon: default_horizon(space.plan()), ..*base };
    let mut env = Env::new(space.clone(), cfg, seed)?;
    let mut policy = by_name(policy_name, seed)?;
    run_to_horizon(&mut env, policy.as_mut(), |_| {})?;
    let short: String = space.plan().name().chars().take(8).collect();
    render_png(&env, &format!("{short} · {policy_name}"), &Overlay::default(), out)?;
    Ok(())
}
