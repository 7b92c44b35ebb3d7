//! `mantm eval`: runs planners on the same seeded episodes (same spawns) in parallel and prints
//! the paper's table (mean and 95 % CI of Steps, Coverage, Mutual Overlap); `--json` writes every
//! episode, `--planner all` compares every baseline and the shipped HTP and draws a bar chart.

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use crate::chart::BarPanel;
use mantm_common::episodes::{EpisodeOutcome, Summary};
use mantm_common::planners::{PLANNER_NAMES, Replan};
use mantm_htp::registry::{NamedPolicy, SHIPPED_LEARNED, run_named};
use mantm_common::sim::EnvConfig;
use serde_json::json;
use std::path::{Path, PathBuf};

/// Arguments of `mantm eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Planner: nearest, utility, coscan, voronoi, tf, random, htp (the shipped weights), htp:PATH
    /// (HTP weights), htp:fresh (untrained HTP), ncm, ncm:PATH, ncm:fresh (the NCM baseline),
    /// ans-merge, ans-merge:PATH, ans-merge:fresh (the ANS-Merge baseline), maans, maans:PATH,
    /// maans:fresh (the MAANS baseline), walker, random-actions, or `all` (every baseline,
    /// `htp`, `ncm`, `ans-merge` and `maans`).
    #[arg(long, default_value = "all")]
    planner: String,
    #[command(flatten)]
    set: super::EpisodeSet,
    /// Env steps per episode (default: 300, or 600 on plans of 200 m² and more).
    #[arg(long)]
    horizon: Option<u32>,
    #[command(flatten)]
    replan: mantm_htp::registry::ReplanArgs,
    /// Write every episode and the summary as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Bar chart of the comparison (with `--planner all`; default `<json stem>.png` or `eval.png`).
    #[arg(long)]
    chart: Option<PathBuf>,
    /// burn backend of the HTP's forwards (one per decision, so the CPU is usually fastest).
    #[command(flatten)]
    device: mantm_htp::device::DeviceArgs,
}

/// One planner's results.
struct PlannerResult {
    name: String,
    outcomes: Vec<EpisodeOutcome>,
}

impl PlannerResult {
    fn to_json(&self, agents: usize, replan: Replan) -> serde_json::Value {
        let s = Summary::of(&self.outcomes);
        let horizon = self.outcomes.iter().map(|o| o.horizon).max().unwrap_or(0);
        json!({
            "planner": self.name,
            "agents": agents,
            "horizon": horizon,
            "replan": replan.name(),
            "episodes": self.outcomes.iter().map(|o| json!({
                "map": o.map, "seed": o.seed, "horizon": o.horizon, "steps": o.metrics.steps,
                "coverage": o.metrics.coverage, "mutual_overlap": o.metrics.mutual_overlap,
            })).collect::<Vec<_>>(),
            "summary": {
                "steps": {"mean": s.steps.mean, "ci95": s.steps.ci95},
                "coverage": {"mean": s.coverage.mean, "ci95": s.coverage.ci95},
                "mutual_overlap": {"mean": s.mutual_overlap.mean, "ci95": s.mutual_overlap.ci95},
            },
        })
    }
}

/// Runs the evaluation and reports it.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let names: Vec<String> = if args.planner == "all" {
        PLANNER_NAMES.iter().chain(&SHIPPED_LEARNED).map(|s| s.to_string()).collect()
    } else {
        vec![args.planner.clone()]
    };
    for n in &names {
        mantm_htp::registry::policy_by_name(n, 0)?;
    }
    let (spaces, specs) = args.set.prepare()?;
    let base = EnvConfig { n_agents: args.set.agents, ..EnvConfig::default() };
    base.validate()?;
    let bar = ProgressBar::new((specs.len() * names.len()) as u64).with_style(
        ProgressStyle::with_template("{msg:>8} {bar:40} {pos}/{len} episodes {elapsed}").unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let device = args.device.device();
    let mut results = Vec::new();
    for name in &names {
        bar.set_message(name.clone());
        let outcomes = run_named(&spaces, &specs, &NamedPolicy { name, device: &device, replan: args.replan.rule }, base, args.horizon, &|_| bar.inc(1))?;
        results.push(PlannerResult { name: name.clone(), outcomes });
    }
    bar.finish_and_clear();
    print_table(&results, args.set.agents, spaces.len(), args.set.episodes);
    let value = if names.len() == 1 {
        results[0].to_json(args.set.agents, args.replan.rule)
    } else {
        json!({"planners": results.iter().map(|r| r.to_json(args.set.agents, args.replan.rule)).collect::<Vec<_>>()})
    };
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&value)?).with_context(|| format!("writing {}", path.display()))?;
    }
    if names.len() > 1 {
        let chart = args.chart.clone().unwrap_or_else(|| match &args.json {
            Some(j) => j.with_extension("png"),
            None => PathBuf::from("eval.png"),
        });
        draw_chart(&results, &chart)?;
        tracing::info!(chart = %chart.display(), "comparison chart written");
    }
    Ok(())
}

fn print_table(results: &[PlannerResult], agents: usize, plans: usize, episodes: u64) {
    println!("N = {agents} agents, {plans} plans × {episodes} episodes");
    let mut horizons: Vec<u32> = results.iter().flat_map(|r| r.outcomes.iter().map(|o| o.horizon)).collect();
    horizons.sort_unstable();
    horizons.dedup();
    let mut groups: Vec<(String, Option<u32>)> = vec![("all plans".to_string(), None)];
    if horizons.len() > 1 {
        groups.extend(horizons.iter().map(|&h| (format!("plans with horizon {h}"), Some(h))));
    }
    for (title, horizon) in groups {
        println!("\n{title}");
        println!("{:<15} {:>18} {:>18} {:>18} {:>9}", "planner", "Steps ↓", "Coverage ↑", "Mutual Overlap ↓", "≥90 %");
        for r in results {
            let chosen: Vec<EpisodeOutcome> = r.outcomes.iter().filter(|o| horizon.is_none_or(|h| o.horizon == h)).cloned().collect();
            let s = Summary::of(&chosen);
            let reached = chosen.iter().filter(|o| o.metrics.reached_target).count();
            println!(
                "{:<15} {:>10.1} ± {:<5.1} {:>10.3} ± {:<5.3} {:>10.3} ± {:<5.3} {:>5}/{:<3}",
                r.name, s.steps.mean, s.steps.ci95, s.coverage.mean, s.coverage.ci95, s.mutual_overlap.mean, s.mutual_overlap.ci95, reached, chosen.len()
            );
        }
    }
}

/// The comparison chart: Steps, Coverage and Mutual Overlap per planner, mean ± 95 % CI.
fn draw_chart(results: &[PlannerResult], path: &Path) -> anyhow::Result<()> {
    let summaries: Vec<Summary> = results.iter().map(|r| Summary::of(&r.outcomes)).collect();
    let values = |get: fn(&Summary) -> (f64, f64)| summaries.iter().map(get).collect::<Vec<_>>();
    let labels: Vec<String> = results.iter().map(|r| r.name.clone()).collect();
    crate::chart::draw_bars(path, &labels, vec![
        BarPanel { title: "Steps (lower is better)", values: values(|s| (s.steps.mean, s.steps.ci95)), fixed_max: 0.0 },
        BarPanel { title: "Coverage (higher is better)", values: values(|s| (s.coverage.mean, s.coverage.ci95)), fixed_max: 1.0 },
        BarPanel { title: "Mutual Overlap (lower is better)", values: values(|s| (s.mutual_overlap.mean, s.mutual_overlap.ci95)), fixed_max: 1.0 },
    ])
}
