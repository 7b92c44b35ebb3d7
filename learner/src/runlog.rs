//! A training run's folder, shared by `mantm train --local` and the learner server:
//! `config.json`, `metrics.csv` (one row per update, through the `csv` crate, columns in
//! [`Row`]'s order), the same rows as TensorBoard scalars (`events.out.tfevents.*`),
//! `htp.safetensors`, `curves.png` and `report.md`.
//!
//! The folder is a record, not the training: a failed write (disk full, read-only folder) is
//! logged and counted in `mantm_run_folder_failures_total`, and training goes on (the rows stay
//! in memory, so the next successful report still covers them).

use crate::chart::draw_panels;
use crate::event_log::EventLog;
use crate::greedy::Evaluation;
use crate::mappo::config::TrainConfig;
use crate::mappo::trainer::{Trainer, UpdateStats};
use anyhow::Context;
use mantm_htp::checkpoint;
use mantm_htp::rl::reward::RewardTerms;
use mantm_htp::rl::rollout::Rollout;
use std::path::{Path, PathBuf};

/// One CSV row.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Row {
    /// Update number (the trainer's count after this update).
    pub update: u64,
    /// Env steps of the run so far.
    pub env_steps: u64,
    /// Wall time of the run so far, seconds.
    pub wall_s: f64,
    /// Team size of the update's episodes.
    pub agents: usize,
    /// Agent decisions trained on.
    pub samples: usize,
    /// Mean reward per agent-episode.
    pub reward: f64,
    /// Its individual coverage term.
    pub r_individual: f64,
    /// Its team coverage term.
    pub r_team: f64,
    /// Its coverage bonuses.
    pub r_bonus: f64,
    /// Its time penalty.
    pub r_time: f64,
    /// Its goal-proximity penalty.
    pub r_proximity: f64,
    /// Mean Coverage of the update's episodes.
    pub train_coverage: f64,
    /// Mean Steps of the update's episodes.
    pub train_steps: f64,
    /// Greedy evaluation Coverage, on updates that ran it.
    pub eval_coverage: Option<f64>,
    /// Greedy evaluation Steps, on updates that ran it.
    pub eval_steps: Option<f64>,
    /// Training episode length (none: each plan's own).
    pub horizon: Option<u32>,
    /// Clipped surrogate loss.
    pub policy_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Mean policy entropy.
    pub entropy: f64,
    /// k3 estimate of the KL to the acting policy.
    pub approx_kl: f64,
    /// Share of samples whose ratio was clipped.
    pub clip_fraction: f64,
    /// Mean horizon of the evaluation episodes (for the chart's Steps ÷ horizon); absent from
    /// files written before it was a column, whose charts fall back on `horizon`.
    #[serde(default)]
    pub eval_horizon: Option<f64>,
    /// Its MAANS overlap penalty (0 unless configured); last, and absent from older files.
    #[serde(default)]
    pub r_overlap: f64,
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
            train_coverage: rollouts.iter().map(|r| r.metrics().coverage).sum::<f64>() / n,
            train_steps: rollouts.iter().map(|r| f64::from(r.metrics().steps)).sum::<f64>() / n,
            eval_coverage: eval.map(|e| e.coverage),
            eval_steps: eval.map(|e| e.steps),
            horizon: (horizon > 0).then_some(horizon),
            policy_loss: stats.policy_loss,
            value_loss: stats.value_loss,
            entropy: stats.entropy,
            approx_kl: stats.approx_kl,
            clip_fraction: stats.clip_fraction,
            eval_horizon: eval.map(|e| e.horizon),
            r_overlap: terms.overlap,
        }
    }
}


/// Mean reward terms per agent over rollouts.
pub fn mean_terms(rollouts: &[Rollout]) -> RewardTerms {
    let mut total = RewardTerms::default();
    let mut agents = 0usize;
    for r in rollouts {
        for s in r.samples() {
            total.add(&s.terms);
        }
        agents += r.agents();
    }
    total.divided_by(agents.max(1) as f64)
}

/// `metrics.csv` of a run, appended to row by row.
pub struct CsvLog {
    writer: csv::Writer<std::fs::File>,
}

impl CsvLog {
    /// The rows of `path` up to update `updates`, for a run resumed there (none at 0 or when
    /// there is no file): rows after it were written after the last checkpoint, so the resumed
    /// run redoes them. Columns are read by name, so files of any column order resume. A row
    /// that does not parse is an error naming its line; a file that cannot be read is an error
    /// whose source is the `std::io::Error`.
    pub fn read_rows(path: &Path, updates: u64) -> anyhow::Result<Vec<Row>> {
        if updates == 0 {
            return Ok(Vec::new());
        }
        let text = match std::fs::read(path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        let mut rows = Vec::new();
        for record in csv::Reader::from_reader(text.as_slice()).deserialize::<Row>() {
            let row = record.map_err(|e| {
                let line = e.position().map_or(0, |p| p.line());
                anyhow::anyhow!("{} line {line}: {e}", path.display())
            })?;
            if row.update <= updates {
                rows.push(row);
            }
        }
        Ok(rows)
    }

    /// Rewrites `path` (atomically) with `rows` and opens it for appending.
    pub fn create(path: &Path, rows: &[Row]) -> anyhow::Result<Self> {
        let mut kept = csv::Writer::from_writer(Vec::new());
        for row in rows {
            kept.serialize(row)?;
        }
        let kept = kept.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
        checkpoint::write_atomic(path, &kept)?;
        let file = std::fs::OpenOptions::new().append(true).open(path).with_context(|| format!("opening {}", path.display()))?;
        Ok(Self { writer: csv::WriterBuilder::new().has_headers(rows.is_empty()).from_writer(file) })
    }

    /// Appends one row (the header first when the file is new).
    pub fn write(&mut self, row: &Row) -> anyhow::Result<()> {
        self.writer.serialize(row)?;
        Ok(self.writer.flush()?)
    }
}

/// A run's folder while it trains: its CSV and the rows so far.
pub struct RunFolder {
    dir: PathBuf,
    csv: Option<CsvLog>,
    events: Option<EventLog>,
    rows: Vec<Row>,
}

/// Logs and counts a failed run-folder write; training goes on.
fn failed(what: &str, dir: &Path, e: &anyhow::Error) {
    metrics::counter!("mantm_run_folder_failures_total").increment(1);
    tracing::error!(dir = %dir.display(), error = format!("{e:#}"), "{what} not written; training goes on");
}

impl RunFolder {
    /// Opens (creating it) the folder of a run that has made `updates` updates with `config`:
    /// writes `config.json` and resumes `metrics.csv`. A CSV that does not parse is an error
    /// (nothing was trained yet, and the file is left as it was); a failed write is not (the run
    /// then trains without a CSV).
    pub fn open(dir: &Path, config: &TrainConfig, updates: u64) -> anyhow::Result<Self> {
        if let Err(e) = std::fs::create_dir_all(dir) {
            failed("the run folder", dir, &e.into());
        }
        let config_json = serde_json::to_string_pretty(config)?;
        if let Err(e) = std::fs::write(dir.join("config.json"), config_json) {
            failed("config.json", dir, &e.into());
        }
        let path = dir.join("metrics.csv");
        let rows = match CsvLog::read_rows(&path, updates) {
            Ok(rows) => rows,
            // Unreadable: train on without a CSV rather than overwrite the rows it holds.
            Err(e) if e.downcast_ref::<std::io::Error>().is_some() => {
                failed("metrics.csv (unreadable)", dir, &e);
                return Ok(Self { dir: dir.to_path_buf(), csv: None, events: Self::event_log(dir), rows: Vec::new() });
            }
            Err(e) => return Err(e),
        };
        let csv = CsvLog::create(&path, &rows).map_err(|e| failed("metrics.csv", dir, &e)).ok();
        Ok(Self { dir: dir.to_path_buf(), csv, events: Self::event_log(dir), rows })
    }

    /// A new event file, or none when it cannot be created (logged and counted).
    fn event_log(dir: &Path) -> Option<EventLog> {
        EventLog::create(dir).map_err(|e| failed("the TensorBoard event file", dir, &e)).ok()
    }

    /// Every row of the run so far (resumed ones included).
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// Wall time of the rows before this process started, seconds (a resumed run continues it).
    pub fn earlier_s(&self) -> f64 {
        self.rows.last().map_or(0.0, |r| r.wall_s)
    }

    /// Appends an update's row.
    pub fn record(&mut self, row: Row) {
        if let Some(csv) = self.csv.as_mut()
            && let Err(e) = csv.write(&row)
        {
            failed("metrics.csv row", &self.dir, &e);
        }
        if let Some(events) = self.events.as_mut()
            && let Err(e) = events.write_row(&row, "update")
        {
            failed("TensorBoard event", &self.dir, &e);
        }
        self.rows.push(row);
    }

    /// Writes the current weights as `htp.safetensors`.
    pub fn save_weights(&self, trainer: &Trainer) {
        if let Err(e) = checkpoint::save(&self.dir.join("htp.safetensors"), &trainer.inference_model(), &trainer.config.network) {
            failed("htp.safetensors", &self.dir, &e.into());
        }
    }

    /// Writes the weights, `curves.png` (when there are rows) and `report.md`.
    pub fn finish(&self, trainer: &Trainer, info: &RunInfo, env_steps: u64, wall_s: f64) {
        self.save_weights(trainer);
        if !self.rows.is_empty()
            && let Err(e) = draw_curves(&self.rows, &self.dir.join("curves.png"))
        {
            failed("curves.png", &self.dir, &e);
        }
        if let Err(e) = write_report(&self.dir, &self.rows, info, env_steps, wall_s) {
            failed("report.md", &self.dir, &e);
        }
    }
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
            ("overlap", |r| Some(r.r_overlap)),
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
    use super::{Row, RunFolder};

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
            r_overlap: -0.125,
        }
    }

    /// A resumed run gets back the rows up to its checkpoint, drops the ones after it, and
    /// appends below them; a row that does not parse leaves the file untouched.
    #[test]
    fn resuming_keeps_the_rows_up_to_the_checkpoint_and_refuses_broken_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("metrics.csv");
        let config = crate::mappo::config::TrainConfig::default();
        let mut folder = RunFolder::open(dir.path(), &config, 0).expect("fresh");
        assert!(folder.rows().is_empty());
        for (u, eval) in [(1, None), (2, Some(180.0)), (3, None)] {
            folder.record(row(u, u as f64 * 10.0, eval));
        }
        drop(folder);
        let mut folder = RunFolder::open(dir.path(), &config, 2).expect("resumed");
        let rows = folder.rows();
        assert_eq!(rows.iter().map(|r| r.update).collect::<Vec<_>>(), [1, 2], "update 3 came after the checkpoint");
        assert_eq!((rows[1].eval_steps, rows[1].eval_horizon, rows[0].eval_steps), (Some(180.0), Some(300.0), None));
        assert_eq!(rows[1].r_overlap, -0.125, "the overlap column reads back");
        folder.record(row(3, 35.0, None));
        drop(folder);
        let text = std::fs::read_to_string(&path).expect("csv");
        assert_eq!(text.lines().count(), 4, "one header, three rows:\n{text}");
        assert_eq!(text.lines().filter(|l| l.starts_with("update,env_steps,wall_s,agents")).count(), 1, "one header:\n{text}");
        let broken = format!("{text}2,oops\n");
        std::fs::write(&path, &broken).expect("write");
        let err = RunFolder::open(dir.path(), &config, 3).err().expect("a broken row is refused");
        assert!(err.to_string().contains("line 5"), "{err}");
        assert_eq!(std::fs::read_to_string(&path).expect("csv"), broken, "the file is left as it was");
    }
}
