//! Topological Frontier (after Yamauchi-style frontiers on a topological map, "normalized
//! frontier" in the paper's baselines): keeps the team's [`TopoMap`] up to date every env step
//! and sends each agent to the ghost node with the lowest normalised travel cost: its geodesic
//! distance over the merged map (unknown space counts as free) divided by the largest such
//! distance among the agent's reachable ghosts, plus one for a ghost within 3 m of a goal an
//! earlier agent already took (so agents spread out). The paper's exact normalisation is not
//! given and the official code has no equivalent (reference §9); this is the stated rule.

use super::nearest::{fallback_goal, nearest_goal};
use super::global::{GlobalPlanner, PlanContext};
use crate::grid::Cell;
use crate::sim::Env;
use crate::topo::TopoMap;

/// Cost added to a ghost near a goal another agent took this decision.
const CLAIMED_PENALTY: f64 = 1.0;
/// "Near" for that penalty, metres (the paper's node-merge distance).
const CLAIM_RADIUS_M: f64 = 3.0;

/// The Topological Frontier planner.
#[derive(Debug, Default)]
pub struct TopologicalFrontier {
    topo: Option<TopoMap>,
}

impl TopologicalFrontier {
    /// A planner with an empty map (created at the first step).
    pub fn new() -> Self {
        Self::default()
    }
}

impl GlobalPlanner for TopologicalFrontier {
    fn name(&self) -> &'static str {
        "tf"
    }

    fn observe(&mut self, env: &Env) {
        self.topo.get_or_insert_with(|| TopoMap::new(env.agents().len())).observe_team(env);
    }

    fn topo_map(&self) -> Option<&TopoMap> {
        self.topo.as_ref()
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let Some(topo) = self.topo.as_mut() else {
            return (0..ctx.n_agents()).map(|a| fallback_goal(ctx, a)).collect();
        };
        let maps = ctx.maps;
        topo.prune_ghosts(maps.merged(), ctx.frontiers());
        let ghosts: Vec<Cell> = topo.ghosts().map(|(_, g)| Cell::from_metres(g.pos_m.0, g.pos_m.1)).collect();
        let mut taken: Vec<Cell> = Vec::new();
        let claim_cells = CLAIM_RADIUS_M / crate::grid::CELL_SIZE_M;
        (0..ctx.n_agents())
            .map(|a| {
                let field = ctx.field_through_unknown(a);
                let reachable: Vec<(Cell, f64)> = ghosts.iter().filter_map(|&g| field.get(g).map(|d| (g, f64::from(d)))).collect();
                let max_d = reachable.iter().map(|x| x.1).fold(1.0, f64::max);
                let best = reachable
                    .iter()
                    .map(|&(g, d)| {
                        let claimed = taken.iter().any(|t| t.distance_cells(g) < claim_cells);
                        (d / max_d + if claimed { CLAIMED_PENALTY } else { 0.0 }, g)
                    })
                    .min_by(|x, y| x.0.total_cmp(&y.0))
                    .map(|(_, g)| g);
                let goal = best.or_else(|| nearest_goal(ctx, a)).unwrap_or_else(|| fallback_goal(ctx, a));
                taken.push(goal);
                goal
            })
            .collect()
    }
}
