//! Voronoi partitioning (after Hu et al., "Voronoi-based multi-robot autonomous exploration in
//! unknown environments via deep reinforcement learning", IEEE TVT 2020, as the official baseline
//! codes it, reference §9): each frontier cluster belongs to the agent geodesically closest to
//! it; each agent picks, among its own clusters, the best unknown fraction of a 1.5 m disc minus
//! distance over the largest candidate distance. An agent owning no cluster falls back to its
//! nearest frontier.

use crate::frontier::unknown_near;
use super::nearest::{fallback_goal, nearest_goal};
use super::utility::UTILITY_RADIUS_CELLS;
use super::global::{GlobalPlanner, PlanContext};
use crate::grid::{Cell, disc_offsets};

/// The Voronoi planner.
#[derive(Debug, Clone, Copy, Default)]
pub struct VoronoiPlanner;

impl GlobalPlanner for VoronoiPlanner {
    fn name(&self) -> &'static str {
        "voronoi"
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let n = ctx.n_agents();
        let k = ctx.frontiers().len();
        let disc = disc_offsets(UTILITY_RADIUS_CELLS);
        let claimed = vec![false; ctx.maps.merged().explored().len()];
        // distances[agent][cluster]
        let distances: Vec<Vec<Option<(f32, Cell)>>> = (0..n).map(|a| (0..k).map(|c| ctx.cluster_distance(a, c)).collect()).collect();
        let owner = |c: usize| {
            (0..n)
                .filter_map(|a| distances[a][c].map(|(d, _)| (d, a)))
                .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)))
                .map(|(_, a)| a)
        };
        let owners: Vec<Option<usize>> = (0..k).map(owner).collect();
        (0..n)
            .map(|a| {
                let own: Vec<(usize, f32, Cell)> = (0..k)
                    .filter(|&c| owners[c] == Some(a))
                    .filter_map(|c| distances[a][c].map(|(d, g)| (c, d, g)))
                    .collect();
                let max_d = own.iter().map(|x| x.1).fold(1.0f32, f32::max);
                let best = own
                    .iter()
                    .map(|&(c, d, g)| {
                        let centre = ctx.frontiers()[c].centre;
                        let frac = unknown_near(ctx.maps.merged(), centre, &disc, &claimed) as f64 / disc.len() as f64;
                        (frac - f64::from(d / max_d), g)
                    })
                    .max_by(|x, y| x.0.total_cmp(&y.0))
                    .map(|(_, g)| g);
                best.or_else(|| nearest_goal(ctx, a)).unwrap_or_else(|| fallback_goal(ctx, a))
            })
            .collect()
    }
}
