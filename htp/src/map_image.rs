//! ANS-Merge's and MAANS's map images: each agent's view of the team's merged map as
//! [`MAP_CHANNELS`](crate::observation::MAP_CHANNELS) channels of [`MAP_SIDE`]² pixels, after
//! Neural-SLAM's 8-channel global-policy input (a local window and the whole map, each as
//! obstacles, explored area, position and trail), and the goal grid over the same global frame.
//!
//! Channels, in order: local window (obstacles, explored fraction, own trail), whole map
//! (obstacles, explored fraction, frontiers, own position, own trail). Neural-SLAM's local
//! window moves only at global steps, so its position channel tells where the agent is inside
//! it; ours is centred on the agent at every decision, where that channel would be constant, so
//! the whole map's frontier cells take its place.

use crate::observation::{GOAL_CELLS, GOAL_GRID_SIDE, MAP_SIDE, MAP_VALUES};
use mantm_common::grid::{CELL_SIZE_M, Cell, Grid};

/// Side of the local window, metres (Neural-SLAM's 240 cells of 5 cm), centred on the agent
/// and aligned with the world.
pub const LOCAL_WINDOW_M: f64 = 12.0;

/// A square of the map seen as [`MAP_SIDE`]² pixels: its corner and pixel size, in cells.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    row0: f64,
    col0: f64,
    pixel_cells: f64,
}

impl Window {
    /// The pixel holding `cell`, if inside.
    fn pixel(&self, cell: Cell) -> Option<usize> {
        let r = ((f64::from(cell.row) - self.row0) / self.pixel_cells).floor();
        let c = ((f64::from(cell.col) - self.col0) / self.pixel_cells).floor();
        let side = MAP_SIDE as f64;
        (r >= 0.0 && c >= 0.0 && r < side && c < side).then(|| r as usize * MAP_SIDE + c as usize)
    }

    /// Cell rows (or columns) of pixel row (or column) `i` from corner `start`: those that
    /// [`Window::pixel`] puts there (index `c` with `start + i·p ≤ c < start + (i + 1)·p`), at
    /// least one.
    fn span(start: f64, pixel_cells: f64, i: usize) -> std::ops::Range<i32> {
        let lo = (start + i as f64 * pixel_cells).ceil() as i32;
        let hi = ((start + (i + 1) as f64 * pixel_cells).ceil() as i32).max(lo + 1);
        lo..hi
    }

    /// Per pixel: whether any cell is set in `grid`, and the set fraction (cells outside the
    /// grid count as unset).
    fn pool(&self, grid: &Grid<bool>) -> (Vec<f32>, Vec<f32>) {
        let mut any = vec![0.0; MAP_SIDE * MAP_SIDE];
        let mut fraction = vec![0.0; MAP_SIDE * MAP_SIDE];
        for pr in 0..MAP_SIDE {
            let rows = Self::span(self.row0, self.pixel_cells, pr);
            for pc in 0..MAP_SIDE {
                let cols = Self::span(self.col0, self.pixel_cells, pc);
                let total = rows.len() * cols.len();
                let set = rows.clone().flat_map(|r| cols.clone().map(move |c| Cell::new(r, c))).filter(|&c| grid.is_set(c)).count();
                any[pr * MAP_SIDE + pc] = if set > 0 { 1.0 } else { 0.0 };
                fraction[pr * MAP_SIDE + pc] = set as f32 / total as f32;
            }
        }
        (any, fraction)
    }
}

/// The whole map's square frame, shared by the global channels and the goal grid: the map
/// grid's larger side, from its origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalFrame {
    side_cells: f64,
}

impl GlobalFrame {
    /// The frame of maps shaped like `grid`.
    pub fn of<T>(grid: &Grid<T>) -> Self {
        Self { side_cells: grid.width().max(grid.height()).max(1) as f64 }
    }

    /// Centre of goal region `k` (row-major over [`GOAL_GRID_SIDE`]²), metres.
    pub fn region_centre_m(&self, k: usize) -> (f64, f64) {
        let region_m = self.side_cells * CELL_SIZE_M / GOAL_GRID_SIDE as f64;
        let (r, c) = (k / GOAL_GRID_SIDE, k % GOAL_GRID_SIDE);
        ((c as f64 + 0.5) * region_m, (r as f64 + 0.5) * region_m)
    }

    /// Every region's centre, metres, in action order.
    pub fn region_centres_m(&self) -> Vec<(f64, f64)> {
        (0..GOAL_CELLS).map(|k| self.region_centre_m(k)).collect()
    }

    fn window(&self) -> Window {
        Window { row0: 0.0, col0: 0.0, pixel_cells: self.side_cells / MAP_SIDE as f64 }
    }
}

fn quantise(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// The team's merged map as ANS-Merge and MAANS see it: obstacle and explored cells.
#[derive(Debug, Clone, Copy)]
pub struct MergedView<'a> {
    /// Obstacle cells.
    pub obstacle: &'a Grid<bool>,
    /// Explored cells.
    pub explored: &'a Grid<bool>,
}

/// Every agent's image, agents × [`MAP_VALUES`]: `trails` are the agents' visited cells (on
/// their own maps), `positions_m` their estimated positions, `frontier_cells` the merged map's
/// frontier cells.
pub fn map_images(merged: MergedView<'_>, trails: &[&Grid<bool>], positions_m: &[(f64, f64)], frontier_cells: impl IntoIterator<Item = Cell>) -> Vec<u8> {
    let global = GlobalFrame::of(merged.explored).window();
    let (obstacles, _) = global.pool(merged.obstacle);
    let (_, explored) = global.pool(merged.explored);
    let mut frontiers = vec![0.0f32; MAP_SIDE * MAP_SIDE];
    for p in frontier_cells.into_iter().filter_map(|c| global.pixel(c)) {
        frontiers[p] = 1.0;
    }
    let local_cells = LOCAL_WINDOW_M / CELL_SIZE_M;
    let mut out = Vec::with_capacity(positions_m.len() * MAP_VALUES);
    for (trail, &(x, y)) in trails.iter().zip(positions_m) {
        let here = Cell::from_metres(x, y);
        let local = Window { row0: f64::from(here.row) + 0.5 - local_cells / 2.0, col0: f64::from(here.col) + 0.5 - local_cells / 2.0, pixel_cells: local_cells / MAP_SIDE as f64 };
        let (local_obstacles, _) = local.pool(merged.obstacle);
        let (_, local_explored) = local.pool(merged.explored);
        let (local_trail, _) = local.pool(trail);
        let (global_trail, _) = global.pool(trail);
        let mut position = vec![0.0f32; MAP_SIDE * MAP_SIDE];
        if let Some(p) = global.pixel(here) {
            position[p] = 1.0;
        }
        for channel in [&local_obstacles, &local_explored, &local_trail, &obstacles, &explored, &frontiers, &position, &global_trail] {
            out.extend(channel.iter().map(|&v| quantise(v)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::MAP_CHANNELS;

    #[test]
    fn images_place_the_map_the_agent_and_its_trail_in_their_channels() {
        let (mut obstacle, mut explored, mut trail) = (Grid::filled(200, 100, false), Grid::filled(200, 100, false), Grid::filled(200, 100, false));
        // Explore the left half with a wall at column 50; the agent walked along row 20.
        for r in 0..100 {
            for c in 0..100 {
                *explored.get_mut(Cell::new(r, c)).expect("inside") = true;
                *obstacle.get_mut(Cell::new(r, c)).expect("inside") = c == 50;
            }
        }
        for c in 10..40 {
            *trail.get_mut(Cell::new(20, c)).expect("inside") = true;
        }
        let merged = MergedView { obstacle: &obstacle, explored: &explored };
        let images = map_images(merged, &[&trail], &[(1.0, 1.0)], [Cell::new(50, 99)]);
        assert_eq!(images.len(), MAP_VALUES);
        let channel = |k: usize| &images[k * MAP_SIDE * MAP_SIDE..(k + 1) * MAP_SIDE * MAP_SIDE];
        let at = |k: usize, cell: Cell| channel(k)[GlobalFrame::of(&explored).window().pixel(cell).expect("inside")];
        // Global: 200 cells over 32 pixels (6.25 cells each); the map is 100 rows, so the lower
        // half of the square is outside it.
        assert_eq!(at(3, Cell::new(10, 50)), 255, "the wall is an obstacle");
        assert_eq!(at(3, Cell::new(10, 10)), 0);
        assert_eq!(at(4, Cell::new(10, 10)), 255, "explored");
        assert_eq!(at(4, Cell::new(10, 150)), 0, "unexplored");
        assert_eq!(at(5, Cell::new(50, 99)), 255, "the frontier cell");
        assert_eq!(channel(5).iter().filter(|&&v| v > 0).count(), 1);
        assert_eq!(at(6, Cell::from_metres(1.0, 1.0)), 255, "the agent");
        assert_eq!(channel(6).iter().filter(|&&v| v > 0).count(), 1);
        assert_eq!(at(7, Cell::new(20, 25)), 255, "the trail");
        assert_eq!(at(7, Cell::new(60, 25)), 0);
        // Local: 12 m = 240 cells centred on the agent at cell (20, 20), half of it off the
        // map; the trail runs right of the centre, the wall further right.
        let local_pixel = |r: i32, c: i32| {
            let half = 120.0;
            let p = 240.0 / MAP_SIDE as f64;
            (((f64::from(r) - 20.5 + half) / p) as usize) * MAP_SIDE + ((f64::from(c) - 20.5 + half) / p) as usize
        };
        assert_eq!(channel(1)[local_pixel(20, 20)], 255);
        assert_eq!(channel(1)[local_pixel(-50, 20)], 0, "off the map is unexplored");
        assert_eq!(channel(2)[local_pixel(20, 30)], 255);
        assert_eq!(channel(2)[local_pixel(40, 30)], 0);
        assert_eq!(channel(0)[local_pixel(20, 50)], 255, "the wall, 1.5 m right of the agent");
        assert_eq!(channel(0)[local_pixel(20, 30)], 0);
        assert_eq!(images.len(), MAP_CHANNELS * MAP_SIDE * MAP_SIDE);
    }

    #[test]
    fn goal_regions_tile_the_global_square() {
        let frame = GlobalFrame::of(&Grid::filled(400, 160, false));
        let side_m = 400.0 * CELL_SIZE_M;
        let centres = frame.region_centres_m();
        assert_eq!(centres.len(), GOAL_CELLS);
        assert_eq!(centres[0], (side_m / 16.0, side_m / 16.0));
        assert_eq!(centres[GOAL_CELLS - 1], (side_m * 15.0 / 16.0, side_m * 15.0 / 16.0));
        assert_eq!(centres[1].1, centres[0].1, "row-major");
    }
}
