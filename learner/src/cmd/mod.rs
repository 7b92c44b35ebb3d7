//! One module per `mantm` subcommand: its clap arguments and its `run`.

use mantm_common::episodes::EpisodeSpec;
use mantm_common::floorplan::LoadOptions;
use mantm_common::floorplan::catalog::resolve_all;
use mantm_common::sim::PlanSpace;
use std::sync::Arc;

pub mod bench;
pub mod eval;
pub mod export;
pub mod fmm;
pub mod health;
pub mod launch;
pub mod loadtest;
pub mod plans;
pub mod render;
pub mod train;
pub mod train_args;
pub mod report;

/// The plans, team size and seeds a batch of episodes runs on (shared by `eval` and `report`).
#[derive(Debug, clap::Args)]
pub struct EpisodeSet {
    /// Plans: files, folders, bundled ids, `bundled`, `proc:<seed>` or `proc-office:<seed>` (default: all bundled).
    #[arg(long = "maps", num_args = 1..)]
    pub maps: Vec<String>,
    /// Agents per episode (1..=8).
    #[arg(long, default_value_t = 3)]
    pub agents: usize,
    /// Episodes per plan; episode k on each plan uses seed + k.
    #[arg(long, default_value_t = 3)]
    pub episodes: u64,
    /// Base seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl EpisodeSet {
    /// Loads the plans and lists every (plan, seed) pair, plan-major.
    pub fn prepare(&self) -> anyhow::Result<(Vec<Arc<PlanSpace>>, Vec<EpisodeSpec>)> {
        anyhow::ensure!(self.episodes >= 1, "--episodes must be at least 1");
        let spaces: Vec<Arc<PlanSpace>> = resolve_all(&self.maps, &LoadOptions::default())?
            .into_iter()
            .map(|p| PlanSpace::new(p).map(Arc::new))
            .collect::<Result<_, _>>()?;
        let (episodes, seed) = (self.episodes, self.seed);
        let specs = (0..spaces.len())
            .flat_map(|plan| (0..episodes).map(move |k| EpisodeSpec { plan, seed: seed + k }))
            .collect();
        Ok((spaces, specs))
    }
}
