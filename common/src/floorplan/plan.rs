//! The floor plan itself ([`FloorPlan`]: free cells on the 5 cm grid) and how plans are loaded
//! ([`LoadOptions`]); every loader builds on these.

use super::error::FloorPlanError;
use crate::grid::{CELL_SIZE_M, Grid};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Default margin of blocked cells added around every loaded plan.
pub const DEFAULT_MARGIN_CELLS: usize = 10;
/// Default largest side of a plan, metres (HouseExpo plans reach about 37 m).
pub const DEFAULT_MAX_SIDE_M: f64 = 100.0;

/// A floor plan on the 5 cm grid: `true` cells are free space, everything else (walls, outside,
/// unknown) is blocked. Construction guarantees at least one free cell.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FloorPlan {
    name: String,
    free: Grid<bool>,
}

impl FloorPlan {
    /// Wraps a free-space grid; `None` when it has no free cell.
    pub fn new(name: impl Into<String>, free: Grid<bool>) -> Option<Self> {
        (free.count_true() > 0).then(|| Self {
            name: name.into(),
            free,
        })
    }

    /// A plan drawn in text: `.` is free, anything else blocked; each character becomes a square
    /// of `cells_per_char` × `cells_per_char` cells. Rows must have equal lengths. Handy for
    /// hand-built test plans whose answers are known.
    pub fn from_ascii(name: &str, rows: &[&str], cells_per_char: usize) -> Option<Self> {
        let width_chars = rows.first()?.chars().count();
        if cells_per_char == 0 || rows.iter().any(|r| r.chars().count() != width_chars) {
            return None;
        }
        let k = cells_per_char;
        let mut free = Grid::filled(width_chars * k, rows.len() * k, false);
        for (r, line) in rows.iter().enumerate() {
            for (c, ch) in line.chars().enumerate() {
                if ch != '.' {
                    continue;
                }
                for dr in 0..k {
                    let start = (r * k + dr) * free.width() + c * k;
                    free.as_mut_slice()[start..start + k].fill(true);
                }
            }
        }
        Self::new(name, free)
    }

    /// The plan's name (file stem, bundled id or procedural seed).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Free-space grid (true = free).
    pub fn free(&self) -> &Grid<bool> {
        &self.free
    }

    /// Free area in square metres.
    pub fn free_area_m2(&self) -> f64 {
        self.free.count_true() as f64 * CELL_SIZE_M * CELL_SIZE_M
    }

    /// Width and height in metres.
    pub fn size_m(&self) -> (f64, f64) {
        (
            self.free.width() as f64 * CELL_SIZE_M,
            self.free.height() as f64 * CELL_SIZE_M,
        )
    }
}

/// Options shared by every loader.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LoadOptions {
    /// Blocked cells added on every side (default 10 = 0.5 m).
    pub margin_cells: usize,
    /// Largest allowed side in metres before the margin (default 100 m); larger plans are rejected.
    pub max_side_m: f64,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            margin_cells: DEFAULT_MARGIN_CELLS,
            max_side_m: DEFAULT_MAX_SIDE_M,
        }
    }
}

/// The bytes of a plan file, or an IO error naming it.
pub(crate) fn read(path: &Path) -> Result<Vec<u8>, FloorPlanError> {
    std::fs::read(path).map_err(|source| FloorPlanError::Io {
        path: path.to_path_buf(),
        source,
    })
}
