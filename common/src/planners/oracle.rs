//! [`Oracle`]: a privileged teacher for imitation, never a baseline. It reads the ground truth
//! through [`GlobalPlanner::observe`] (the plan's navigable cells, which explorable cells nobody
//! has seen yet, the agents' true poses) and allocates the *unseen area itself* CoScan's way:
//! k-means on unseen explorable cells with k = N, clusters assigned to agents by true geodesic
//! distance, each agent sent to the nearest unseen cell of its cluster. CoScan can only cluster
//! frontier cells, so it cannot tell a frontier opening onto a large room from one onto a
//! closet; the HTP learns from these labels (DAgger, "learning by cheating") on its own
//! observations only.

use super::coscan::{CoScan, allocate};
use crate::kmeans::kmeans;
use super::global::{GlobalPlanner, PlanContext};
use crate::fmm::FmmSolver;
use crate::grid::Cell;
use crate::sim::{Env, PlanSpace};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// Unseen cells are sampled on a lattice of this pitch (cells) to keep k-means cheap.
const SAMPLE_PITCH_CELLS: usize = 4;

/// The privileged CoScan teacher (seeded k-means).
pub struct Oracle {
    rng: ChaCha8Rng,
    solver: FmmSolver,
    /// The episode's plan (the ground truth the oracle reads).
    space: Option<Arc<PlanSpace>>,
    unseen: Vec<Cell>,
    true_cells: Vec<Cell>,
    /// Goals when nothing unseen is reachable (the end of an episode).
    coscan: CoScan,
}

impl Oracle {
    /// An oracle with its own seed.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x0BAC_1E00),
            solver: FmmSolver::new(),
            space: None,
            unseen: Vec::new(),
            true_cells: Vec::new(),
            coscan: CoScan::new(seed),
        }
    }
}

impl GlobalPlanner for Oracle {
    fn name(&self) -> &'static str {
        "oracle"
    }

    fn observe(&mut self, env: &Env) {
        if self.space.as_ref().is_none_or(|s| !Arc::ptr_eq(s, env.shared_space())) {
            self.space = Some(env.shared_space().clone());
        }
        self.unseen = env.tracker().unseen_on_lattice(SAMPLE_PITCH_CELLS, 0);
        self.true_cells = env.agents().iter().map(|a| Cell::from_metres(a.true_pose.x_m, a.true_pose.y_m)).collect();
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let n = ctx.n_agents();
        let Some(space) = &self.space else { return self.coscan.plan(ctx) };
        let navigable = space.navigable();
        let fields: Vec<_> = (0..n).map(|a| self.solver.solve(navigable, &[self.true_cells.get(a).copied().unwrap_or_else(|| ctx.agent_cell(a))])).collect();
        let points: Vec<Cell> = self.unseen.iter().copied().filter(|&p| fields.iter().any(|f| f.get(p).is_some())).collect();
        if points.is_empty() {
            return self.coscan.plan(ctx);
        }
        let k = n.min(points.len());
        let label = kmeans(&points, k, &mut self.rng);
        let goals = allocate(n, k, &points, &label, |a, p| fields[a].get(p));
        let fallback = if goals.iter().any(Option::is_none) { self.coscan.plan(ctx) } else { Vec::new() };
        goals.into_iter().enumerate().map(|(a, g)| g.unwrap_or_else(|| fallback[a])).collect()
    }
}
