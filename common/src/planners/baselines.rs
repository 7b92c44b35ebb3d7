//! The planners of this crate by name: the classical baselines and the privileged `oracle`
//! and `tour` teachers. The full registry (the HTP's names and `ghosts:<planner>`) sits above the HTP.

use super::global::GlobalPlanner;
use super::{coscan, nearest, oracle, random_goal, topo_frontier, tour, utility, voronoi};

/// Baseline names [`baseline`] accepts, in table order.
pub const PLANNER_NAMES: &[&str] = &["nearest", "utility", "coscan", "voronoi", "tf", "random"];

/// The baseline (or privileged teacher, `oracle` or `tour`) called `name`, seeded; `None` for any other name.
pub fn baseline(name: &str, seed: u64) -> Option<Box<dyn GlobalPlanner>> {
    Some(match name {
        "nearest" => Box::new(nearest::NearestFrontier),
        "utility" => Box::new(utility::UtilityFrontier),
        "coscan" => Box::new(coscan::CoScan::new(seed)),
        "voronoi" => Box::new(voronoi::VoronoiPlanner),
        "tf" => Box::new(topo_frontier::TopologicalFrontier::new()),
        "random" => Box::new(random_goal::RandomGoal::new(seed)),
        "oracle" => Box::new(oracle::Oracle::new(seed)),
        "tour" => Box::new(tour::Tour::new(seed)),
        _ => return None,
    })
}
