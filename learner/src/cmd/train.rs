//! `mantm train --local`: MAPPO training of the HTP in one process. Each update samples a batch
//! of episodes in parallel (rayon) with the current actor, runs one [`Trainer::update`], and
//! logs a CSV row; every few updates a fixed greedy evaluation set is run and the weights are
//! written atomically with a resumable trainer checkpoint (an existing run folder is resumed
//! unless `--fresh`). The run folder `runs/<name>/` ends with `metrics.csv`, `curves.png`,
//! `htp.safetensors`, `checkpoints/`, `config.json` and `report.md`.

use crate::mappo::config::TrainConfig;
use crate::mappo::trainer::{Trainer, UpdateStats};
use anyhow::Context;
use burn::tensor::Device;
use indicatif::{ProgressBar, ProgressStyle};
use mantm_common::floorplan::{LoadOptions, catalog};
use mantm_common::htp::{ActionMode, HtpPlanner, checkpoint};
use mantm_common::planners::Explorer;
use mantm_common::policy::run_to_horizon;
use mantm_common::rl::reward::RewardTerms;
use mantm_common::rl::rollout::{Rollout, rollout};
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Arguments of `mantm train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Train in this process (the distributed learner + actors mode is `mantm serve`).
    #[arg(long)]
    local: bool,
    /// Run name: results go to `<runs-dir>/<name>/`.
    #[arg(long, default_value = "local")]
    name: String,
    /// Folder of runs.
    #[arg(long, default_value = "runs")]
    runs_dir: PathBuf,
    /// Training config (YAML or JSON `TrainConfig`); defaults are the official settings.
    #[arg(long, env = "MANTM_CONFIG")]
    config: Option<PathBuf>,
    /// Training plans: files, folders, bundled ids, `bundled`, `proc:<seed>` (never `test/`).
    #[arg(long, num_args = 1.., default_values_t = ["bundled".to_string()])]
    maps: Vec<String>,
    /// Also train on this many procedural plans (`proc:1000..`).
    #[arg(long, default_value_t = 0)]
    procedural: u64,
    /// Agent counts, cycled one per update (a curriculum over team sizes).
    #[arg(long, value_delimiter = ',', default_values_t = [2usize, 3, 4])]
    agents: Vec<usize>,
    /// Episode length in env steps (0: the plan's default horizon).
    #[arg(long, default_value_t = 300)]
    horizon: u32,
    /// Episodes per update.
    #[arg(long, default_value_t = 4)]
    episodes_per_update: u64,
    /// Wall-clock budget, minutes.
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// Stop after this many updates (whichever of the two comes first).
    #[arg(long)]
    max_updates: Option<u64>,
    /// Greedy evaluation (and a weight file) every this many updates.
    #[arg(long, default_value_t = 5)]
    eval_every: u64,
    /// Episodes in the fixed evaluation set.
    #[arg(long, default_value_t = 4)]
    eval_episodes: u64,
    /// Start from these HTP weights (a safetensors file from an earlier run) instead of fresh ones.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Warm start: clone this planner's goal choices first (e.g. `coscan`), then run MAPPO.
    #[arg(long)]
    teacher: Option<String>,
    /// Teacher episodes for the warm start.
    #[arg(long, default_value_t = 32)]
    bc_episodes: u64,
    /// Passes over the teacher's decisions.
    #[arg(long, default_value_t = 8)]
    bc_epochs: usize,
    /// Start afresh even if the run folder holds a checkpoint (it is otherwise resumed).
    #[arg(long)]
    fresh: bool,
    /// Trainer checkpoints kept.
    #[arg(long, default_value_t = 3)]
    keep_checkpoints: usize,
    /// Seed of weights, episodes and minibatches.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// One CSV row.
#[derive(Debug, Clone, serde::Serialize)]
struct Row {
    update: u64,
    env_steps: u64,
    wall_s: f64,
    agents: usize,
    reward: f64,
    r_individual: f64,
    r_team: f64,
    r_bonus: f64,
    r_time: f64,
    r_proximity: f64,
    train_coverage: f64,
    train_steps: f64,
    eval_coverage: Option<f64>,
    eval_steps: Option<f64>,
    horizon: Option<u32>,
    policy_loss: f64,
    value_loss: f64,
    entropy: f64,
    approx_kl: f64,
    clip_fraction: f64,
}

fn load_config(path: Option<&Path>) -> anyhow::Result<TrainConfig> {
    let Some(path) = path else { return Ok(TrainConfig::default()) };
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let config: TrainConfig = serde_yaml::from_str(&text).with_context(|| format!("{}: not a training config", path.display()))?;
    config.network.validate().with_context(|| path.display().to_string())?;
    Ok(config)
}

/// Mean reward terms per agent over rollouts.
fn mean_terms(rollouts: &[Rollout]) -> RewardTerms {
    let mut total = RewardTerms::default();
    let mut agents = 0usize;
    for r in rollouts {
        for s in &r.samples {
            total.add(&s.terms);
        }
        agents += r.decisions.first().map_or(0, |d| d.acting.len());
    }
    let k = agents.max(1) as f64;
    RewardTerms {
        individual: total.individual / k,
        team: total.team / k,
        bonus: total.bonus / k,
        time: total.time / k,
        proximity: total.proximity / k,
    }
}

/// `agents` on `space` for `horizon` env steps, or the plan's default horizon when it is 0.
fn episode_config(space: &PlanSpace, agents: usize, horizon: u32) -> EnvConfig {
    let horizon = if horizon == 0 { mantm_common::sim::default_horizon(space.plan()) } else { horizon };
    EnvConfig { n_agents: agents, horizon, ..EnvConfig::default() }
}

/// Greedy episodes of the current actor on the fixed evaluation set: (mean Steps, mean Coverage).
fn evaluate(trainer: &Trainer, spaces: &[Arc<PlanSpace>], episodes: u64, horizon: u32, agents: usize) -> anyhow::Result<(f64, f64)> {
    let actor = trainer.inference_model().actor;
    let results: Vec<(f64, f64)> = (0..episodes)
        .into_par_iter()
        .map(|i| -> anyhow::Result<(f64, f64)> {
            let space = spaces[i as usize % spaces.len()].clone();
            let cfg = episode_config(&space, agents, horizon);
            let mut env = Env::new(space, cfg, 1_000_000 + i)?;
            let mut explorer = Explorer::new(Box::new(HtpPlanner::new(actor.clone(), Device::flex(), ActionMode::Greedy)));
            let m = run_to_horizon(&mut env, &mut explorer, |_| {})?;
            Ok((f64::from(m.steps), m.coverage))
        })
        .collect::<anyhow::Result<_>>()?;
    let n = results.len().max(1) as f64;
    Ok((results.iter().map(|r| r.0).sum::<f64>() / n, results.iter().map(|r| r.1).sum::<f64>() / n))
}

/// Runs local training.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.local, "only `mantm train --local` is available so far: the distributed learner and actors are not built yet");
    anyhow::ensure!(!args.agents.is_empty() && args.agents.iter().all(|&n| (1..=8).contains(&n)), "--agents takes counts in 1..=8");
    let config = load_config(args.config.as_deref())?;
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
    let mut csv = std::fs::OpenOptions::new().create(true).append(true).open(dir.join("metrics.csv"))?;
    let start = Instant::now();
    let budget = std::time::Duration::from_secs_f64(args.minutes * 60.0);
    let bar = ProgressBar::new(budget.as_secs()).with_style(
        ProgressStyle::with_template("{bar:30} {elapsed}/{len}s {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut rows: Vec<Row> = Vec::new();
    let mut header = update == 0;
    if let Some(teacher) = args.teacher.as_ref().filter(|_| update == 0) {
        mantm_common::planners::by_name(teacher, 0)?;
        let episodes: Vec<(Vec<mantm_common::htp::Decision>, mantm_common::metrics::EpisodeMetrics, u64)> = (0..args.bc_episodes)
            .into_par_iter()
            .map(|i| {
                let space = spaces[i as usize % spaces.len()].clone();
                let agents = args.agents[i as usize % args.agents.len()];
                let planner = mantm_common::planners::by_name(teacher, i).map_err(anyhow::Error::from)?;
                let cfg = episode_config(&space, agents, args.horizon);
                Ok(mantm_common::rl::rollout::teacher_episode(space, cfg, 2_000_000 + i, planner)?)
            })
            .collect::<anyhow::Result<_>>()?;
        env_steps += episodes.iter().map(|e| e.2).sum::<u64>();
        let decisions: Vec<_> = episodes.into_iter().flat_map(|(d, _, _)| d).collect();
        let (loss, accuracy) = trainer.imitate(&decisions, args.bc_epochs, 16)?;
        tracing::info!(teacher, decisions = decisions.len(), loss, accuracy, "behaviour cloning done");
        let (steps, coverage) = evaluate(&trainer, &spaces, args.eval_episodes, args.horizon, 3)?;
        tracing::info!(steps, coverage, "cloned policy, greedy evaluation");
        checkpoint::save(&dir.join("htp-cloned.safetensors"), &trainer.inference_model(), &config.network)?;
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
        let terms = mean_terms(&rollouts);
        let n = rollouts.len().max(1) as f64;
        let eval = if update % args.eval_every.max(1) == 0 {
            checkpoint::save(&dir.join("htp.safetensors"), &trainer.inference_model(), &config.network)?;
            trainer.save_checkpoint(&checkpoints, env_steps, args.keep_checkpoints)?;
            Some(evaluate(&trainer, &spaces, args.eval_episodes, args.horizon, 3)?)
        } else {
            None
        };
        let row = Row {
            update,
            env_steps,
            wall_s: start.elapsed().as_secs_f64(),
            agents,
            reward: terms.total(),
            r_individual: terms.individual,
            r_team: terms.team,
            r_bonus: terms.bonus,
            r_time: terms.time,
            r_proximity: terms.proximity,
            train_coverage: rollouts.iter().map(|r| r.metrics.coverage).sum::<f64>() / n,
            train_steps: rollouts.iter().map(|r| f64::from(r.metrics.steps)).sum::<f64>() / n,
            eval_coverage: eval.map(|e| e.1),
            eval_steps: eval.map(|e| e.0),
            horizon: (args.horizon > 0).then_some(args.horizon),
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            approx_kl: stats.approx_kl,
            clip_fraction: stats.clip_fraction,
        };
        write_row(&mut csv, &row, &mut header)?;
        tracing::info!(update, env_steps, reward = row.reward, entropy = row.entropy, value_loss = row.value_loss, "update");
        bar.set_position(start.elapsed().as_secs().min(budget.as_secs()));
        bar.set_message(format!("update {update} · {:.0} env steps/s · reward {:.3}", env_steps as f64 / start.elapsed().as_secs_f64(), row.reward));
        rows.push(row);
    }
    bar.finish_and_clear();
    checkpoint::save(&dir.join("htp.safetensors"), &trainer.inference_model(), &config.network)?;
    trainer.save_checkpoint(&checkpoints, env_steps, args.keep_checkpoints)?;
    draw_curves(&rows, &dir.join("curves.png"))?;
    write_report(&dir, &rows, &args, start.elapsed().as_secs_f64())?;
    println!("trained {update} updates, {env_steps} env steps in {:.0} s → {}", start.elapsed().as_secs_f64(), dir.display());
    Ok(())
}

fn write_row(csv: &mut std::fs::File, row: &Row, header: &mut bool) -> anyhow::Result<()> {
    let value = serde_json::to_value(row)?;
    let map = value.as_object().ok_or_else(|| anyhow::anyhow!("row is an object"))?;
    if *header {
        writeln!(csv, "{}", map.keys().cloned().collect::<Vec<_>>().join(","))?;
        *header = false;
    }
    let cells: Vec<String> = map.values().map(|v| if v.is_null() { String::new() } else { v.to_string() }).collect();
    writeln!(csv, "{}", cells.join(","))?;
    Ok(csv.flush()?)
}

/// Four panels: reward terms, evaluation Steps and Coverage, losses, entropy.
fn draw_curves(rows: &[Row], path: &Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    super::save_chart(path, (1200, 800), |root| {
        type Series = (&'static str, fn(&Row) -> Option<f64>);
        let panels: [(&str, Vec<Series>); 4] = [
            ("reward per agent-episode", vec![
                ("total", |r| Some(r.reward)),
                ("individual", |r| Some(r.r_individual)),
                ("team", |r| Some(r.r_team)),
                ("bonus", |r| Some(r.r_bonus)),
                ("time", |r| Some(r.r_time)),
                ("proximity", |r| Some(r.r_proximity)),
            ]),
            ("evaluation (greedy, N = 3): Steps ÷ horizon and Coverage", vec![
                ("Steps/horizon", |r| r.eval_steps.zip(r.horizon).map(|(s, h)| s / f64::from(h.max(1)))),
                ("Coverage", |r| r.eval_coverage),
                ("train Coverage", |r| Some(r.train_coverage)),
            ]),
            ("losses", vec![("policy", |r| Some(r.policy_loss)), ("value", |r| Some(r.value_loss))]),
            ("entropy and KL", vec![("entropy", |r| Some(r.entropy)), ("approx KL × 100", |r| Some(r.approx_kl * 100.0))]),
        ];
        for (area, (title, series)) in root.split_evenly((2, 2)).iter().zip(panels) {
            let points: Vec<Vec<(f64, f64)>> = series
                .iter()
                .map(|(_, f)| rows.iter().filter_map(|r| f(r).filter(|v| v.is_finite()).map(|v| (r.update as f64, v))).collect())
                .collect();
            let all = points.iter().flatten();
            let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
            let (lo, hi) = if lo.is_finite() { (lo.min(0.0), if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) };
            let x_max = rows.last().map_or(1.0, |r| r.update as f64).max(1.0);
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(0f64..x_max, lo..hi + (hi - lo) * 0.05)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            chart.configure_mesh().x_desc("update").label_style(("sans-serif", 12)).draw().map_err(|e| anyhow::anyhow!("{e}"))?;
            for (i, ((name, _), pts)) in series.iter().zip(points).enumerate() {
                let colour = mantm_common::render::AGENT_COLOURS[i % 8];
                chart
                    .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                    .map_err(|e| anyhow::anyhow!("{e}"))?
                    .label(*name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .draw()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        Ok(())
    })
}

fn write_report(dir: &Path, rows: &[Row], args: &TrainArgs, wall_s: f64) -> anyhow::Result<()> {
    let last_eval = rows.iter().rev().find(|r| r.eval_steps.is_some());
    let first = rows.first();
    let last = rows.last();
    let mut md = String::from("# mantm training run\n\n");
    md.push_str(&format!(
        "- run `{}`: {} updates, {} env steps, {:.0} s wall time, seed {}\n- plans: {} (+{} procedural), agents {:?}, horizon {}, {} episodes per update\n\n",
        args.name,
        rows.len(),
        last.map_or(0, |r| r.env_steps),
        wall_s,
        args.seed,
        args.maps.join(", "),
        args.procedural,
        args.agents,
        args.horizon,
        args.episodes_per_update
    ));
    if let (Some(f), Some(l)) = (first, last) {
        md.push_str(&format!("| | first update | last update |\n|---|---|---|\n| reward per agent | {:.3} | {:.3} |\n| train coverage | {:.3} | {:.3} |\n| entropy | {:.3} | {:.3} |\n\n", f.reward, l.reward, f.train_coverage, l.train_coverage, f.entropy, l.entropy));
    }
    if let Some(e) = last_eval {
        md.push_str(&format!(
            "Last greedy evaluation (update {}): Steps {:.1}, Coverage {:.3}.\n\n",
            e.update,
            e.eval_steps.unwrap_or(f64::NAN),
            e.eval_coverage.unwrap_or(f64::NAN)
        ));
    }
    md.push_str("![training curves](curves.png)\n\nFiles: `metrics.csv` (one row per update), `htp.safetensors` (weights), `config.json`.\n");
    std::fs::write(dir.join("report.md"), md)?;
    Ok(())
}
