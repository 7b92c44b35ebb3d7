//! Nearest frontier (Yamauchi, "A frontier-based approach for autonomous exploration", 1997):
//! each agent goes to the frontier cluster with the smallest geodesic distance, with no
//! coordination. Clusters closer than 1 m are passed over while farther ones exist, so an agent
//! does not dither at the frontier it is already revealing.

use super::global::{GlobalPlanner, PlanContext};
use crate::grid::Cell;

/// Clusters nearer than this (cells) are skipped when others exist.
pub const MIN_GOAL_DISTANCE_CELLS: f32 = 20.0;

/// The nearest-frontier planner.
#[derive(Debug, Clone, Copy, Default)]
pub struct NearestFrontier;

/// The nearest reachable frontier member for `agent`, preferring those at least
/// [`MIN_GOAL_DISTANCE_CELLS`] away; `None` when no frontier is reachable.
pub fn nearest_goal(ctx: &mut PlanContext<'_>, agent: usize) -> Option<Cell> {
    ctx.nearest_frontier_cell(agent, MIN_GOAL_DISTANCE_CELLS)
}

/// The goal when no frontier is reachable: keep the previous goal, else stay.
pub fn fallback_goal(ctx: &PlanContext<'_>, agent: usize) -> Cell {
    ctx.previous_goals.get(agent).copied().flatten().unwrap_or_else(|| ctx.agent_cell(agent))
}

impl GlobalPlanner for NearestFrontier {
    fn name(&self) -> &'static str {
        "nearest"
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        (0..ctx.n_agents()).map(|i| self.replan_agent(ctx, i)).collect()
    }

    fn replan_agent(&mut self, ctx: &mut PlanContext<'_>, agent: usize) -> Cell {
        nearest_goal(ctx, agent).unwrap_or_else(|| fallback_goal(ctx, agent))
    }
}
