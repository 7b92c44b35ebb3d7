//! [`OnGhosts`]: any planner restricted to the HTP's action space. Every goal the inner planner
//! picks becomes the ghost node nearest to it, which is also the label behaviour cloning and
//! DAgger give the HTP for that goal (both use [`nearest_ghost`]). So `ghosts:<planner>`
//! measures what choosing among ghost nodes costs a planner, and what a student imitating it
//! perfectly could reach at best. A diagnostic, not a baseline: it is not in
//! [`PLANNER_NAMES`](super::PLANNER_NAMES).

use super::global::{GlobalPlanner, PlanContext};
use crate::grid::Cell;
use crate::topo::nearest_ghost;
use crate::sim::Env;
use crate::topo::TopoMap;

/// Prefix of the planner names the registry (`mantm_htp::registry::planner_by_name`) builds as
/// [`OnGhosts`].
pub const PREFIX: &str = "ghosts:";

/// A planner whose goals are moved onto the team's ghost nodes.
pub struct OnGhosts {
    inner: Box<dyn GlobalPlanner>,
    topo: Option<TopoMap>,
}

impl OnGhosts {
    /// Restricts `inner` to ghost nodes.
    pub fn new(inner: Box<dyn GlobalPlanner>) -> Self {
        Self { inner, topo: None }
    }

    /// Prunes the ghosts on the merged map and returns their positions.
    fn ghosts(&mut self, ctx: &mut PlanContext<'_>) -> Vec<(f64, f64)> {
        let Some(topo) = self.topo.as_mut() else { return Vec::new() };
        let maps = ctx.maps;
        topo.prune_ghosts(maps.merged(), ctx.frontiers());
        topo.ghosts().map(|(_, g)| g.pos_m).collect()
    }
}

/// The ghost nearest to `goal` (the HTP's label for it); `goal` itself when there is none.
fn project(ghosts_m: &[(f64, f64)], goal: Cell) -> Cell {
    nearest_ghost(ghosts_m, goal).map_or(goal, |j| Cell::from_metres(ghosts_m[j].0, ghosts_m[j].1))
}

impl GlobalPlanner for OnGhosts {
    fn name(&self) -> &'static str {
        "ghosts"
    }

    fn observe(&mut self, env: &Env) {
        self.inner.observe(env);
        self.topo.get_or_insert_with(|| TopoMap::new(env.agents().len())).observe_team(env);
    }

    fn topo_map(&self) -> Option<&TopoMap> {
        self.topo.as_ref()
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let goals = self.inner.plan(ctx);
        let ghosts = self.ghosts(ctx);
        goals.into_iter().map(|g| project(&ghosts, g)).collect()
    }

    fn replan_agent(&mut self, ctx: &mut PlanContext<'_>, agent: usize) -> Cell {
        let goal = self.inner.replan_agent(ctx, agent);
        project(&self.ghosts(ctx), goal)
    }
}
