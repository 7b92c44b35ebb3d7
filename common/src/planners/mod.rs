//! Exploration planners: a global planner picks each agent's goal cell every 15 env steps; the
//! [`local::LocalPlanner`] turns goals into actions; [`Explorer`] ties both into an
//! [`ActionPolicy`](crate::policy::ActionPolicy).
//!
//! | name | planner | source |
//! |---|---|---|
//! | `nearest` | [`nearest::NearestFrontier`] | Yamauchi 1997 |
//! | `utility` | [`utility::UtilityFrontier`] | Burgard et al. 2005 |
//! | `coscan` | [`coscan::CoScan`] | Dong et al. 2019 |
//! | `voronoi` | [`voronoi::VoronoiPlanner`] | Hu et al. 2020 |
//! | `tf` | [`topo_frontier::TopologicalFrontier`] | ghost nodes of the topological map |
//! | `random` | [`random_goal::RandomGoal`] | — |
//!
//! `oracle` ([`oracle::Oracle`]) is not a baseline: it reads the ground truth, as a teacher for
//! imitation only, so `--planner all` leaves it out. Nor is `ghosts:<planner>`
//! ([`on_ghosts::OnGhosts`]): any planner with its goals moved onto the nearest ghost nodes,
//! the HTP's action space, to measure what that space costs.

pub mod coscan;
mod explorer;
pub mod hungarian;
pub mod local;
pub mod nearest;
pub mod on_ghosts;
pub mod oracle;
pub mod random_goal;
pub mod topo_frontier;
pub mod utility;
pub mod voronoi;

pub use explorer::{Explorer, GLOBAL_STEP_ENV_STEPS, PlanContext};

use crate::grid::Cell;

/// Chooses a goal cell for every agent at each global step.
pub trait GlobalPlanner: Send {
    /// The planner's command-line name.
    fn name(&self) -> &'static str;
    /// Goals for every agent, in agent order.
    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell>;

    /// A new goal for one agent between global steps (it reached its goal early), the others
    /// keeping theirs. Planners whose choices do not depend on each other override this to
    /// skip the other agents' work.
    fn replan_agent(&mut self, ctx: &mut PlanContext<'_>, agent: usize) -> Cell {
        self.plan(ctx)[agent]
    }

    /// Sees the episode after every env step (planners that keep their own state, such as a
    /// topological map, update it here).
    fn observe(&mut self, _env: &crate::sim::Env) {}

    /// The planner's topological map, if it keeps one (for pictures).
    fn topo_map(&self) -> Option<&crate::topo::TopoMap> {
        None
    }
}

/// The planner name that loads the shipped HTP weights (the learned planner `eval --planner all`
/// sets beside the baselines, and the default of `render`).
pub const SHIPPED_HTP: &str = "htp";

/// Baseline names [`by_name`] accepts, in table order (`htp:PATH` and `htp:fresh` also work).
pub const PLANNER_NAMES: &[&str] = &["nearest", "utility", "coscan", "voronoi", "tf", "random"];

/// A planner that cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// The name is not known.
    #[error("unknown planner `{0}`; known: nearest, utility, coscan, voronoi, tf, random, oracle (privileged teacher), htp, htp:PATH, htp:fresh, ghosts:<planner>")]
    Unknown(String),
    /// An HTP weight file could not be used.
    #[error("planner `{name}`: {source}")]
    Weights {
        /// The planner name.
        name: String,
        /// Why the weights failed.
        source: crate::htp::checkpoint::CheckpointError,
    },
}

/// Builds a global planner by name, seeded: a baseline, `htp` (the shipped weights, see
/// [`crate::htp::planner::shipped_weights`]), `htp:PATH` (HTP with weights from a
/// safetensors file, greedy), `htp:fresh` (HTP with the fixed untrained weights of
/// [`crate::htp::planner::fresh_model`]) or `ghosts:<name>` (that planner on ghost nodes).
pub fn by_name(name: &str, seed: u64) -> Result<Box<dyn GlobalPlanner>, PlannerError> {
    if name == SHIPPED_HTP {
        let path = crate::htp::planner::shipped_weights();
        return crate::htp::HtpPlanner::from_file(&path)
            .map(|p| Box::new(p) as Box<dyn GlobalPlanner>)
            .map_err(|source| PlannerError::Weights { name: name.to_string(), source });
    }
    if let Some(inner) = name.strip_prefix(on_ghosts::PREFIX) {
        return Ok(Box::new(on_ghosts::OnGhosts::new(by_name(inner, seed)?)));
    }
    if let Some(rest) = name.strip_prefix("htp:") {
        return Ok(Box::new(match rest {
            "fresh" => crate::htp::HtpPlanner::fresh(),
            path => crate::htp::HtpPlanner::from_file(std::path::Path::new(path))
                .map_err(|source| PlannerError::Weights { name: name.to_string(), source })?,
        }));
    }
    Ok(match name {
        "nearest" => Box::new(nearest::NearestFrontier),
        "utility" => Box::new(utility::UtilityFrontier),
        "coscan" => Box::new(coscan::CoScan::new(seed)),
        "voronoi" => Box::new(voronoi::VoronoiPlanner),
        "tf" => Box::new(topo_frontier::TopologicalFrontier::new()),
        "random" => Box::new(random_goal::RandomGoal::new(seed)),
        "oracle" => Box::new(oracle::Oracle::new(seed)),
        other => return Err(PlannerError::Unknown(other.to_string())),
    })
}
