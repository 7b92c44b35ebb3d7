//! CoScan (Dong et al., "Multi-robot collaborative dense scene reconstruction", ACM TOG 2019, as
//! the MANTM paper describes its baseline): k-means on all frontier cells with k = N, a
//! minimum-cost (Hungarian) assignment of clusters to agents by geodesic distance, and within
//! its cluster each agent follows the shortest traverse, whose first stop is the member nearest
//! to it.

use super::hungarian::assign;
use super::nearest::{fallback_goal, nearest_goal};
use super::{GlobalPlanner, PlanContext};
use crate::grid::Cell;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// k-means iterations per decision.
const KMEANS_ITERATIONS: usize = 10;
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

/// Lloyd's k-means on cell positions with k-means++ seeding; returns each point's cluster.
pub fn kmeans(points: &[Cell], k: usize, rng: &mut impl Rng) -> Vec<usize> {
    if points.is_empty() || k == 0 {
        return vec![0; points.len()];
    }
    let pos: Vec<(f64, f64)> = points.iter().map(|c| (f64::from(c.row), f64::from(c.col))).collect();
    let d2 = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).powi(2) + (a.1 - b.1).powi(2);
    let mut centres = vec![pos[rng.random_range(0..pos.len())]];
    while centres.len() < k {
        let weights: Vec<f64> = pos.iter().map(|&p| centres.iter().map(|&c| d2(p, c)).fold(f64::INFINITY, f64::min)).collect();
        let total: f64 = weights.iter().sum();
        if total <= 0.0 {
            break;
        }
        let mut u = rng.random_range(0.0..total);
        let mut pick = pos.len() - 1;
        for (i, w) in weights.iter().enumerate() {
            if u < *w {
                pick = i;
                break;
            }
            u -= w;
        }
        centres.push(pos[pick]);
    }
    let mut label = vec![0usize; pos.len()];
    for _ in 0..KMEANS_ITERATIONS {
        for (i, &p) in pos.iter().enumerate() {
            label[i] = (0..centres.len())
                .min_by(|&a, &b| d2(p, centres[a]).total_cmp(&d2(p, centres[b])))
                .unwrap_or(0);
        }
        for (j, c) in centres.iter_mut().enumerate() {
            let members: Vec<(f64, f64)> = pos.iter().zip(&label).filter(|(_, l)| **l == j).map(|(p, _)| *p).collect();
            if !members.is_empty() {
                let n = members.len() as f64;
                *c = (members.iter().map(|m| m.0).sum::<f64>() / n, members.iter().map(|m| m.1).sum::<f64>() / n);
            }
        }
    }
    label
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kmeans_separates_two_blobs() {
        let mut pts: Vec<Cell> = (0..10).map(|i| Cell::new(i, 0)).collect();
        pts.extend((0..10).map(|i| Cell::new(100 + i, 100)));
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let l = kmeans(&pts, 2, &mut rng);
        assert!(l[..10].iter().all(|&x| x == l[0]));
        assert!(l[10..].iter().all(|&x| x == l[10]));
        assert_ne!(l[0], l[10]);
    }
}
