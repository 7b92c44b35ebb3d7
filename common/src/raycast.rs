//! Exact grid traversal of a ray (Amanatides & Woo, "A Fast Voxel Traversal Algorithm", 1987):
//! every cell the ray passes through is visited once, in order, so depth rays leave no gaps.

use crate::grid::Cell;

/// Visits the cells a ray crosses, starting with the cell that holds `origin`.
///
/// `origin` is in cell units (`x` = continuous column, `y` = continuous row), `dir` a unit
/// vector. `visit(cell, t_enter)` gets the distance in cells at which the ray enters the cell
/// (0 for the first) and returns false to stop; traversal also stops past `max_t` cells.
#[inline]
pub fn traverse(origin: (f64, f64), dir: (f64, f64), max_t: f64, mut visit: impl FnMut(Cell, f64) -> bool) {
    let (x0, y0) = origin;
    let (dx, dy) = dir;
    let mut col = x0.floor() as i32;
    let mut row = y0.floor() as i32;
    let step_c: i32 = if dx > 0.0 { 1 } else { -1 };
    let step_r: i32 = if dy > 0.0 { 1 } else { -1 };
    let t_delta_x = if dx != 0.0 { (1.0 / dx).abs() } else { f64::INFINITY };
    let t_delta_y = if dy != 0.0 { (1.0 / dy).abs() } else { f64::INFINITY };
    let mut t_max_x = first_crossing(x0, f64::from(col), dx, t_delta_x);
    let mut t_max_y = first_crossing(y0, f64::from(row), dy, t_delta_y);
    let mut t = 0.0;
    loop {
        if t > max_t || !visit(Cell::new(row, col), t) {
            return;
        }
        if t_max_x < t_max_y {
            t = t_max_x;
            t_max_x += t_delta_x;
            col += step_c;
        } else {
            t = t_max_y;
            t_max_y += t_delta_y;
            row += step_r;
        }
    }
}

/// Like [`traverse`] on a `width × height` grid, but passes the row-major index of each cell and
/// stops when the ray leaves the grid (or starts off it). The hot loop of sensing and mapping;
/// the x-or-y choice is made without branches, as it is data dependent.
#[inline]
pub fn traverse_indexed(
    width: usize,
    height: usize,
    origin: (f64, f64),
    dir: (f64, f64),
    max_t: f64,
    mut visit: impl FnMut(usize, f64) -> bool,
) {
    let (x0, y0) = origin;
    let (dx, dy) = dir;
    let (w, h) = (width as i64, height as i64);
    let mut col = x0.floor() as i64;
    let mut row = y0.floor() as i64;
    if col < 0 || row < 0 || col >= w || row >= h {
        return;
    }
    let step_c: i64 = if dx > 0.0 { 1 } else { -1 };
    let step_r: i64 = if dy > 0.0 { 1 } else { -1 };
    let t_delta_x = if dx != 0.0 { (1.0 / dx).abs() } else { f64::INFINITY };
    let t_delta_y = if dy != 0.0 { (1.0 / dy).abs() } else { f64::INFINITY };
    let mut t_max_x = first_crossing(x0, col as f64, dx, t_delta_x);
    let mut t_max_y = first_crossing(y0, row as f64, dy, t_delta_y);
    let mut t = 0.0;
    let mut index = row * w + col;
    let step_index_r = step_r * w;
    loop {
        if t > max_t || !visit(index as usize, t) {
            return;
        }
        let along_x = t_max_x < t_max_y;
        t = if along_x { t_max_x } else { t_max_y };
        t_max_x += if along_x { t_delta_x } else { 0.0 };
        t_max_y += if along_x { 0.0 } else { t_delta_y };
        col += if along_x { step_c } else { 0 };
        row += if along_x { 0 } else { step_r };
        index += if along_x { step_c } else { step_index_r };
        if (col as u64) >= w as u64 || (row as u64) >= h as u64 {
            return;
        }
    }
}

/// Distance along the ray from coordinate `x0` (in cell `cell`) to the first cell boundary on
/// that axis; infinite when the ray does not move along it.
#[inline]
fn first_crossing(x0: f64, cell: f64, d: f64, t_delta: f64) -> f64 {
    if d > 0.0 {
        (cell + 1.0 - x0) * t_delta
    } else if d < 0.0 {
        (x0 - cell) * t_delta
    } else {
        f64::INFINITY
    }
}

/// True when a cell that `is_wall` marks lies on the straight segment from `from` to `to` (cell
/// units, as for [`traverse`]), the cell holding `to` left out: line of sight on any grid.
pub fn wall_between(from: (f64, f64), to: (f64, f64), is_wall: impl Fn(Cell) -> bool) -> bool {
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let len = dx.hypot(dy);
    let end = Cell::new(to.1.floor() as i32, to.0.floor() as i32);
    let mut blocked = false;
    if len > 0.0 {
        traverse(from, (dx / len, dy / len), len, |c, _| {
            blocked = c != end && is_wall(c);
            !blocked && c != end
        });
    }
    blocked
}

/// Unit direction of `base` rotated by a precomputed `(cos, sin)` offset.
#[inline]
pub fn rotate(base: (f64, f64), offset: (f64, f64)) -> (f64, f64) {
    (base.0 * offset.0 - base.1 * offset.1, base.0 * offset.1 + base.1 * offset.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells_of(origin: (f64, f64), dir: (f64, f64), max_t: f64) -> Vec<Cell> {
        let mut out = Vec::new();
        traverse(origin, dir, max_t, |c, _| {
            out.push(c);
            true
        });
        out
    }

    #[test]
    fn axis_ray_visits_each_cell_once() {
        let cells = cells_of((0.5, 0.5), (1.0, 0.0), 3.2);
        assert_eq!(cells, (0..4).map(|c| Cell::new(0, c)).collect::<Vec<_>>());
    }

    #[test]
    fn diagonal_ray_is_four_connected() {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let cells = cells_of((0.3, 0.6), (s, s), 5.0);
        for pair in cells.windows(2) {
            let d = (pair[0].row - pair[1].row).abs() + (pair[0].col - pair[1].col).abs();
            assert_eq!(d, 1, "{pair:?}");
        }
        assert_eq!(cells[0], Cell::new(0, 0));
    }

    #[test]
    fn indexed_matches_cell_traversal() {
        let dir = (0.6f64, -0.8f64);
        let mut by_cell = Vec::new();
        traverse((7.3, 8.9), dir, 6.0, |c, _| {
            by_cell.push((c.row * 20 + c.col) as usize);
            true
        });
        let mut by_index = Vec::new();
        traverse_indexed(20, 20, (7.3, 8.9), dir, 6.0, |i, _| {
            by_index.push(i);
            true
        });
        assert_eq!(by_cell, by_index);
        for i in 0..360 {
            let a = f64::from(i) * 0.0174 + 0.003;
            let dir = (a.cos(), a.sin());
            let origin = (50.0 + f64::from(i % 7) * 0.131, 50.0 + f64::from(i % 5) * 0.173);
            let mut expected = Vec::new();
            traverse(origin, dir, 40.0, |c, t| {
                expected.push(((c.row * 100 + c.col) as usize, (t * 1e6).round()));
                true
            });
            let mut got = Vec::new();
            traverse_indexed(100, 100, origin, dir, 40.0, |i, t| {
                got.push((i, (t * 1e6).round()));
                true
            });
            assert_eq!(expected, got, "ray {i}");
        }
        // Leaving the grid stops the indexed walk.
        let mut n = 0;
        traverse_indexed(4, 4, (1.5, 1.5), (1.0, 0.0), 100.0, |_, _| {
            n += 1;
            true
        });
        assert_eq!(n, 3);
    }

    #[test]
    fn negative_direction() {
        let cells = cells_of((2.5, 0.5), (-1.0, 0.0), 2.0);
        assert_eq!(cells, vec![Cell::new(0, 2), Cell::new(0, 1), Cell::new(0, 0)]);
    }
}
