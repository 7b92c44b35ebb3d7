//! The depth sensor: a 2-D fan of rays cast on the true plan from the true pose.
//!
//! The paper's agents carry a 90° RGB-D camera with a 0–10 m range, and the mapper keeps points
//! within 3.2 m (`vision_range` 64 cells). Here the camera is a planar fan of rays (no vertical
//! field of view: walls span floor to ceiling in a floor plan, and there is no furniture height).
//! As in the official code, no noise is added to depth.

use crate::geometry::Pose2;
use crate::grid::{CELL_SIZE_M, Grid};
use crate::raycast::{rotate, traverse_indexed};
use serde::{Deserialize, Serialize};

/// Depth-sensor settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SensorConfig {
    /// Horizontal field of view, degrees (default 90, habitat HFOV).
    pub hfov_deg: f64,
    /// Number of rays across the field of view (default 105: at 3.2 m adjacent rays are 4.8 cm
    /// apart, under one 5 cm cell, so every cell whose centre lies in the fan is crossed).
    pub n_rays: usize,
    /// Largest depth reading, metres (default 10); farther returns read as this, with no hit.
    pub max_range_m: f64,
    /// Points up to this distance update the map, metres (default 3.2, `vision_range` 64 cells).
    pub vision_range_m: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            hfov_deg: 90.0,
            n_rays: 105,
            max_range_m: 10.0,
            vision_range_m: 3.2,
        }
    }
}

impl SensorConfig {
    /// Checks the ranges and counts; returns what is wrong.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.hfov_deg.is_finite() && self.hfov_deg > 0.0 && self.hfov_deg <= 360.0) {
            return Err(format!("hfov_deg must be in (0, 360], got {}", self.hfov_deg));
        }
        if !(2..=4096).contains(&self.n_rays) {
            return Err(format!("n_rays must be in 2..=4096, got {}", self.n_rays));
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > 0.0 && self.max_range_m <= 50.0) {
            return Err(format!("max_range_m must be in (0, 50], got {}", self.max_range_m));
        }
        if !(self.vision_range_m > 0.0 && self.vision_range_m <= self.max_range_m) {
            return Err(format!(
                "vision_range_m must be in (0, max_range_m], got {}",
                self.vision_range_m
            ));
        }
        Ok(())
    }

    /// Ray angles relative to the heading, radians, from the right edge (negative) to the left.
    pub fn ray_offsets_rad(&self) -> Vec<f64> {
        let fov = self.hfov_deg.to_radians();
        let n = self.n_rays;
        (0..n)
            .map(|i| -fov / 2.0 + fov * i as f64 / (n - 1) as f64)
            .collect()
    }

    /// Distance in cells from which each ray maps: a coarse-to-fine fan. With `n_rays − 1` a
    /// multiple of 8, every 8th ray maps from the sensor, the rays halfway between from 1/8 of
    /// the vision range, the next from 1/4, the rest from 1/2: the spacing between mapping rays
    /// stays under one cell everywhere, with a third fewer cell visits. Otherwise every ray maps
    /// from the sensor.
    pub fn ray_start_cells(&self) -> Vec<f64> {
        let vision_t = self.vision_range_m / CELL_SIZE_M;
        let thin = (self.n_rays - 1) % 8 == 0;
        (0..self.n_rays)
            .map(|i| match (thin, i.trailing_zeros()) {
                (false, _) | (true, 3..) => 0.0,
                (true, 2) => vision_t / 8.0,
                (true, 1) => vision_t / 4.0,
                (true, _) => vision_t / 2.0,
            })
            .collect()
    }

    /// The ray offsets as `(cos, sin)` pairs, so rays are rotated without trigonometry per step.
    pub fn ray_offsets(&self) -> Vec<(f64, f64)> {
        self.ray_offsets_rad().into_iter().map(|a| (a.cos(), a.sin())).collect()
    }
}

/// One depth reading per ray: range in metres, and whether it hit an obstacle within range.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DepthScan {
    /// Range per ray, metres, at most `max_range_m`.
    pub ranges_m: Vec<f32>,
    /// True where the ray hit an obstacle before `max_range_m`.
    pub hits: Vec<bool>,
}

/// The fixed geometry of a sensor fan: each ray's `(cos, sin)` relative to the heading and the
/// distance (cells) from which it maps, as [`SensorConfig`] derives them.
#[derive(Debug, Clone, PartialEq)]
pub struct Fan {
    /// Per-ray `(cos, sin)` of the angle to the heading.
    pub offsets: Vec<(f64, f64)>,
    /// Per-ray distance in cells from which the ray maps.
    pub start_cells: Vec<f64>,
}

impl Fan {
    /// The fan of a sensor configuration.
    pub fn new(cfg: &SensorConfig) -> Self {
        Self {
            offsets: cfg.ray_offsets(),
            start_cells: cfg.ray_start_cells(),
        }
    }
}

/// Margin, in cells, between a ray's skipped start and the obstacle clearance at the sensor.
const SKIP_MARGIN_CELLS: f64 = 2.0;

/// Casts the fan from `pose` on the true plan (`free`, with its [`clearance_cells`] field),
/// writing the scan and calling `on_seen` with the row-major index of every cell a ray maps
/// within the vision range (the obstacle cell it stops at included). A ray whose mapping starts
/// further out than the sensor's clearance to any obstacle skips straight there.
///
/// [`clearance_cells`]: crate::space::clearance_cells
pub fn cast(
    free: &Grid<bool>,
    clearance: &Grid<f32>,
    pose: Pose2,
    cfg: &SensorConfig,
    fan: &Fan,
    scan: &mut DepthScan,
    mut on_seen: impl FnMut(usize),
) {
    scan.ranges_m.clear();
    scan.hits.clear();
    let origin = (pose.x_m / CELL_SIZE_M, pose.y_m / CELL_SIZE_M);
    let max_t = cfg.max_range_m / CELL_SIZE_M;
    let vision_t = cfg.vision_range_m / CELL_SIZE_M;
    let free_cells = free.as_slice();
    let heading = (pose.heading_rad.cos(), pose.heading_rad.sin());
    let origin_clearance = clearance
        .get(crate::grid::Cell::from_metres(pose.x_m, pose.y_m))
        .map_or(0.0, |&c| f64::from(c));
    for (&offset, &start_t) in fan.offsets.iter().zip(&fan.start_cells) {
        let dir = rotate(heading, offset);
        let skip_t = if start_t + SKIP_MARGIN_CELLS <= origin_clearance { start_t } else { 0.0 };
        let from = (origin.0 + dir.0 * skip_t, origin.1 + dir.1 * skip_t);
        let mut range_t = max_t;
        let mut hit = false;
        let mut inside = false;
        // Cell by cell as far as the map is updated; past it only the hit matters.
        let near_t = (vision_t + 1.0).min(max_t);
        traverse_indexed(free.width(), free.height(), from, dir, near_t - skip_t, |index, dt| {
            inside = true;
            let t = dt + skip_t;
            if t <= vision_t && t >= start_t {
                on_seen(index);
            }
            if !free_cells[index] {
                range_t = t;
                hit = true;
                return false;
            }
            true
        });
        if !inside {
            // Off the grid counts as a wall at the origin.
            range_t = 0.0;
            hit = true;
        } else if !hit && near_t < max_t {
            if let Some(t) = march_to_hit(free, clearance, origin, dir, near_t, max_t) {
                range_t = t;
                hit = true;
            }
        }
        scan.ranges_m.push((range_t.min(max_t) * CELL_SIZE_M) as f32);
        scan.hits.push(hit);
    }
}

/// Clearance (cells) from which the far-field march jumps instead of stepping cell by cell.
const JUMP_CLEARANCE_CELLS: f64 = 3.0;
/// Cells stepped exactly when the march is close to an obstacle.
const EXACT_STRIDE_CELLS: f64 = 3.0;

/// The entry distance (cells) of the first blocked cell along the ray from `t0` to `max_t`, by
/// sphere tracing on the clearance field: from a cell whose centre is `c` cells from the nearest
/// blocked centre, the ray can advance `c − 2` (> c − √2, the worst case from any point of the
/// cell to any point of a blocked cell) without entering one; near obstacles it steps exactly.
fn march_to_hit(free: &Grid<bool>, clearance: &Grid<f32>, origin: (f64, f64), dir: (f64, f64), t0: f64, max_t: f64) -> Option<f64> {
    let (w, h) = (free.width(), free.height());
    let free_cells = free.as_slice();
    let mut t = t0;
    while t <= max_t {
        let (x, y) = (origin.0 + dir.0 * t, origin.1 + dir.1 * t);
        let (col, row) = (x.floor(), y.floor());
        if col < 0.0 || row < 0.0 || col >= w as f64 || row >= h as f64 {
            return Some(t);
        }
        let c = f64::from(clearance.as_slice()[row as usize * w + col as usize]);
        if c >= JUMP_CLEARANCE_CELLS {
            t += c - 2.0;
            continue;
        }
        let mut hit = None;
        traverse_indexed(w, h, (x, y), dir, EXACT_STRIDE_CELLS, |i, dt| {
            if free_cells[i] {
                return true;
            }
            hit = Some(t + dt);
            false
        });
        if let Some(th) = hit {
            return (th <= max_t).then_some(th);
        }
        t += EXACT_STRIDE_CELLS;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;

    #[test]
    fn far_field_march_matches_exact_traversal() {
        use crate::floorplan::{LoadOptions, bundled};
        use crate::raycast::traverse;
        let plan = bundled::by_name("cd2b548a", &LoadOptions::default()).expect("plan");
        let free = plan.free();
        let clearance = crate::space::clearance_cells(free);
        let cfg = SensorConfig::default();
        let fan = Fan::new(&cfg);
        let mut scan = DepthScan::default();
        let mut checked = 0;
        for (k, (cell, &f)) in free.iter_cells().enumerate() {
            if !f || k % 997 != 0 {
                continue;
            }
            let (x, y) = cell.centre_m();
            let pose = Pose2::new(x, y, k as f64 * 0.37);
            cast(free, &clearance, pose, &cfg, &fan, &mut scan, |_| {});
            let origin = (x / CELL_SIZE_M, y / CELL_SIZE_M);
            for (i, &offset) in fan.offsets.iter().enumerate() {
                let dir = rotate((pose.heading_rad.cos(), pose.heading_rad.sin()), offset);
                let mut exact = cfg.max_range_m / CELL_SIZE_M;
                traverse(origin, dir, exact, |c, t| {
                    if free.is_set(c) {
                        return true;
                    }
                    exact = t;
                    false
                });
                let exact_m = (exact * CELL_SIZE_M) as f32;
                assert!((scan.ranges_m[i] - exact_m).abs() < 1e-4, "{cell:?} ray {i}: {} vs {exact_m}", scan.ranges_m[i]);
                checked += 1;
            }
        }
        assert!(checked > 1000);
    }

    #[test]
    fn wall_distance_is_measured() {
        // Free 40×40 room with a wall column at col 30.
        let mut free = Grid::filled(40, 40, true);
        for r in 0..40 {
            *free.get_mut(Cell::new(r, 30)).expect("on grid") = false;
        }
        let cfg = SensorConfig {
            n_rays: 3,
            ..SensorConfig::default()
        };
        let pose = Pose2::new(10.5 * CELL_SIZE_M, 20.5 * CELL_SIZE_M, 0.0);
        let mut scan = DepthScan::default();
        let mut seen = 0;
        let clearance = crate::space::clearance_cells(&free);
        cast(&free, &clearance, pose, &cfg, &Fan::new(&cfg), &mut scan, |_| seen += 1);
        // Central ray: wall face at col 30 → 19.5 cells = 0.975 m.
        assert!((scan.ranges_m[1] - 0.975).abs() < 1e-4, "{:?}", scan.ranges_m);
        assert!(scan.hits[1]);
        // Rays at ±45° hit the wall at 19.5·√2 cells.
        assert!((f64::from(scan.ranges_m[0]) - 19.5 * 2f64.sqrt() * CELL_SIZE_M).abs() < 1e-3);
        assert!(seen > 0);
    }
}
