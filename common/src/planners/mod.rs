//! Exploration planners: a global planner picks each agent's goal cell every 15 env steps; the
//! [`local::LocalPlanner`] turns goals into actions; [`Explorer`] ties both into an
//! [`ActionPolicy`](crate::policy::ActionPolicy). [`baseline`] builds the planners below by
//! name; the full registry (the HTP names, `ghosts:<planner>`) sits above the HTP, in `mantm-htp`.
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
//! imitation only, so `--planner all` leaves it out; so is `tour` ([`tour::Tour`]), which routes
//! the team over viewpoints of the true unseen area. Nor is `ghosts:<planner>`
//! ([`on_ghosts::OnGhosts`]): any planner with its goals moved onto the nearest ghost nodes,
//! the HTP's action space, to measure what that space costs.

pub mod coscan;
mod explorer;
mod global;
pub mod local;
pub mod nearest;
pub mod on_ghosts;
pub mod oracle;
pub mod random_goal;
pub mod topo_frontier;
pub mod tour;
pub mod utility;
pub mod voronoi;
mod baselines;

pub use baselines::{PLANNER_NAMES, baseline};
pub use explorer::{Explorer, GLOBAL_STEP_ENV_STEPS, GOAL_SPENT_RADIUS_M, Replan};
pub use global::{GlobalPlanner, PlanContext};
