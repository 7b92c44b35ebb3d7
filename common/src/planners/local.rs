//! The local planner: from an agent's own map and a global goal cell to one action per step
//! (the ANS / MANTM FMM planner with the deterministic action rule, reference §3).
//!
//! - Traversable: no known obstacle or collision cell within the robot's radius, or a cell the
//!   agent has stood on; unknown space counts as free. The official code dilates obstacles by
//!   one 5 cm cell only; here the dilation is the robot's 0.1 m radius, which is what the
//!   simulator's collision model enforces, so planned paths are paths the robot fits through.
//! - The distance-to-goal field is computed with FMM on a window around the explored area, the
//!   agent and the goal, settled only up to a little past the agent's own distance, and reused
//!   while it stays valid: it is recomputed when the goal changes, when the agent leaves the
//!   settled area, or when a newly blocked cell lies on the next 2 m of the descent path.
//! - Short-term goal: the point 5 cells (25 cm) down the steepest-descent path to the goal (the
//!   official code takes the best cell of a 5-cell disc, which flips as the agent's cell changes).
//!   Action: forward if it lies within ±15° of the heading, else turn towards it.
//! - An unreachable goal is replaced by the reachable cell nearest to it.

use crate::fmm::{DistanceField, FmmSolver, Stop, Window};
use crate::geometry::{Pose2, wrap_angle};
use crate::grid::{Cell, NEIGHBOURS_8, disc_offsets};
use crate::mapping::OccupancyMap;
use crate::sim::Action;

/// Short-term goals are picked within this many cells of the agent.
const STG_RADIUS_CELLS: f64 = 5.0;
/// Forward when the short-term goal is within this angle of the heading, degrees.
const FORWARD_CONE_DEG: f64 = 15.0;
/// The planning window extends this many cells past the explored area, agent and goal.
const WINDOW_PAD_CELLS: i32 = 40;
/// The descent path is checked for new obstacles this many cells ahead (2 m): a wall found
/// farther along is dealt with when the agent gets there, as the map will have changed again.
const PATH_CHECK_CELLS: usize = 40;
/// The goal's field is settled this many cells past the agent's own distance, enough for the
/// short-term-goal disc and for drift off the path.
const FIELD_EXTRA_CELLS: f32 = 30.0;
/// A requested goal this close (cells) to the current one does not trigger a replan.
const GOAL_KEEP_CELLS: f64 = 6.0;
/// A goal within this many cells (field value) counts as reached.
pub const GOAL_REACHED_CELLS: f32 = 8.0;

/// Per-agent local planner state (reusable FMM buffers and the current field).
#[derive(Debug, Clone, Default)]
pub struct LocalPlanner {
    solver: FmmSolver,
    requested_goal: Option<Cell>,
    goal: Option<Cell>,
    field: Option<DistanceField>,
    version: u64,
}

impl LocalPlanner {
    /// A planner with no goal.
    pub fn new() -> Self {
        Self::default()
    }

    /// The goal being driven to (after any fallback to the nearest reachable cell).
    pub fn goal(&self) -> Option<Cell> {
        self.goal
    }

    /// One action towards `goal` for an agent at `pose` (its estimated pose) using `map`.
    pub fn act(&mut self, map: &OccupancyMap, pose: Pose2, goal: Cell) -> Action {
        let here = Cell::from_metres(pose.x_m, pose.y_m);
        // A new goal within a few cells of the one being driven to keeps the current field.
        let goal_changed = self.requested_goal != Some(goal)
            && self.goal.is_none_or(|g| g.distance_cells(goal) > GOAL_KEEP_CELLS);
        // Off the field: no settled cell around the agent (its own cell may be blocked when it
        // brushes a wall, which a replan would not change).
        let mut stg = self.field.as_ref().and_then(|f| short_term_goal(f, here));
        if goal_changed || stg.is_none() || (map.blocked_version() != self.version && self.path_blocked(map, here)) {
            self.replan(map, here, goal);
            stg = self.field.as_ref().and_then(|f| short_term_goal(f, here));
        }
        self.requested_goal = Some(goal);
        let Some(stg) = stg else {
            return Action::TurnLeft;
        };
        if stg == here {
            // At the goal (or boxed in): look around.
            return Action::TurnLeft;
        }
        let (x, y) = stg.centre_m();
        let bearing = wrap_angle((y - pose.y_m).atan2(x - pose.x_m) - pose.heading_rad);
        if bearing.abs() <= FORWARD_CONE_DEG.to_radians() {
            Action::Forward
        } else if bearing > 0.0 {
            Action::TurnLeft
        } else {
            Action::TurnRight
        }
    }

    /// The whole explored area plus the agent and the goal.
    fn wide_window(map: &OccupancyMap, cells: &[Cell]) -> Window {
        let (w, h) = (map.explored().width(), map.explored().height());
        let explored = map.explored_bounds().into_iter().flat_map(|(a, b)| [a, b]);
        Window::around(explored.chain(cells.iter().copied()), WINDOW_PAD_CELLS, w, h).unwrap_or(Window::full(w, h))
    }

    fn replan(&mut self, map: &OccupancyMap, here: Cell, goal: Cell) {
        let (w, h) = (map.explored().width(), map.explored().height());
        let passable = |i: usize| map.is_traversable_index(i);
        let stop = Stop::After { cell: here, extra: FIELD_EXTRA_CELLS };
        // First a window around the agent and the goal only; most paths stay inside it.
        let pad = WINDOW_PAD_CELLS.max((here.distance_cells(goal) / 2.0) as i32);
        let near = Window::around([here, goal], pad, w, h).unwrap_or(Window::full(w, h));
        let mut field = self.solver.solve_window_with(w, h, passable, &[goal], near, stop);
        let window = Self::wide_window(map, &[here, goal]);
        if field.get(here).is_none() && window != near {
            field = self.solver.solve_window_with(w, h, passable, &[goal], window, stop);
            }
        let mut target = goal;
        if !STG_OFFSETS.iter().any(|&(dr, dc)| field.get(here.offset(dr, dc)).is_some()) {
            // Unreachable goal: head for the reachable cell nearest to it instead.
            let from_agent = self.solver.solve_window_with(w, h, passable, &[here], window, Stop::Never);
                let nearest = from_agent
                .iter_finite()
                .map(|(c, _)| c)
                .min_by(|a, b| a.distance_cells(goal).total_cmp(&b.distance_cells(goal)));
            if let Some(n) = nearest.filter(|&n| n != goal) {
                target = n;
                field = self.solver.solve_window_with(w, h, passable, &[n], window, stop);
                    }
        }
        self.goal = Some(target);
        self.field = Some(field);
        self.version = map.blocked_version();
    }

    /// Follows steepest descent from `here`; true when a cell on the way is no longer traversable.
    fn path_blocked(&mut self, map: &OccupancyMap, here: Cell) -> bool {
        let Some(field) = &self.field else { return true };
        let mut cell = here;
        let Some(mut d) = field.get(cell) else { return true };
        for _ in 0..PATH_CHECK_CELLS {
            if d < 1.0 {
                break;
            }
            let Some((v, n)) = descend(field, cell, d) else { break };
            if !map.is_traversable(n) {
                return true;
            }
            cell = n;
            d = v;
        }
        self.version = map.blocked_version();
        false
    }
}

/// The short-term goal: the point [`STG_RADIUS_CELLS`] along the steepest-descent path from
/// `here` (stable from one step to the next, unlike the lowest cell of a disc, which jumps as
/// the agent's cell changes); from outside the field, the lowest cell of the disc around it.
fn short_term_goal(field: &DistanceField, here: Cell) -> Option<Cell> {
    if field.get(here).is_none() {
        return STG_OFFSETS
            .iter()
            .filter_map(|&(dr, dc)| {
                let c = here.offset(dr, dc);
                field.get(c).map(|d| (d, c))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, c)| c);
    }
    let mut cell = here;
    let mut d = field.get(here)?;
    while cell.distance_cells(here) < STG_RADIUS_CELLS {
        let Some((v, n)) = descend(field, cell, d) else { break };
        cell = n;
        d = v;
    }
    Some(cell)
}

/// The 8-neighbour of `cell` with the lowest field value, if lower than `d` (one step of
/// steepest descent).
fn descend(field: &DistanceField, cell: Cell, d: f32) -> Option<(f32, Cell)> {
    NEIGHBOURS_8
        .iter()
        .filter_map(|&(dr, dc)| {
            let n = cell.offset(dr, dc);
            field.get(n).map(|v| (v, n))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .filter(|(v, _)| *v < d)
}

/// Offsets of the short-term-goal disc.
static STG_OFFSETS: std::sync::LazyLock<Vec<(i32, i32)>> = std::sync::LazyLock::new(|| disc_offsets(STG_RADIUS_CELLS));
