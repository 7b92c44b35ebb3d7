//! Seeded procedural multi-room floor plans: a binary space partition into rooms, optional
//! corridors, 10 cm walls with doors (every split gets at least one, so the plan is connected),
//! an optional cut corner for L-shaped outlines, and furniture-like clutter that never
//! disconnects the robot's free space. Same seed and config, same plan. [`office`] makes large
//! office floors with the [`ProceduralConfig::office`] preset.

use super::{FloorPlan, FloorPlanError};
use crate::grid::{CELL_SIZE_M, Cell, Grid};
use crate::space::{agent_radius_cells, navigable};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Settings of the generator; lengths in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ProceduralConfig {
    /// Smallest outer side (default 8 m).
    pub min_side_m: f64,
    /// Largest outer side (default 16 m).
    pub max_side_m: f64,
    /// Smallest room side (default 2.5 m).
    pub min_room_m: f64,
    /// Rooms larger than this side are always split further (default 6 m).
    pub max_room_m: f64,
    /// Wall thickness (default 0.10 m, HouseExpo's typical wall).
    pub wall_m: f64,
    /// Door width (default 0.9 m).
    pub door_m: f64,
    /// Corridor width (default 1.4 m).
    pub corridor_m: f64,
    /// Chance that a large split becomes a corridor (default 0.4).
    pub corridor_probability: f64,
    /// Chance that a split gets a second door (default 0.3).
    pub extra_door_probability: f64,
    /// Chance of an L-shaped outline (default 0.3).
    pub cut_corner_probability: f64,
    /// Largest number of clutter items per room (default 2).
    pub max_clutter_per_room: u32,
    /// Blocked margin around the plan, cells (default 10).
    pub margin_cells: usize,
}

impl Default for ProceduralConfig {
    fn default() -> Self {
        Self {
            min_side_m: 8.0,
            max_side_m: 16.0,
            min_room_m: 2.5,
            max_room_m: 6.0,
            wall_m: 0.10,
            door_m: 0.9,
            corridor_m: 1.4,
            corridor_probability: 0.4,
            extra_door_probability: 0.3,
            cut_corner_probability: 0.3,
            max_clutter_per_room: 2,
            margin_cells: 10,
        }
    }
}

impl ProceduralConfig {
    /// Large office and institutional floors (issue 27's training lever; the paper's HM3D
    /// "super large" scenes): outer sides of 20–45 m (roughly 300–2,000 m² free), mostly
    /// corridors between rows of rooms up to 7 m, wider corridors and a little more clutter.
    pub fn office() -> Self {
        Self {
            min_side_m: 20.0,
            max_side_m: 45.0,
            max_room_m: 7.0,
            corridor_m: 1.8,
            corridor_probability: 0.7,
            max_clutter_per_room: 3,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), FloorPlanError> {
        let bad = |m: &str| Err(FloorPlanError::ProceduralConfig(m.to_string()));
        let lengths = [
            self.min_side_m,
            self.max_side_m,
            self.min_room_m,
            self.max_room_m,
            self.wall_m,
            self.door_m,
            self.corridor_m,
        ];
        if lengths.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return bad("all lengths must be finite and positive");
        }
        if self.min_side_m > self.max_side_m {
            return bad("min_side_m exceeds max_side_m");
        }
        if self.max_side_m > 100.0 {
            return bad("max_side_m over 100 m");
        }
        if self.door_m + 2.0 * self.wall_m >= self.min_room_m {
            return bad("door_m must be smaller than min_room_m");
        }
        if 2.0 * self.min_room_m + self.wall_m > self.min_side_m {
            return bad("min_side_m must fit two rooms");
        }
        let probs = [
            self.corridor_probability,
            self.extra_door_probability,
            self.cut_corner_probability,
        ];
        if probs.iter().any(|p| !(0.0..=1.0).contains(p)) {
            return bad("probabilities must lie in [0, 1]");
        }
        Ok(())
    }
}

/// An axis-aligned block of cells, half-open: rows `r0..r1`, columns `c0..c1`.
#[derive(Debug, Clone, Copy)]
struct Rect {
    r0: i32,
    r1: i32,
    c0: i32,
    c1: i32,
}

impl Rect {
    fn rows(&self) -> i32 {
        self.r1 - self.r0
    }
    fn cols(&self) -> i32 {
        self.c1 - self.c0
    }
}

/// A wall that must get a door: horizontal walls (`across_rows`) occupy rows `at..at+thick` over
/// columns `lo..hi`; vertical ones columns `at..at+thick` over rows `lo..hi`.
#[derive(Debug, Clone, Copy)]
struct Wall {
    across_rows: bool,
    at: i32,
    lo: i32,
    hi: i32,
}

struct Builder<'a> {
    cfg: &'a ProceduralConfig,
    rng: ChaCha8Rng,
    free: Grid<bool>,
    rooms: Vec<Rect>,
    walls: Vec<Wall>,
    doors: Vec<Rect>,
    wall_cells: i32,
    min_room: i32,
    max_room: i32,
}

fn cells(m: f64) -> i32 {
    (m / CELL_SIZE_M).round() as i32
}

/// Generates one plan from `seed`, named `proc-<seed>`.
pub fn generate(seed: u64, cfg: &ProceduralConfig) -> Result<FloorPlan, FloorPlanError> {
    generate_named(format!("proc-{seed}"), seed, cfg)
}

/// A large office floor ([`ProceduralConfig::office`]) from `seed`, named `office-<seed>`.
pub fn office(seed: u64) -> Result<FloorPlan, FloorPlanError> {
    generate_named(format!("office-{seed}"), seed, &ProceduralConfig::office())
}

fn generate_named(name: String, seed: u64, cfg: &ProceduralConfig) -> Result<FloorPlan, FloorPlanError> {
    cfg.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let width = cells(rng.random_range(cfg.min_side_m..=cfg.max_side_m));
    let height = cells(rng.random_range(cfg.min_side_m..=cfg.max_side_m));
    let m = cfg.margin_cells as i32;
    let t = cells(cfg.wall_m).max(1);
    let total_w = (width + 2 * m) as usize;
    let total_h = (height + 2 * m) as usize;
    let mut b = Builder {
        cfg,
        rng,
        free: Grid::filled(total_w, total_h, false),
        rooms: Vec::new(),
        walls: Vec::new(),
        doors: Vec::new(),
        wall_cells: t,
        min_room: cells(cfg.min_room_m),
        max_room: cells(cfg.max_room_m),
    };
    let interior = Rect {
        r0: m + t,
        r1: m + height - t,
        c0: m + t,
        c1: m + width - t,
    };
    b.set_rect(interior, true);
    b.split(interior, 0);
    b.carve_doors();
    b.cut_corner(interior);
    b.keep_largest_component();
    b.add_clutter();
    FloorPlan::new(name, b.free).ok_or_else(|| {
        FloorPlanError::ProceduralConfig("generated plan has no free cell".into())
    })
}

impl Builder<'_> {
    fn set_rect(&mut self, r: Rect, value: bool) {
        for row in r.r0.max(0)..r.r1 {
            for col in r.c0.max(0)..r.c1 {
                if let Some(v) = self.free.get_mut(Cell::new(row, col)) {
                    *v = value;
                }
            }
        }
    }

    fn split(&mut self, r: Rect, depth: u32) {
        let t = self.wall_cells;
        let can_rows = r.rows() >= 2 * self.min_room + t;
        let can_cols = r.cols() >= 2 * self.min_room + t;
        let must = r.rows() > self.max_room || r.cols() > self.max_room;
        if !(can_rows || can_cols) || (!must && self.rng.random_bool(0.35)) {
            self.rooms.push(r);
            return;
        }
        // Split across the longer side, so rooms stay compact.
        let across_rows = if can_rows && can_cols { r.rows() >= r.cols() } else { can_rows };
        let (lo, hi) = if across_rows { (r.r0, r.r1) } else { (r.c0, r.c1) };
        let corridor = cells(self.cfg.corridor_m);
        let span = hi - lo;
        let use_corridor = depth <= 1
            && span >= 2 * self.min_room + 2 * t + corridor
            && self.rng.random_bool(self.cfg.corridor_probability);
        let gap = if use_corridor { 2 * t + corridor } else { t };
        let at = self.rng.random_range(lo + self.min_room..=hi - self.min_room - gap);
        let (first, second, corridor_rect) = if across_rows {
            (
                Rect { r1: at, ..r },
                Rect { r0: at + gap, ..r },
                Rect { r0: at + t, r1: at + gap - t, ..r },
            )
        } else {
            (
                Rect { c1: at, ..r },
                Rect { c0: at + gap, ..r },
                Rect { c0: at + t, c1: at + gap - t, ..r },
            )
        };
        let (wlo, whi) = if across_rows { (r.c0, r.c1) } else { (r.r0, r.r1) };
        let add_wall = |b: &mut Self, at: i32| {
            let rect = if across_rows {
                Rect { r0: at, r1: at + t, ..r }
            } else {
                Rect { c0: at, c1: at + t, ..r }
            };
            b.set_rect(rect, false);
            b.walls.push(Wall {
                across_rows,
                at,
                lo: wlo,
                hi: whi,
            });
        };
        add_wall(self, at);
        if use_corridor {
            add_wall(self, at + gap - t);
            self.rooms.push(corridor_rect);
        }
        self.split(first, depth + 1);
        self.split(second, depth + 1);
    }

    fn door_fits(&self, w: &Wall, start: i32, width: i32) -> bool {
        let t = self.wall_cells;
        (start..start + width).all(|k| {
            let (before, after) = if w.across_rows {
                (Cell::new(w.at - 1, k), Cell::new(w.at + t, k))
            } else {
                (Cell::new(k, w.at - 1), Cell::new(k, w.at + t))
            };
            self.free.is_set(before) && self.free.is_set(after)
        })
    }

    fn carve_doors(&mut self) {
        let width = cells(self.cfg.door_m);
        let walls = self.walls.clone();
        for w in &walls {
            let doors = if self.rng.random_bool(self.cfg.extra_door_probability) { 2 } else { 1 };
            for _ in 0..doors {
                let lo = w.lo + 1;
                let hi = (w.hi - width - 1).max(lo);
                let mut chosen = None;
                for _ in 0..64 {
                    let s = self.rng.random_range(lo..=hi);
                    if self.door_fits(w, s, width) {
                        chosen = Some(s);
                        break;
                    }
                }
                let s = chosen.unwrap_or_else(|| self.rng.random_range(lo..=hi));
                let t = self.wall_cells;
                let door = if w.across_rows {
                    Rect { r0: w.at, r1: w.at + t, c0: s, c1: s + width }
                } else {
                    Rect { r0: s, r1: s + width, c0: w.at, c1: w.at + t }
                };
                self.set_rect(door, true);
                self.doors.push(door);
            }
        }
    }

    fn cut_corner(&mut self, interior: Rect) {
        if !self.rng.random_bool(self.cfg.cut_corner_probability) {
            return;
        }
        let dr = (f64::from(interior.rows()) * self.rng.random_range(0.25..0.45)) as i32;
        let dc = (f64::from(interior.cols()) * self.rng.random_range(0.25..0.45)) as i32;
        let top = self.rng.random_bool(0.5);
        let left = self.rng.random_bool(0.5);
        let (r0, r1) = if top { (0, interior.r0 + dr) } else { (interior.r1 - dr, i32::MAX / 2) };
        let (c0, c1) = if left { (0, interior.c0 + dc) } else { (interior.c1 - dc, i32::MAX / 2) };
        let r1 = r1.min(self.free.height() as i32);
        let c1 = c1.min(self.free.width() as i32);
        self.set_rect(Rect { r0, r1, c0, c1 }, false);
        // A wall along the new outline.
        let t = self.wall_cells;
        let wall = |a: i32, b: i32| (a - t).max(0)..(b + t);
        for row in wall(r0, r1) {
            for col in wall(c0, c1) {
                let inside = row >= r0 && row < r1 && col >= c0 && col < c1;
                if !inside && let Some(v) = self.free.get_mut(Cell::new(row, col)) {
                    *v = false;
                }
            }
        }
    }

    fn largest_navigable(&self) -> usize {
        let nav = navigable(&self.free, agent_radius_cells());
        nav.components().1.into_iter().max().unwrap_or(0)
    }

    fn keep_largest_component(&mut self) {
        let nav = navigable(&self.free, agent_radius_cells());
        let (labels, sizes) = nav.components();
        let Some((best, _)) = sizes.iter().enumerate().max_by_key(|(_, s)| **s) else {
            return;
        };
        let keep_id = best as u32 + 1;
        let keep = labels.map(|&l| l == keep_id).dilate_disc(agent_radius_cells() + 1.0);
        for (f, k) in self.free.as_mut_slice().iter_mut().zip(keep.as_slice()) {
            *f &= *k;
        }
    }

    fn add_clutter(&mut self) {
        let rooms = self.rooms.clone();
        let clearance = cells(0.6);
        let mut reference = self.largest_navigable();
        for room in rooms {
            let n = self.rng.random_range(0..=self.cfg.max_clutter_per_room);
            for _ in 0..n {
                let h = self.rng.random_range(cells(0.3)..=cells(1.0));
                let w = self.rng.random_range(cells(0.3)..=cells(1.0));
                if room.rows() <= h + 2 || room.cols() <= w + 2 {
                    continue;
                }
                let r0 = self.rng.random_range(room.r0..=room.r1 - h);
                let c0 = self.rng.random_range(room.c0..=room.c1 - w);
                let item = Rect { r0, r1: r0 + h, c0, c1: c0 + w };
                let near_door = self.doors.iter().any(|d| {
                    item.r0 < d.r1 + clearance
                        && d.r0 - clearance < item.r1
                        && item.c0 < d.c1 + clearance
                        && d.c0 - clearance < item.c1
                });
                if near_door {
                    continue;
                }
                let before = self.free.clone();
                self.set_rect(item, false);
                let after = self.largest_navigable();
                // Accept only if the robot's space stays in one piece: the largest component may
                // shrink by about the item's grown footprint, no more.
                let grown = ((h + 6) * (w + 6)) as usize;
                if after + grown < reference {
                    self.free = before;
                } else {
                    reference = after;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_plan_and_connected() {
        let cfg = ProceduralConfig::default();
        for seed in 0..8 {
            let a = generate(seed, &cfg).expect("plan");
            let b = generate(seed, &cfg).expect("plan");
            assert_eq!(a, b, "seed {seed}");
            let nav = navigable(a.free(), agent_radius_cells());
            let (_, sizes) = nav.components();
            let total: usize = sizes.iter().sum();
            let largest = sizes.iter().copied().max().unwrap_or(0);
            // Almost all of the robot's space is one component (slivers behind clutter aside).
            assert!(largest as f64 >= 0.97 * total as f64, "seed {seed}: {sizes:?}");
            assert!(a.free_area_m2() > 30.0, "seed {seed}: {}", a.free_area_m2());
        }
        assert_ne!(generate(1, &cfg).expect("plan"), generate(2, &cfg).expect("plan"));
    }

    /// Office floors are large, connected and still reproducible.
    #[test]
    fn office_floors_are_large_and_connected() {
        for seed in 0..3 {
            let plan = office(seed).expect("plan");
            assert_eq!(plan, office(seed).expect("plan"), "seed {seed}");
            assert_eq!(plan.name(), format!("office-{seed}"));
            let area = plan.free_area_m2();
            assert!((250.0..=2_000.0).contains(&area), "seed {seed}: {area} m²");
            let (_, sizes) = navigable(plan.free(), agent_radius_cells()).components();
            let largest = sizes.iter().copied().max().unwrap_or(0);
            assert!(largest as f64 >= 0.97 * sizes.iter().sum::<usize>() as f64, "seed {seed}: {sizes:?}");
        }
    }

    #[test]
    fn bad_config_is_rejected() {
        let cfg = ProceduralConfig {
            min_side_m: f64::NAN,
            ..ProceduralConfig::default()
        };
        assert!(generate(0, &cfg).is_err());
        let cfg = ProceduralConfig {
            door_m: 5.0,
            ..ProceduralConfig::default()
        };
        assert!(generate(0, &cfg).is_err());
    }
}
