//! The flags of `mantm train`, apart from what runs them so that the local loop
//! ([`super::train`]) and the launcher ([`super::launch`]) both read them from below; and their
//! translation into the loop's config structs.

use crate::mappo::warm_start::WarmStartConfig;
use crate::runlog::RunInfo;
use crate::training::local::LocalConfig;
use mantm_common::floorplan::catalog::{OFFICE_PREFIX, PROCEDURAL_PREFIX};
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `mantm train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Train in this process (default: a learner server and `--actors` actor processes).
    #[arg(long)]
    pub local: bool,
    /// Actor processes to start (without `--local`).
    #[arg(long, default_value_t = 2)]
    pub actors: usize,
    /// Address of the learner's live dashboard and `/metrics` (default: a free loopback port;
    /// the URL, with the run's token, is printed and kept in `<run>/dashboard.url`).
    #[arg(long)]
    pub dashboard_listen: Option<std::net::SocketAddr>,
    /// Envs per actor process (without `--local`).
    #[arg(long, default_value_t = 1)]
    pub envs_per_actor: usize,
    /// Run name: results go to `<runs-dir>/<name>/`.
    #[arg(long, default_value = "run")]
    pub name: String,
    /// Folder of runs.
    #[arg(long, default_value = "runs")]
    pub runs_dir: PathBuf,
    /// Training config (YAML or JSON `TrainConfig`); defaults are the official settings.
    #[arg(long, env = "MANTM_CONFIG")]
    pub config: Option<PathBuf>,
    /// When agents replan between global steps in every episode of the run (`reached` or
    /// `spent`), over the config's `replan` (default `spent`); recorded in `config.json`.
    #[arg(long, value_name = "REPLAN")]
    pub replan: Option<mantm_common::planners::Replan>,
    /// Training plans: files, folders, bundled ids, `bundled`, `proc:<seed>`, `proc-office:<seed>` (never `test/`).
    #[arg(long, num_args = 1.., default_values_t = ["bundled".to_string()])]
    pub maps: Vec<String>,
    /// Also train on this many procedural plans (`proc:1000..`).
    #[arg(long, default_value_t = 0)]
    pub procedural: u64,
    /// Also train on this many large procedural office floors (`proc-office:2000..`, about
    /// 300–2,000 m²).
    #[arg(long, default_value_t = 0)]
    pub procedural_offices: u64,
    /// Agent counts, cycled one per update (a curriculum over team sizes).
    #[arg(long, value_delimiter = ',', default_values_t = [2usize, 3, 4])]
    pub agents: Vec<usize>,
    /// Episode length in env steps (0: the plan's default horizon).
    #[arg(long, default_value_t = 300)]
    pub horizon: u32,
    /// Episodes per update.
    #[arg(long, default_value_t = 4)]
    pub episodes_per_update: u64,
    /// Wall-clock budget, minutes (it also ends a `--max-updates` run early, with a warning).
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Stop after this many updates (whichever of the two comes first).
    #[arg(long)]
    pub max_updates: Option<u64>,
    /// Greedy evaluation (and a weight file) every this many updates.
    #[arg(long, default_value_t = 5)]
    pub eval_every: u64,
    /// Episodes in the fixed evaluation set.
    #[arg(long, default_value_t = 4)]
    pub eval_episodes: u64,
    /// Start from these HTP weights (a safetensors file, e.g. `models/htp.safetensors`) instead of fresh ones.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Warm start: clone this planner's goal choices first (e.g. `coscan`; see
    /// [`crate::mappo::warm_start`]), then run MAPPO.
    #[arg(long)]
    pub teacher: Option<String>,
    /// Teacher episodes for the warm start.
    #[arg(long, default_value_t = 32)]
    pub bc_episodes: u64,
    /// Passes over the teacher's decisions.
    #[arg(long, default_value_t = 8)]
    pub bc_epochs: usize,
    /// DAgger rounds after cloning: the HTP drives, the teacher labels its states, and the actor
    /// is cloned again on all labels so far (with `--teacher`).
    #[arg(long, default_value_t = 0)]
    pub dagger_rounds: u64,
    /// Episodes per DAgger round.
    #[arg(long, default_value_t = 32)]
    pub dagger_episodes: u64,
    /// Passes over all labels so far after each DAgger round.
    #[arg(long, default_value_t = 2)]
    pub dagger_epochs: usize,
    /// Start afresh even if the run folder holds a checkpoint (it is otherwise resumed).
    #[arg(long)]
    pub fresh: bool,
    /// Trainer checkpoints kept.
    #[arg(long, default_value_t = 3)]
    pub keep_checkpoints: usize,
    /// Seed of weights, episodes and minibatches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// burn backend of the trainer (the learner's, without `--local`; actors and evaluations
    /// run on the CPU).
    #[command(flatten)]
    pub device: mantm_htp::device::DeviceArgs,
}

impl TrainArgs {
    /// The plan names to train on: `--maps`, `--procedural` seeded plans (`proc:1000..`) and
    /// `--procedural-offices` office floors (`proc-office:2000..`).
    pub fn plan_names(&self) -> Vec<String> {
        let mut names = self.maps.clone();
        names.extend((0..self.procedural).map(|i| format!("{PROCEDURAL_PREFIX}{}", 1000 + i)));
        names.extend((0..self.procedural_offices).map(|i| format!("{OFFICE_PREFIX}{}", 2000 + i)));
        names
    }

    /// What the local source samples.
    pub fn local_config(&self) -> LocalConfig {
        LocalConfig {
            agents: self.agents.clone(),
            horizon: self.horizon,
            episodes_per_update: self.episodes_per_update,
            budget: Duration::from_secs_f64(self.minutes.max(0.0) * 60.0),
            max_updates: self.max_updates,
            seed: self.seed,
        }
    }

    /// The warm start `--teacher` asks for, if any.
    pub fn warm_start_config(&self) -> Option<WarmStartConfig> {
        Some(WarmStartConfig {
            teacher: self.teacher.clone()?,
            bc_episodes: self.bc_episodes,
            bc_epochs: self.bc_epochs,
            dagger_rounds: self.dagger_rounds,
            dagger_episodes: self.dagger_episodes,
            dagger_epochs: self.dagger_epochs,
            agents: self.agents.clone(),
            horizon: self.horizon,
            eval_episodes: self.eval_episodes,
            seed: self.seed,
        })
    }

    /// What a local run's report says of it.
    pub fn run_info(&self) -> RunInfo {
        RunInfo {
            name: self.name.clone(),
            mode: "local".into(),
            seed: self.seed,
            plans: format!("{} (+{} procedural, +{} office floors)", self.maps.join(", "), self.procedural, self.procedural_offices),
            agents: self.agents.clone(),
            horizon: self.horizon,
            episodes_per_update: self.episodes_per_update,
        }
    }
}
