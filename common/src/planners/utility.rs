//! Utility frontier with greedy coordination (Burgard et al., "Coordinated multi-robot
//! exploration", IEEE T-RO 2005): agents choose in turn the frontier cluster with the best
//! utility − cost, where utility is the unknown area within 1.5 m of the cluster (minus what
//! earlier agents' goals already claim) and cost the geodesic distance, both in cells.

use crate::frontier::unknown_near;
use super::nearest::fallback_goal;
use super::global::{GlobalPlanner, PlanContext};
use crate::grid::{Cell, disc_offsets};

/// Radius of the utility disc, cells (the official `utility_radius` 30 = 1.5 m).
pub const UTILITY_RADIUS_CELLS: f64 = 30.0;

/// The utility-frontier planner.
#[derive(Debug, Clone, Copy, Default)]
pub struct UtilityFrontier;

impl GlobalPlanner for UtilityFrontier {
    fn name(&self) -> &'static str {
        "utility"
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let disc = disc_offsets(UTILITY_RADIUS_CELLS);
        let mut claimed = vec![false; ctx.maps.merged().explored().len()];
        let n_clusters = ctx.frontiers().len();
        let mut goals = Vec::with_capacity(ctx.n_agents());
        for agent in 0..ctx.n_agents() {
            let mut best: Option<(f64, Cell)> = None;
            for k in 0..n_clusters {
                let Some((dist, goal)) = ctx.cluster_distance(agent, k) else { continue };
                let centre = ctx.frontiers()[k].centre;
                let utility = unknown_near(ctx.maps.merged(), centre, &disc, &claimed) as f64;
                let score = utility - f64::from(dist);
                if best.is_none_or(|(b, _)| score > b) {
                    best = Some((score, goal));
                }
            }
            let goal = best.map(|(_, g)| g).unwrap_or_else(|| fallback_goal(ctx, agent));
            let grid = ctx.maps.merged().explored();
            for &(dr, dc) in &disc {
                if let Some(i) = grid.index(goal.offset(dr, dc)) {
                    claimed[i] = true;
                }
            }
            goals.push(goal);
        }
        goals
    }
}
