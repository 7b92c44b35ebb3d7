//! [`Explorer`]: a global planner plus one local planner per agent, as an action policy.

use super::GlobalPlanner;
use crate::frontier::{FrontierCluster, clusters};
use super::local::{GOAL_REACHED_CELLS, LocalPlanner};
use crate::fmm::{DistanceField, FmmSolver, Stop, Window};
use crate::geometry::Pose2;
use crate::grid::Cell;
use crate::mapping::TeamMaps;
use crate::policy::ActionPolicy;
use crate::sim::{Action, Env};

/// Env steps between global decisions (the paper's and the official code's 15).
pub const GLOBAL_STEP_ENV_STEPS: u32 = 15;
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

/// A global planner driving per-agent local planners: goals every [`GLOBAL_STEP_ENV_STEPS`]
/// steps, or sooner once an agent reaches its goal.
pub struct Explorer {
    planner: Box<dyn GlobalPlanner>,
    locals: Vec<LocalPlanner>,
    goals: Vec<Option<Cell>>,
    solver: FmmSolver,
    decisions: u64,
}

impl Explorer {
    /// An explorer around a global planner.
    pub fn new(planner: Box<dyn GlobalPlanner>) -> Self {
        Self {
            planner,
            locals: Vec::new(),
            goals: Vec::new(),
            solver: FmmSolver::new(),
            decisions: 0,
        }
    }

    /// The current goal of each agent.
    pub fn goals(&self) -> &[Option<Cell>] {
        &self.goals
    }

    /// Global decisions made so far.
    pub fn decisions(&self) -> u64 {
        self.decisions
    }

    /// The global planner's topological map, if it keeps one.
    pub fn topo_map(&self) -> Option<&crate::topo::TopoMap> {
        self.planner.topo_map()
    }

    /// The global planner's name.
    pub fn name(&self) -> &'static str {
        self.planner.name()
    }
}

impl ActionPolicy for Explorer {
    fn act(&mut self, env: &Env) -> Vec<Action> {
        let n = env.agents().len();
        if self.locals.len() != n {
            self.locals = vec![LocalPlanner::new(); n];
            self.goals = vec![None; n];
        }
        self.planner.observe(env);
        let poses: Vec<Pose2> = env.agents().iter().map(|a| a.estimated_pose).collect();
        let step = env.tracker().step();
        // A goal is done when the agent is there: waiting out the 15 steps would idle it.
        let done: Vec<usize> = (0..n)
            .filter(|&i| {
                self.goals[i].is_none_or(|g| {
                    let here = Cell::from_metres(poses[i].x_m, poses[i].y_m);
                    here.distance_cells(self.locals[i].goal().unwrap_or(g)) < f64::from(GOAL_REACHED_CELLS)
                })
            })
            .collect();
        let previous = self.goals.clone();
        let mut ctx = PlanContext::new(env.maps(), poses.clone(), &previous, &mut self.solver);
        if step % GLOBAL_STEP_ENV_STEPS == 0 || done.len() == n {
            let goals = self.planner.plan(&mut ctx);
            self.goals = goals.into_iter().map(Some).collect();
            self.decisions += 1;
        } else {
            for &i in &done {
                self.goals[i] = Some(self.planner.replan_agent(&mut ctx, i));
                self.decisions += 1;
            }
        }
        (0..n)
            .map(|i| match self.goals[i] {
                Some(goal) => self.locals[i].act(env.maps().agent(i), poses[i], goal),
                None => Action::TurnLeft,
            })
            .collect()
    }
}
