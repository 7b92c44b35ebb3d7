//! A training run's folder, shared by `mantm train --local` and the learner server: one CSV row
//! per update, the greedy evaluation on a fixed set, the curves PNG and the Markdown report.

use crate::mappo::trainer::{Trainer, UpdateStats};
use anyhow::Context;
use burn::tensor::Device;
use mantm_common::htp::{ActionMode, HtpPlanner};
use mantm_common::planners::Explorer;
use mantm_common::policy::run_to_horizon;
use mantm_common::rl::reward::RewardTerms;
use mantm_common::rl::rollout::Rollout;
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;
use std::sync::Arc;

/// One CSV row.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Row {
    pub update: u64,
    pub env_steps: u64,
    pub wall_s: f64,
    pub agents: usize,
    pub samples: usize,
    pub reward: f64,
    pub r_individual: f64,
    pub r_team: f64,
    pub r_bonus: f64,
    pub r_time: f64,
    pub r_proximity: f64,
    pub train_coverage: f64,
    pub train_steps: f64,
    pub eval_coverage: Option<f64>,
    pub eval_steps: Option<f64>,
    pub horizon: Option<u32>,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    /// Mean horizon of the evaluation episodes (for the chart's Steps ÷ horizon); absent from
    /// files written before it was a column, whose charts fall back on `horizon`.
    #[serde(default)]
    pub eval_horizon: Option<f64>,
}


impl Row {
    /// The row of update `update` from its rollouts and statistics.
    #[allow(clippy::too_many_arguments)]
    pub fn new(update: u64, env_steps: u64, wall_s: f64, agents: usize, rollouts: &[Rollout], stats: &UpdateStats, eval: Option<Evaluation>, horizon: u32) -> Self {
        let terms = mean_terms(rollouts);
        let n = rollouts.len().max(1) as f64;
        Self {
            update,
            env_steps,
            wall_s,
            agents,
            samples: stats.samples,
            reward: terms.total(),
            r_individual: terms.individual,
            r_team: terms.team,
            r_bonus: terms.bonus,
            r_time: terms.time,
            r_proximity: terms.proximity,
            train_coverage: rollouts.iter().map(|r| r.metrics.coverage).sum::<f64>() / n,
            train_steps: rollouts.iter().map(|r| f64::from(r.metrics.steps)).sum::<f64>() / n,
            eval_coverage: eval.map(|e| e.coverage),
            eval_steps: eval.map(|e| e.steps),
            horizon: (horizon > 0).then_some(horizon),
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            approx_kl: stats.approx_kl,
            clip_fraction: stats.clip_fraction,
            eval_horizon: eval.map(|e| e.horizon),
        }
    }
}

/// Means over the greedy evaluation set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// Steps to 90 % coverage (the horizon when not reached).
    pub steps: f64,
    /// Coverage at the horizon.
    pub coverage: f64,
    /// Episode horizon (plans may have their own).
    pub horizon: f64,
}

/// `metrics.csv` of a run, appended to row by row.
pub struct CsvLog {
    file: std::fs::File,
    header: bool,
}

/// Mean reward terms per agent over rollouts.
pub fn mean_terms(rollouts: &[Rollout]) -> RewardTerms {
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
pub fn episode_config(space: &PlanSpace, agents: usize, horizon: u32) -> EnvConfig {
    let horizon = if horizon == 0 { mantm_common::sim::default_horizon(space.plan()) } else { horizon };
    EnvConfig { n_agents: agents, horizon, ..EnvConfig::default() }
}

/// Greedy episodes of the current actor on the fixed evaluation set, averaged.
pub fn evaluate(trainer: &Trainer, spaces: &[Arc<PlanSpace>], episodes: u64, horizon: u32, agents: usize) -> anyhow::Result<Evaluation> {
    let actor = trainer.inference_model().actor;
    let results: Vec<Evaluation> = (0..episodes)
        .into_par_iter()
        .map(|i| -> anyhow::Result<Evaluation> {
            let space = spaces[i as usize % spaces.len()].clone();
            let cfg = episode_config(&space, agents, horizon);
            let mut env = Env::new(space, cfg, 1_000_000 + i)?;
            let mut explorer = Explorer::new(Box::new(HtpPlanner::new(actor.clone(), Device::flex(), ActionMode::EVALUATION)));
            let m = run_to_horizon(&mut env, &mut explorer, |_| {})?;
            Ok(Evaluation { steps: f64::from(m.steps), coverage: m.coverage, horizon: f64::from(cfg.horizon) })
        })
        .collect::<anyhow::Result<_>>()?;
    let n = results.len().max(1) as f64;
    let mean = |f: fn(&Evaluation) -> f64| results.iter().map(f).sum::<f64>() / n;
    Ok(Evaluation { steps: mean(|e| e.steps), coverage: mean(|e| e.coverage), horizon: mean(|e| e.horizon) })
}

impl CsvLog {
    /// Opens `path` for a run that has made `updates` updates, returning the rows it already
    /// holds so curves and report cover the whole run. At 0 the file starts afresh; otherwise
    /// rows after `updates` (written after the last checkpoint, so the resumed run redoes them)
    /// are dropped. A row that does not parse is an error and leaves the file as it was.
    pub fn resume(path: &Path, updates: u64) -> anyhow::Result<(Self, Vec<Row>)> {
        let text = match std::fs::read_to_string(path) {
            Ok(text) if updates > 0 => text,
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e).with_context(|| format!("reading {}", path.display())),
            _ => String::new(),
        };
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().map(|h| h.split(',').collect()).unwrap_or_default();
        let mut rows = Vec::new();
        for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let cells: Vec<&str> = line.split(',').collect();
            anyhow::ensure!(cells.len() == header.len(), "{} line {}: {} cells under {} columns", path.display(), i + 2, cells.len(), header.len());
            let mut object = serde_json::Map::new();
            for (key, cell) in header.iter().zip(cells) {
                let value = if cell.is_empty() { serde_json::Value::Null } else { serde_json::from_str(cell).with_context(|| format!("{} line {}: `{key}` = `{cell}`", path.display(), i + 2))? };
                object.insert((*key).to_string(), value);
            }
            let row: Row = serde_json::from_value(serde_json::Value::Object(object)).with_context(|| format!("{} line {}", path.display(), i + 2))?;
            if row.update <= updates {
                rows.push(row);
            }
        }
        let mut kept = String::new();
        for (i, row) in rows.iter().enumerate() {
            kept.push_str(&row_text(row, i == 0)?);
        }
        mantm_common::htp::checkpoint::write_atomic(path, kept.as_bytes())?;
        let file = std::fs::OpenOptions::new().append(true).open(path).with_context(|| format!("opening {}", path.display()))?;
        Ok((Self { file, header: rows.is_empty() }, rows))
    }

    /// Appends one row.
    pub fn write(&mut self, row: &Row) -> anyhow::Result<()> {
        self.file.write_all(row_text(row, self.header)?.as_bytes())?;
        self.header = false;
        Ok(self.file.flush()?)
    }
}

/// `row` as a CSV line (columns in the order of its serialised keys), after the header line when
/// `header`.
fn row_text(row: &Row, header: bool) -> anyhow::Result<String> {
    let value = serde_json::to_value(row)?;
    let map = value.as_object().ok_or_else(|| anyhow::anyhow!("row is an object"))?;
    let mut text = String::new();
    if header {
        text.push_str(&map.keys().cloned().collect::<Vec<_>>().join(","));
        text.push('\n');
    }
    let cells: Vec<String> = map.values().map(|v| if v.is_null() { String::new() } else { v.to_string() }).collect();
    text.push_str(&cells.join(","));
    text.push('\n');
    Ok(text)
}

/// Four panels: reward terms, evaluation Steps and Coverage, losses, entropy.
pub fn draw_curves(rows: &[Row], path: &Path) -> anyhow::Result<()> {
    draw_panels(path, rows, ("update", |r| r.update as f64), (2, 2), vec![
        ("reward per agent-episode", vec![
            ("total", |r| Some(r.reward)),
            ("individual", |r| Some(r.r_individual)),
            ("team", |r| Some(r.r_team)),
            ("bonus", |r| Some(r.r_bonus)),
            ("time", |r| Some(r.r_time)),
            ("proximity", |r| Some(r.r_proximity)),
        ]),
        ("evaluation (greedy, N = 3): Steps ÷ horizon and Coverage", vec![
            ("Steps/horizon", |r| r.eval_steps.zip(r.eval_horizon.or(r.horizon.map(f64::from))).map(|(s, h)| s / h.max(1.0))),
            ("Coverage", |r| r.eval_coverage),
            ("train Coverage", |r| Some(r.train_coverage)),
        ]),
        ("losses", vec![("policy", |r| Some(r.policy_loss)), ("value", |r| Some(r.value_loss))]),
        ("entropy and KL", vec![("entropy", |r| Some(r.entropy)), ("approx KL × 100", |r| Some(r.approx_kl * 100.0))]),
    ])
}

/// One line of a chart panel: its legend and its value for a row (`None` where it has none).
pub type Series<R> = (&'static str, fn(&R) -> Option<f64>);

/// Draws `panels` (title and lines) as a `layout` = (rows, columns) grid of line charts of
/// `rows` against `x` (axis name and value) into a PNG, 400 px per panel row.
pub fn draw_panels<R>(path: &Path, rows: &[R], x: (&str, fn(&R) -> f64), layout: (usize, usize), panels: Vec<(&str, Vec<Series<R>>)>) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let (x_desc, x_of) = x;
    crate::cmd::save_chart(path, (1200, 400 * layout.0 as u32), |root| {
        for (area, (title, series)) in root.split_evenly(layout).iter().zip(panels) {
            let points: Vec<Vec<(f64, f64)>> = series
                .iter()
                .map(|(_, f)| rows.iter().filter_map(|r| f(r).filter(|v| v.is_finite()).map(|v| (x_of(r), v))).collect())
                .collect();
            let all = points.iter().flatten();
            let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
            let (lo, hi) = if lo.is_finite() { (lo.min(0.0), if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) };
            let x_max = rows.last().map_or(1.0, x_of).max(1.0);
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(0f64..x_max, lo..hi + (hi - lo) * 0.05)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            chart.configure_mesh().x_desc(x_desc).label_style(("sans-serif", 12)).draw().map_err(|e| anyhow::anyhow!("{e}"))?;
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

/// What a run report says about how the run was set up.
#[derive(Debug, Clone)]
pub struct RunInfo {
    /// Run name.
    pub name: String,
    /// How it ran (`local`, or the learner and its actors).
    pub mode: String,
    /// Seed.
    pub seed: u64,
    /// Training plans as given.
    pub plans: String,
    /// Agent counts.
    pub agents: Vec<usize>,
    /// Episode length (0: per plan).
    pub horizon: u32,
    /// Episodes per update.
    pub episodes_per_update: u64,
}

/// Writes `report.md` in `dir` from the rows of the run and its `env_steps` (warm start
/// included), linking the warm start's rounds when the run had one.
pub fn write_report(dir: &Path, rows: &[Row], info: &RunInfo, env_steps: u64, wall_s: f64) -> anyhow::Result<()> {
    let last_eval = rows.iter().rev().find(|r| r.eval_steps.is_some());
    let first = rows.first();
    let last = rows.last();
    let mut md = String::from("# mantm training run\n\n");
    md.push_str(&format!(
        "- run `{}` ({}): {} updates, {} env steps, {:.0} s wall time, seed {}\n- plans: {}, agents {:?}, horizon {}, {} episodes per update\n\n",
        info.name,
        info.mode,
        rows.len(),
        env_steps,
        wall_s,
        info.seed,
        info.plans,
        info.agents,
        info.horizon,
        info.episodes_per_update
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
    if dir.join("warm-start.csv").exists() {
        md.push_str("Warm start (behaviour cloning, then DAgger rounds): `warm-start.csv`, one weight file per round.\n\n![warm start](warm-start.png)\n\n");
    }
    if !rows.is_empty() {
        md.push_str("![training curves](curves.png)\n\n");
    }
    md.push_str("Files: `metrics.csv` (one row per update), `htp.safetensors` (weights), `config.json`.\n");
    std::fs::write(dir.join("report.md"), md)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{CsvLog, Row};

    fn row(update: u64, wall_s: f64, eval_steps: Option<f64>) -> Row {
        Row {
            update,
            env_steps: update * 100,
            wall_s,
            agents: 2,
            samples: 10,
            reward: 1.5,
            r_individual: 0.5,
            r_team: 1.0,
            r_bonus: 0.25,
            r_time: -0.25,
            r_proximity: 0.0,
            train_coverage: 0.9,
            train_steps: 120.0,
            eval_coverage: eval_steps.map(|_| 0.95),
            eval_steps,
            horizon: Some(300),
            policy_loss: -0.01,
            value_loss: 0.1,
            entropy: 1.2,
            approx_kl: 0.01,
            clip_fraction: 0.1,
            eval_horizon: eval_steps.map(|_| 300.0),
        }
    }

    /// A resumed run gets back the rows up to its checkpoint, drops the ones after it, and
    /// appends below them; a row that does not parse leaves the file untouched.
    #[test]
    fn resuming_keeps_the_rows_up_to_the_checkpoint_and_refuses_broken_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("metrics.csv");
        let (mut log, rows) = CsvLog::resume(&path, 0).expect("fresh");
        assert!(rows.is_empty());
        for (u, eval) in [(1, None), (2, Some(180.0)), (3, None)] {
            log.write(&row(u, u as f64 * 10.0, eval)).expect("row");
        }
        drop(log);
        let (mut log, rows) = CsvLog::resume(&path, 2).expect("resumed");
        assert_eq!(rows.iter().map(|r| r.update).collect::<Vec<_>>(), [1, 2], "update 3 came after the checkpoint");
        assert_eq!((rows[1].eval_steps, rows[1].eval_horizon, rows[0].eval_steps), (Some(180.0), Some(300.0), None));
        log.write(&row(3, 35.0, None)).expect("row");
        drop(log);
        let text = std::fs::read_to_string(&path).expect("csv");
        assert_eq!(text.lines().count(), 4, "one header, three rows:\n{text}");
        assert_eq!(text.lines().filter(|l| l.starts_with("agents")).count(), 1, "one header:\n{text}");
        let broken = format!("{text}2,oops\n");
        std::fs::write(&path, &broken).expect("write");
        let err = CsvLog::resume(&path, 3).err().expect("a broken row is refused");
        assert!(err.to_string().contains("line 5"), "{err}");
        assert_eq!(std::fs::read_to_string(&path).expect("csv"), broken, "the file is left as it was");
    }
}
