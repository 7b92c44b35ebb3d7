//! Resampling of free-space rasters of any resolution onto the 5 cm grid.
//!
//! A 5 cm cell is free only if every source pixel it overlaps is free: thin walls stay closed,
//! at the price of a thin ring of free space next to each wall (HouseExpo keeps ≥ 97 % of its area).

use super::{FloorPlan, FloorPlanError, LoadOptions};
use crate::grid::{CELL_SIZE_M, Grid};
use std::path::Path;

/// Slack when deciding which source pixels a cell overlaps, in source pixels: an overlap thinner
/// than this is rounding, not coverage.
const OVERLAP_SLACK_PX: f64 = 1e-6;

/// Checks a raster's size against the limit before any work is done on it.
pub fn check_size(
    width_px: usize,
    height_px: usize,
    resolution_m: f64,
    path: &Path,
    options: &LoadOptions,
) -> Result<(), FloorPlanError> {
    check_extent(width_px as f64 * resolution_m, height_px as f64 * resolution_m, path, options)
}

/// Checks a plan's extent in metres against the size limit.
pub fn check_extent(width_m: f64, height_m: f64, path: &Path, options: &LoadOptions) -> Result<(), FloorPlanError> {
    if width_m > options.max_side_m || height_m > options.max_side_m {
        return Err(FloorPlanError::TooLarge {
            path: path.to_path_buf(),
            width_m,
            height_m,
            limit_m: options.max_side_m,
        });
    }
    Ok(())
}

/// Turns a free-space raster (row 0 at the smallest y) of `resolution_m` metres per pixel into a
/// plan on the 5 cm grid, with `options.margin_cells` blocked cells on every side.
pub fn to_grid(
    name: &str,
    source: &Grid<bool>,
    resolution_m: f64,
    path: &Path,
    options: &LoadOptions,
) -> Result<FloorPlan, FloorPlanError> {
    check_size(source.width(), source.height(), resolution_m, path, options)?;
    let cols = cell_spans(source.width(), resolution_m);
    let rows = cell_spans(source.height(), resolution_m);
    let margin = options.margin_cells;
    // Pass 1: AND over the source columns of each target column, per source row.
    let mut row_reduced = Grid::filled(cols.len(), source.height(), false);
    for r in 0..source.height() {
        let src_row = &source.as_slice()[r * source.width()..(r + 1) * source.width()];
        let out_row = &mut row_reduced.as_mut_slice()[r * cols.len()..(r + 1) * cols.len()];
        for (c, &(lo, hi)) in cols.iter().enumerate() {
            out_row[c] = hi > lo && hi <= src_row.len() && src_row[lo..hi].iter().all(|&f| f);
        }
    }
    // Pass 2: AND over the source rows of each target row.
    let width = cols.len() + 2 * margin;
    let height = rows.len() + 2 * margin;
    let mut free = Grid::filled(width, height, false);
    for (tr, &(lo, hi)) in rows.iter().enumerate() {
        if hi <= lo || hi > source.height() {
            continue;
        }
        for c in 0..cols.len() {
            let all_free = (lo..hi).all(|r| row_reduced.as_slice()[r * cols.len() + c]);
            free.as_mut_slice()[(tr + margin) * width + c + margin] = all_free;
        }
    }
    FloorPlan::new(name, free).ok_or_else(|| FloorPlanError::NoFreeSpace {
        path: path.to_path_buf(),
    })
}

/// For each 5 cm cell along one axis, the half-open range of source pixels it overlaps; cells
/// that reach past the source end get an out-of-range `hi` and so count as blocked.
fn cell_spans(len_px: usize, resolution_m: f64) -> Vec<(usize, usize)> {
    let extent_m = len_px as f64 * resolution_m;
    let n_cells = (extent_m / CELL_SIZE_M - OVERLAP_SLACK_PX).ceil().max(0.0) as usize;
    (0..n_cells)
        .map(|c| {
            let x0 = c as f64 * CELL_SIZE_M / resolution_m;
            let x1 = (c + 1) as f64 * CELL_SIZE_M / resolution_m;
            let lo = (x0 + OVERLAP_SLACK_PX).floor() as usize;
            let hi = (x1 - OVERLAP_SLACK_PX).ceil() as usize;
            (lo, hi.max(lo + 1))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> LoadOptions {
        LoadOptions {
            margin_cells: 0,
            ..LoadOptions::default()
        }
    }

    #[test]
    fn one_cm_blocks_need_all_pixels_free() {
        // 10×5 px at 1 cm → 2×1 cells; one blocked pixel in the second block.
        let mut src = Grid::filled(10, 5, true);
        *src.get_mut(crate::grid::Cell::new(2, 7)).expect("on grid") = false;
        let plan = to_grid("t", &src, 0.01, Path::new("t"), &opts()).expect("plan");
        assert_eq!(plan.free().as_slice(), &[true, false]);
    }

    #[test]
    fn coarse_maps_are_upsampled() {
        // 2×1 px at 10 cm → 4×2 cells.
        let src = Grid::from_vec(2, 1, vec![true, false]).expect("shape");
        let plan = to_grid("t", &src, 0.10, Path::new("t"), &opts()).expect("plan");
        assert_eq!(plan.free().width(), 4);
        assert_eq!(plan.free().height(), 2);
        assert_eq!(plan.free().count_true(), 4);
    }

    #[test]
    fn partial_trailing_cells_are_blocked() {
        // 7 px at 1 cm: the second cell would need pixels 5..10, only 5..7 exist.
        let src = Grid::filled(7, 5, true);
        let plan = to_grid("t", &src, 0.01, Path::new("t"), &opts()).expect("plan");
        assert_eq!(plan.free().as_slice(), &[true, false]);
    }

    #[test]
    fn too_large_is_rejected() {
        let src = Grid::filled(30, 30, true);
        let options = LoadOptions {
            max_side_m: 1.0,
            ..opts()
        };
        let err = to_grid("t", &src, 0.05, Path::new("big.png"), &options).expect_err("too large");
        assert!(err.to_string().contains("big.png"), "{err}");
    }
}
