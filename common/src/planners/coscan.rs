//! CoScan (Dong et al., "Multi-robot collaborative dense scene reconstruction", ACM TOG 2019, as
//! the MANTM paper describes its baseline): k-means on all frontier cells with k = N, a
//! minimum-cost (Hungarian) assignment of clusters to agents by geodesic distance, and within
//! its cluster each agent follows the shortest traverse, whose first stop is the member nearest
//! to it.

use crate::hungarian::assign;
use super::nearest::{fallback_goal, nearest_goal};
use super::global::{GlobalPlanner, PlanContext};
use crate::grid::Cell;
use crate::kmeans::kmeans;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Cost of assigning an agent to a cluster it cannot reach, cells.
const UNREACHABLE_COST: f64 = 1e6;

/// The CoScan planner (seeded k-means++ initialisation).
#[derive(Debug, Clone)]
pub struct CoScan {
    rng: ChaCha8Rng,
}

impl CoScan {
    /// A CoScan planner with its own seed.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x00C0_5CA4),
        }
    }
}

/// CoScan's allocation: points labelled into `k` clusters, each agent's nearest reachable member
/// of each cluster by `distance(agent, point)`, clusters assigned to agents by minimum total
/// distance (clusters reused when there are fewer than agents); each agent's goal is the
/// nearest member of its cluster, `None` when it reaches none.
pub fn allocate(n: usize, k: usize, points: &[Cell], label: &[usize], mut distance: impl FnMut(usize, Cell) -> Option<f32>) -> Vec<Option<Cell>> {
    let k = k.max(1);
    let mut nearest: Vec<Vec<Option<(f32, Cell)>>> = vec![vec![None; k]; n];
    for (a, row) in nearest.iter_mut().enumerate() {
        for (p, &l) in points.iter().zip(label) {
            if let Some(d) = distance(a, *p)
                && row[l].is_none_or(|(bd, _): (f32, Cell)| d < bd)
            {
                row[l] = Some((d, *p));
            }
        }
    }
    let cols: Vec<usize> = (0..n).map(|j| j % k).collect();
    let cost: Vec<Vec<f64>> = (0..n)
        .map(|a| cols.iter().map(|&c| nearest[a][c].map_or(UNREACHABLE_COST, |(d, _)| f64::from(d))).collect())
        .collect();
    let assignment = assign(&cost).unwrap_or_else(|| (0..n).collect());
    (0..n).map(|a| nearest[a][cols[assignment[a]]].map(|(_, g)| g)).collect()
}

impl GlobalPlanner for CoScan {
    fn name(&self) -> &'static str {
        "coscan"
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let n = ctx.n_agents();
        let points: Vec<Cell> = ctx.frontiers().iter().flat_map(|c| c.cells.iter().copied()).collect();
        if points.is_empty() {
            return (0..n).map(|a| fallback_goal(ctx, a)).collect();
        }
        let k = n.min(points.len());
        let label = kmeans(&points, k, &mut self.rng);
        let goals = allocate(n, k, &points, &label, |a, p| ctx.field(a).get(p));
        goals
            .into_iter()
            .enumerate()
            .map(|(a, g)| g.or_else(|| nearest_goal(ctx, a)).unwrap_or_else(|| fallback_goal(ctx, a)))
            .collect()
    }
}
