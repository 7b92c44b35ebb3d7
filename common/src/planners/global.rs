//! What every global planner is and sees: the [`GlobalPlanner`] trait and the [`PlanContext`]
//! of a decision (merged map, poses, previous goals, lazily computed frontiers and fields).

use crate::fmm::{DistanceField, FmmSolver, Stop, Window};
use crate::frontier::{FrontierCluster, clusters};
use crate::geometry::Pose2;
use crate::grid::Cell;
use crate::mapping::TeamMaps;

/// Chooses a goal cell for every agent at each global step.
pub trait GlobalPlanner: Send {
    /// The planner's command-line name.
    fn name(&self) -> &'static str;
    /// Goals for every agent, in agent order.
    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell>;

    /// A new goal for one agent between global steps (it reached its goal early), the others
    /// keeping theirs. Planners whose choices do not depend on each other override this to
    /// skip the other agents' work.
    fn replan_agent(&mut self, ctx: &mut PlanContext<'_>, agent: usize) -> Cell {
        self.plan(ctx)[agent]
    }

    /// Sees the episode after every env step (planners that keep their own state, such as a
    /// topological map, update it here).
    fn observe(&mut self, _env: &crate::sim::Env) {}

    /// The planner's topological map, if it keeps one (for pictures).
    fn topo_map(&self) -> Option<&crate::topo::TopoMap> {
        None
    }
}

/// Geodesic fields for global planning extend this many cells past the explored area.
const GLOBAL_PAD_CELLS: i32 = 20;
/// Fields through unknown space extend this many cells (4 m) past the explored area.
const UNKNOWN_PAD_CELLS: i32 = 80;

/// What a global planner sees at a decision: the merged map, the agents' estimated poses, their
/// previous goals, and lazily computed frontiers and geodesic distance fields.
pub struct PlanContext<'a> {
    /// Per-agent and merged maps.
    pub maps: &'a TeamMaps,
    /// Estimated pose of each agent.
    pub poses: Vec<Pose2>,
    /// Each agent's previous goal.
    pub previous_goals: &'a [Option<Cell>],
    solver: &'a mut FmmSolver,
    fields: Vec<Option<DistanceField>>,
    frontiers: Option<Vec<FrontierCluster>>,
}

impl<'a> PlanContext<'a> {
    /// A context over `maps` for agents at `poses`.
    pub fn new(maps: &'a TeamMaps, poses: Vec<Pose2>, previous_goals: &'a [Option<Cell>], solver: &'a mut FmmSolver) -> Self {
        let n = poses.len();
        Self {
            maps,
            poses,
            previous_goals,
            solver,
            fields: vec![None; n],
            frontiers: None,
        }
    }

    /// Number of agents.
    pub fn n_agents(&self) -> usize {
        self.poses.len()
    }

    /// The cell an agent stands on (estimated).
    pub fn agent_cell(&self, agent: usize) -> Cell {
        Cell::from_metres(self.poses[agent].x_m, self.poses[agent].y_m)
    }

    /// The explored area's box plus the agent, grown by `pad` cells: where global fields are solved.
    fn window(&self, agent: usize, pad: i32) -> Window {
        let merged = self.maps.merged();
        let (w, h) = (merged.explored().width(), merged.explored().height());
        let corners = merged.explored_bounds().into_iter().flat_map(|(a, b)| [a, b]);
        Window::around(corners.chain([self.agent_cell(agent)]), pad, w, h).unwrap_or(Window::full(w, h))
    }

    /// Distances from an agent through known free space (frontiers are reached that way:
    /// unknown cells are not crossed), ending as `stop` says.
    fn known_free_field(&mut self, agent: usize, stop: Stop<'_>) -> DistanceField {
        let merged = self.maps.merged();
        let (w, h) = (merged.explored().width(), merged.explored().height());
        let window = self.window(agent, GLOBAL_PAD_CELLS);
        let here = self.agent_cell(agent);
        let explored = merged.explored().as_slice();
        self.solver
            .solve_window_with(w, h, |i| explored[i] && merged.is_traversable_index(i), &[here], window, stop)
    }

    /// Frontier clusters of the merged map.
    pub fn frontiers(&mut self) -> &[FrontierCluster] {
        if self.frontiers.is_none() {
            self.frontiers = Some(clusters(self.maps.merged()));
        }
        self.frontiers.as_deref().unwrap_or(&[])
    }

    /// Geodesic distance field from an agent over the merged map's traversable cells.
    pub fn field(&mut self, agent: usize) -> &DistanceField {
        if self.fields[agent].is_none() {
            let f = self.known_free_field(agent, Stop::Never);
            self.fields[agent] = Some(f);
        }
        self.fields[agent].as_ref().unwrap_or_else(|| unreachable!("field computed above"))
    }

    /// The frontier cell (of a kept cluster) nearest to an agent along known free space, at
    /// least `min_distance` cells away if any such is reachable, else the nearest at all; the
    /// march stops at the first one, so this is much cheaper than a full field.
    pub fn nearest_frontier_cell(&mut self, agent: usize, min_distance: f32) -> Option<Cell> {
        let w = self.maps.merged().explored().width();
        let mut mask = vec![false; self.maps.merged().explored().len()];
        for cluster in self.frontiers() {
            for c in &cluster.cells {
                mask[c.row as usize * w + c.col as usize] = true;
            }
        }
        let is_target = |i: usize| mask[i];
        let field = self.known_free_field(agent, Stop::FirstTarget { is_target: &is_target, min_distance });
        // Targets beyond the minimum distance first, then the nearest.
        field
            .iter_finite()
            .filter(|(c, _)| mask[c.row as usize * w + c.col as usize])
            .min_by(|a, b| (a.1 < min_distance, a.1).partial_cmp(&(b.1 < min_distance, b.1)).unwrap_or(std::cmp::Ordering::Equal))
            .map(|(c, _)| c)
    }

    /// Geodesic distance field from an agent over the merged map with unknown space counted as
    /// free (for goals in unexplored space, such as ghost nodes), out to 4 m past the explored box.
    pub fn field_through_unknown(&mut self, agent: usize) -> DistanceField {
        let merged = self.maps.merged();
        let (w, h) = (merged.explored().width(), merged.explored().height());
        let window = self.window(agent, UNKNOWN_PAD_CELLS);
        let here = self.agent_cell(agent);
        self.solver.solve_window_with(w, h, |i| merged.is_traversable_index(i), &[here], window, Stop::Never)
    }

    /// Geodesic distance from an agent to the nearest member of a cluster; `None` if unreachable.
    pub fn cluster_distance(&mut self, agent: usize, cluster: usize) -> Option<(f32, Cell)> {
        let cells = self.frontiers()[cluster].cells.clone();
        let field = self.field(agent);
        cells
            .iter()
            .filter_map(|&c| field.get(c).map(|d| (d, c)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }
}
