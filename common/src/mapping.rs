//! Occupancy mapping from depth and (noisy) pose: each agent's map and the team's merged map.
//!
//! Rules follow the official code (`map_builder.py`, `exploration_env.py`; reference §3): points
//! within the vision range update the map; the cell a ray stops at becomes obstacle and stays so;
//! every cell a ray crosses is explored; the visited channel traces the agent's estimated
//! positions; a forward move whose odometry shows less than 0.20 m marks a collision block ahead.
//! All maps share the world frame (relative spawn poses are known, as the paper assumes); each
//! agent's map drifts with its own odometry. Mapping does no IO.

use crate::geometry::Pose2;
use crate::grid::{CELL_SIZE_M, Cell, Grid};
use crate::raycast::{rotate, traverse_indexed, wall_between};
use crate::sensor::{DepthScan, Fan, SensorConfig};

/// Offsets of the cells within the robot's radius (2 cells) of a cell's centre.
static BLOCK_DISC: std::sync::LazyLock<Vec<(i32, i32)>> =
    std::sync::LazyLock::new(|| crate::grid::disc_offsets(crate::space::agent_radius_cells()));

/// Forward moves whose odometry shows less than this are taken as blocked, metres
/// (`collision_threshold`).
pub const COLLISION_THRESHOLD_M: f64 = 0.20;
/// The collision block starts this many cells ahead of the pre-step pose (15 cm).
const COLLISION_AHEAD_CELLS: i32 = 3;
/// Depth of the collision block, cells.
const COLLISION_DEPTH_CELLS: i32 = 2;
/// Largest collision block width, cells.
const COLLISION_MAX_WIDTH_CELLS: u32 = 9;
/// A blocked forward that moved less than this in both x and y widens the next block, metres.
const STUCK_MOVE_M: f64 = 0.05;

/// Per-cell channels of one occupancy map. Invariants: every obstacle cell is explored;
/// `blocked_near` counts the obstacle and collision cells within the robot's radius of each cell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OccupancyMap {
    obstacle: Grid<bool>,
    explored: Grid<bool>,
    visited: Grid<bool>,
    collision: Grid<bool>,
    blocked_near: Grid<u8>,
    blocked_version: u64,
    bounds: Option<(Cell, Cell)>,
}

impl OccupancyMap {
    /// An empty (all unknown) map of the given size.
    pub fn new(width: usize, height: usize) -> Self {
        let empty = Grid::filled(width, height, false);
        Self {
            obstacle: empty.clone(),
            explored: empty.clone(),
            visited: empty.clone(),
            collision: empty,
            blocked_near: Grid::filled(width, height, 0),
            blocked_version: 0,
            bounds: None,
        }
    }

    /// Corners (smallest and largest row/column) of a box holding every explored cell.
    pub fn explored_bounds(&self) -> Option<(Cell, Cell)> {
        self.bounds
    }

    fn grow_bounds(&mut self, cell: Cell) {
        self.bounds = Some(match self.bounds {
            None => (cell, cell),
            Some((lo, hi)) => (
                Cell::new(lo.row.min(cell.row), lo.col.min(cell.col)),
                Cell::new(hi.row.max(cell.row), hi.col.max(cell.col)),
            ),
        });
    }

    /// True when a robot centred on `cell` would touch no known obstacle or collision cell, or
    /// the agent has stood there (so odometry drift cannot wall it in); unknown counts as free.
    pub fn is_traversable(&self, cell: Cell) -> bool {
        self.blocked_near.get(cell).is_some_and(|&n| n == 0) || self.visited.is_set(cell)
    }

    /// Row-major form of [`OccupancyMap::is_traversable`] for an on-grid index.
    #[inline]
    pub fn is_traversable_index(&self, index: usize) -> bool {
        self.blocked_near.as_slice()[index] == 0 || self.visited.as_slice()[index]
    }

    /// Grows each time an obstacle or collision cell is added: planners replan when it changes.
    pub fn blocked_version(&self) -> u64 {
        self.blocked_version
    }

    fn add_blocked(&mut self, cell: Cell) {
        self.blocked_version += 1;
        for &(dr, dc) in BLOCK_DISC.iter() {
            if let Some(v) = self.blocked_near.get_mut(cell.offset(dr, dc)) {
                *v = v.saturating_add(1);
            }
        }
    }

    fn set_obstacle(&mut self, index: usize) {
        self.explored.as_mut_slice()[index] = true;
        if !self.obstacle.as_slice()[index] {
            self.obstacle.as_mut_slice()[index] = true;
            let cell = self.obstacle.cell_at(index);
            self.add_blocked(cell);
        }
    }

    fn set_collision(&mut self, cell: Cell) {
        if let Some(v) = self.collision.get_mut(cell)
            && !*v
        {
            *v = true;
            self.add_blocked(cell);
        }
    }

    /// Cells seen as obstacles.
    pub fn obstacle(&self) -> &Grid<bool> {
        &self.obstacle
    }

    /// Cells seen at all (free or obstacle).
    pub fn explored(&self) -> &Grid<bool> {
        &self.explored
    }

    /// Cells the agent's estimated position has passed through.
    pub fn visited(&self) -> &Grid<bool> {
        &self.visited
    }

    /// Cells blocked by detected collisions.
    pub fn collision(&self) -> &Grid<bool> {
        &self.collision
    }

    /// True when the cell is explored and not an obstacle.
    pub fn is_free_explored(&self, cell: Cell) -> bool {
        self.explored.is_set(cell) && !self.obstacle.is_set(cell)
    }

    /// Number of explored cells.
    pub fn explored_count(&self) -> usize {
        self.explored.count_true()
    }

    /// Area of the explored cells, m².
    pub fn explored_area_m2(&self) -> f64 {
        self.explored_count() as f64 * CELL_SIZE_M * CELL_SIZE_M
    }

    /// True when a known obstacle lies on the straight line from `from` to `to` (cell units:
    /// x = continuous column, y = continuous row), the cell holding `to` left out.
    pub fn obstacle_between(&self, from: (f64, f64), to: (f64, f64)) -> bool {
        wall_between(from, to, |c| self.obstacle.is_set(c))
    }

    /// True when `target` is unknown and no known obstacle hides it from `viewpoint` (the line
    /// between cell centres): a cell still to be seen from there. Off-map cells are not.
    pub fn unseen_in_sight(&self, viewpoint: Cell, target: Cell) -> bool {
        self.explored.get(target).is_some_and(|e| !*e) && !self.obstacle_between(viewpoint.centre_cells(), target.centre_cells())
    }

    /// True when no cell at the offsets `disc` around `cell` is left to see from it: each is
    /// explored (free or obstacle), off the map, or unknown behind a known obstacle.
    pub fn nothing_to_see(&self, cell: Cell, disc: &[(i32, i32)]) -> bool {
        disc.iter().all(|&(dr, dc)| !self.unseen_in_sight(cell, cell.offset(dr, dc)))
    }

    fn set(grid: &mut Grid<bool>, cell: Cell) {
        if let Some(v) = grid.get_mut(cell) {
            *v = true;
        }
    }
}

/// Each agent's map plus the merged team map (element-wise max, kept up to date as agents map).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TeamMaps {
    agents: Vec<OccupancyMap>,
    merged: OccupancyMap,
    collision_width: Vec<u32>,
}

impl TeamMaps {
    /// Empty maps for `n_agents` agents.
    pub fn new(n_agents: usize, width: usize, height: usize) -> Self {
        Self {
            agents: vec![OccupancyMap::new(width, height); n_agents],
            merged: OccupancyMap::new(width, height),
            collision_width: vec![1; n_agents],
        }
    }

    /// The map of one agent.
    pub fn agent(&self, agent: usize) -> &OccupancyMap {
        &self.agents[agent]
    }

    /// The merged team map.
    pub fn merged(&self) -> &OccupancyMap {
        &self.merged
    }

    /// Number of agents.
    pub fn n_agents(&self) -> usize {
        self.agents.len()
    }

    /// Projects a depth scan taken at (what the agent believes is) `estimated` into the agent's
    /// map and the merged map; each ray maps from its fan start distance on.
    pub fn integrate_scan(&mut self, agent: usize, estimated: Pose2, scan: &DepthScan, cfg: &SensorConfig, fan: &Fan) {
        let origin = (estimated.x_m / CELL_SIZE_M, estimated.y_m / CELL_SIZE_M);
        let vision_t = cfg.vision_range_m / CELL_SIZE_M;
        let heading = (estimated.heading_rad.cos(), estimated.heading_rad.sin());
        let (width, height) = (self.merged.explored.width(), self.merged.explored.height());
        let own = &mut self.agents[agent];
        let merged = &mut self.merged;
        // Box (in cell units) of the sensor and every ray's end: what this scan can explore.
        let mut reach_box = (origin.0, origin.1, origin.0, origin.1);
        let rays = fan.offsets.iter().zip(&fan.start_cells).zip(scan.ranges_m.iter().zip(&scan.hits));
        for ((&offset, &start_t), (&range_m, &hit)) in rays {
            let (c, s) = rotate(heading, offset);
            let range_t = f64::from(range_m) / CELL_SIZE_M;
            let reach_t = range_t.min(vision_t);
            let (fx, fy) = (origin.0 + c * reach_t, origin.1 + s * reach_t);
            reach_box = (reach_box.0.min(fx), reach_box.1.min(fy), reach_box.2.max(fx), reach_box.3.max(fy));
            let (own_explored, merged_explored) = (own.explored.as_mut_slice(), merged.explored.as_mut_slice());
            if start_t < reach_t {
                let from = (origin.0 + c * start_t, origin.1 + s * start_t);
                traverse_indexed(width, height, from, (c, s), reach_t - start_t, |index, dt| {
                    if dt + start_t < reach_t {
                        own_explored[index] = true;
                        merged_explored[index] = true;
                    }
                    true
                });
            }
            if hit && range_t <= vision_t {
                // Nudge past the face the ray stopped at, into the obstacle cell.
                let end_t = range_t + 1e-3;
                let end = Cell::from_metres(
                    (origin.0 + c * end_t) * CELL_SIZE_M,
                    (origin.1 + s * end_t) * CELL_SIZE_M,
                );
                if let Some(i) = merged.obstacle.index(end) {
                    own.set_obstacle(i);
                    merged.set_obstacle(i);
                }
            }
        }
        for corner in [(reach_box.0, reach_box.1), (reach_box.2, reach_box.3)] {
            let cell = Cell::new(corner.1.floor() as i32, corner.0.floor() as i32);
            own.grow_bounds(cell);
            merged.grow_bounds(cell);
        }
    }

    /// Marks the agent's estimated position as visited.
    pub fn mark_visited(&mut self, agent: usize, estimated: Pose2) {
        let cell = Cell::from_metres(estimated.x_m, estimated.y_m);
        OccupancyMap::set(&mut self.agents[agent].visited, cell);
        OccupancyMap::set(&mut self.merged.visited, cell);
    }

    /// After a forward action: if odometry moved less than [`COLLISION_THRESHOLD_M`], blocks a
    /// 2-cell-deep strip ahead of `before` (its width grows by 2 cells per consecutive stuck move,
    /// up to 9). Returns whether a collision was detected.
    pub fn record_forward(&mut self, agent: usize, before: Pose2, after: Pose2) -> bool {
        let moved = before.distance_m(after);
        let stuck = (after.x_m - before.x_m).abs() < STUCK_MOVE_M && (after.y_m - before.y_m).abs() < STUCK_MOVE_M;
        if moved >= COLLISION_THRESHOLD_M {
            self.collision_width[agent] = 1;
            return false;
        }
        let width = self.collision_width[agent];
        let (s, c) = before.heading_rad.sin_cos();
        let half = (width as i32 - 1) / 2;
        for depth in 0..COLLISION_DEPTH_CELLS {
            for lateral in -half..=half {
                let ahead_m = f64::from(COLLISION_AHEAD_CELLS + depth) * CELL_SIZE_M;
                let side_m = f64::from(lateral) * CELL_SIZE_M;
                let x = before.x_m + c * ahead_m - s * side_m;
                let y = before.y_m + s * ahead_m + c * side_m;
                let cell = Cell::from_metres(x, y);
                self.agents[agent].set_collision(cell);
                self.merged.set_collision(cell);
            }
        }
        self.collision_width[agent] = if stuck { (width + 2).min(COLLISION_MAX_WIDTH_CELLS) } else { 1 };
        true
    }
}

/// The maps of one agent that looked at the plan `free` from each of `poses` in turn (default
/// sensor, true poses): maps built by real casts, for tests of what reads them.
#[cfg(test)]
pub(crate) fn seen_from(free: &Grid<bool>, poses: &[Pose2]) -> TeamMaps {
    let cfg = SensorConfig::default();
    let fan = Fan::new(&cfg);
    let clearance = crate::space::clearance_cells(free);
    let mut maps = TeamMaps::new(1, free.width(), free.height());
    for &pose in poses {
        let mut scan = DepthScan::default();
        crate::sensor::cast(free, &clearance, pose, &cfg, &fan, &mut scan, |_| {});
        maps.integrate_scan(0, pose, &scan, &cfg, &fan);
    }
    maps
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open_room() -> Grid<bool> {
        let mut free = Grid::filled(200, 200, false);
        for r in 10..190 {
            for c in 10..190 {
                *free.get_mut(Cell::new(r, c)).expect("on grid") = true;
            }
        }
        free
    }

    #[test]
    fn unknown_cells_behind_a_seen_wall_are_not_in_sight() {
        // A 3-cell wall at columns 120..123, seen from 0.9 m west of it, facing it.
        let mut free = open_room();
        for r in 10..190 {
            for c in 120..123 {
                *free.get_mut(Cell::new(r, c)).expect("on grid") = false;
            }
        }
        let maps = seen_from(&free, &[Pose2::new(102.5 * CELL_SIZE_M, 100.5 * CELL_SIZE_M, 0.0)]);
        let merged = maps.merged();
        let (viewpoint, behind, open) = (Cell::new(100, 110), Cell::new(100, 130), Cell::new(100, 40));
        assert!(merged.obstacle().is_set(Cell::new(100, 120)), "the wall's face is mapped");
        assert!(!merged.explored().is_set(behind) && !merged.explored().is_set(open), "both targets are unknown");
        assert!(merged.obstacle_between((110.5, 100.5), (130.5, 100.5)));
        assert!(!merged.unseen_in_sight(viewpoint, behind), "hidden by the wall");
        assert!(merged.unseen_in_sight(viewpoint, open), "behind the agent, in the open");
        assert!(!merged.unseen_in_sight(viewpoint, Cell::new(100, 105)), "explored cells are seen");
        assert!(!merged.unseen_in_sight(viewpoint, Cell::new(100, 400)), "off the map");
    }

    #[test]
    fn fan_within_vision_range_has_no_gaps() {
        let free = open_room();
        let pose = Pose2::new(100.5 * CELL_SIZE_M, 100.5 * CELL_SIZE_M, 0.4);
        let maps = seen_from(&free, &[pose]);
        // Every cell whose centre lies inside the fan, 0.2–3.1 m out, is explored.
        let mut missing = 0;
        for r in 0..200 {
            for c in 0..200 {
                let (x, y) = Cell::new(r, c).centre_m();
                let (dx, dy) = (x - pose.x_m, y - pose.y_m);
                let d = dx.hypot(dy);
                let bearing = crate::geometry::wrap_angle(dy.atan2(dx) - pose.heading_rad);
                if d > 0.2 && d < 3.1 && bearing.abs() < 44f64.to_radians() && !maps.agent(0).explored().is_set(Cell::new(r, c)) {
                    missing += 1;
                }
            }
        }
        assert_eq!(missing, 0);
        assert_eq!(maps.agent(0).obstacle().count_true(), 0, "no wall within 3.2 m");
        assert_eq!(maps.merged(), maps.agent(0));
    }

    #[test]
    fn wall_cells_become_obstacles() {
        let free = open_room();
        // 1 m from the left wall (col 10), facing it.
        let maps = seen_from(&free, &[Pose2::new(30.5 * CELL_SIZE_M, 100.5 * CELL_SIZE_M, std::f64::consts::PI)]);
        let obstacles = maps.agent(0).obstacle();
        assert!(obstacles.count_true() > 30);
        for (cell, &o) in obstacles.iter_cells() {
            if o {
                assert!(!free.is_set(cell), "obstacle on free cell {cell:?}");
            }
        }
    }

    #[test]
    fn collision_block_widens_when_stuck() {
        let mut maps = TeamMaps::new(1, 100, 100);
        let p = Pose2::new(2.025, 2.025, 0.0);
        assert!(maps.record_forward(0, p, p));
        assert_eq!(maps.agent(0).collision().count_true(), 2);
        assert!(maps.record_forward(0, p, p));
        assert_eq!(maps.agent(0).collision().count_true(), 6);
        let moved = Pose2::new(2.275, 2.025, 0.0);
        assert!(!maps.record_forward(0, p, moved));
    }
}
