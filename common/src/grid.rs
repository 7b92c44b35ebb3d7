//! Dense 2D grids on the 5 cm simulation lattice, and the conversions between cells and metres.
//!
//! Frame convention used everywhere: `x_m = (col + 0.5) · CELL_SIZE_M`, `y_m = (row + 0.5) ·
//! CELL_SIZE_M`; headings are measured from +x towards +y. Images keep row 0 as their first line.

use serde::{Deserialize, Serialize};

/// Side of one grid cell, in metres (the paper's and the official code's 5 cm map resolution).
pub const CELL_SIZE_M: f64 = 0.05;

/// A cell index on a grid: row then column, signed so that neighbours of border cells can be
/// formed and rejected by [`Grid::contains`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    /// Row index (grows with +y).
    pub row: i32,
    /// Column index (grows with +x).
    pub col: i32,
}

impl Cell {
    /// Builds a cell from its row and column.
    pub const fn new(row: i32, col: i32) -> Self {
        Self { row, col }
    }

    /// The cell that contains the point `(x_m, y_m)`.
    pub fn from_metres(x_m: f64, y_m: f64) -> Self {
        Self {
            row: (y_m / CELL_SIZE_M).floor() as i32,
            col: (x_m / CELL_SIZE_M).floor() as i32,
        }
    }

    /// Centre of the cell in metres, `(x_m, y_m)`.
    pub fn centre_m(self) -> (f64, f64) {
        (
            (f64::from(self.col) + 0.5) * CELL_SIZE_M,
            (f64::from(self.row) + 0.5) * CELL_SIZE_M,
        )
    }

    /// Centre of the cell in cell units, `(x, y)` = (continuous column, continuous row), as rays
    /// take it.
    pub fn centre_cells(self) -> (f64, f64) {
        (f64::from(self.col) + 0.5, f64::from(self.row) + 0.5)
    }

    /// Euclidean distance between cell centres, in cells.
    pub fn distance_cells(self, other: Cell) -> f64 {
        f64::from(self.row - other.row).hypot(f64::from(self.col - other.col))
    }

    /// The cell shifted by `(d_row, d_col)`.
    pub const fn offset(self, d_row: i32, d_col: i32) -> Self {
        Self {
            row: self.row + d_row,
            col: self.col + d_col,
        }
    }
}

/// Offsets of the 4-connected neighbourhood.
pub const NEIGHBOURS_4: [(i32, i32); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];

/// Offsets of the 8-connected neighbourhood.
pub const NEIGHBOURS_8: [(i32, i32); 8] = [
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, -1),
    (0, 1),
    (1, -1),
    (1, 0),
    (1, 1),
];

/// A row-major dense grid of `T` with fixed width and height.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Grid<T> {
    width: usize,
    height: usize,
    cells: Vec<T>,
}

impl<T: Clone> Grid<T> {
    /// A `width × height` grid with every cell set to `value`.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Self {
            width,
            height,
            cells: vec![value; width * height],
        }
    }

    /// Sets every cell to `value`.
    pub fn fill(&mut self, value: T) {
        self.cells.fill(value);
    }
}

impl<T> Grid<T> {
    /// Builds a grid from row-major cells; `None` when `cells.len() != width · height`.
    pub fn from_vec(width: usize, height: usize, cells: Vec<T>) -> Option<Self> {
        (cells.len() == width * height).then_some(Self {
            width,
            height,
            cells,
        })
    }

    /// Number of columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// True when the grid has no cells.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// True when `cell` lies on the grid.
    #[inline]
    pub fn contains(&self, cell: Cell) -> bool {
        cell.row >= 0
            && cell.col >= 0
            && (cell.row as usize) < self.height
            && (cell.col as usize) < self.width
    }

    /// Row-major index of an on-grid cell.
    #[inline]
    pub fn index(&self, cell: Cell) -> Option<usize> {
        self.contains(cell)
            .then(|| cell.row as usize * self.width + cell.col as usize)
    }

    /// The cell at a row-major index.
    #[inline]
    pub fn cell_at(&self, index: usize) -> Cell {
        Cell::new((index / self.width) as i32, (index % self.width) as i32)
    }

    /// The value at `cell`, or `None` off the grid.
    #[inline]
    pub fn get(&self, cell: Cell) -> Option<&T> {
        self.index(cell).map(|i| &self.cells[i])
    }

    /// Mutable value at `cell`, or `None` off the grid.
    #[inline]
    pub fn get_mut(&mut self, cell: Cell) -> Option<&mut T> {
        self.index(cell).map(|i| &mut self.cells[i])
    }

    /// All cells, row-major.
    pub fn as_slice(&self) -> &[T] {
        &self.cells
    }

    /// All cells, row-major, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.cells
    }

    /// A grid of the same shape with `f` applied to each cell.
    pub fn map<U>(&self, f: impl FnMut(&T) -> U) -> Grid<U> {
        Grid {
            width: self.width,
            height: self.height,
            cells: self.cells.iter().map(f).collect(),
        }
    }

    /// Iterates over `(cell, value)` pairs, row-major.
    pub fn iter_cells(&self) -> impl Iterator<Item = (Cell, &T)> {
        let width = self.width;
        self.cells
            .iter()
            .enumerate()
            .map(move |(i, v)| (Cell::new((i / width) as i32, (i % width) as i32), v))
    }
}

impl Grid<bool> {
    /// Number of `true` cells.
    pub fn count_true(&self) -> usize {
        self.cells.iter().filter(|&&b| b).count()
    }

    /// True at `cell`; false off the grid.
    #[inline]
    pub fn is_set(&self, cell: Cell) -> bool {
        self.get(cell).copied().unwrap_or(false)
    }

    /// The set grown by a disc of `radius_cells` (cells whose centre lies within the radius of a
    /// set cell's centre).
    pub fn dilate_disc(&self, radius_cells: f64) -> Grid<bool> {
        let offsets = disc_offsets(radius_cells);
        let mut out = Grid::filled(self.width, self.height, false);
        for (cell, &set) in self.iter_cells() {
            if !set {
                continue;
            }
            for &(dr, dc) in &offsets {
                if let Some(v) = out.get_mut(cell.offset(dr, dc)) {
                    *v = true;
                }
            }
        }
        out
    }

    /// Cells connected to `seed` through set cells (4-connected), as a new set.
    pub fn flood_fill(&self, seed: Cell) -> Grid<bool> {
        let mut out = Grid::filled(self.width, self.height, false);
        if !self.is_set(seed) {
            return out;
        }
        let mut stack = vec![seed];
        if let Some(v) = out.get_mut(seed) {
            *v = true;
        }
        while let Some(cell) = stack.pop() {
            for (dr, dc) in NEIGHBOURS_4 {
                let next = cell.offset(dr, dc);
                if self.is_set(next) && !out.is_set(next) {
                    if let Some(v) = out.get_mut(next) {
                        *v = true;
                    }
                    stack.push(next);
                }
            }
        }
        out
    }

    /// Labels the 4-connected components of the set; returns the labels (0 = not set, 1.. =
    /// component id) and each component's size, indexed by `id - 1`.
    pub fn components(&self) -> (Grid<u32>, Vec<usize>) {
        let mut labels = Grid::filled(self.width, self.height, 0u32);
        let mut sizes = Vec::new();
        let mut stack = Vec::new();
        for start in 0..self.cells.len() {
            if !self.cells[start] || labels.cells[start] != 0 {
                continue;
            }
            let id = sizes.len() as u32 + 1;
            let mut size = 0;
            labels.cells[start] = id;
            stack.push(self.cell_at(start));
            while let Some(cell) = stack.pop() {
                size += 1;
                for (dr, dc) in NEIGHBOURS_4 {
                    let next = cell.offset(dr, dc);
                    if let Some(i) = self.index(next)
                        && self.cells[i]
                        && labels.cells[i] == 0
                    {
                        labels.cells[i] = id;
                        stack.push(next);
                    }
                }
            }
            sizes.push(size);
        }
        (labels, sizes)
    }
}

/// Offsets `(d_row, d_col)` of every cell whose centre lies within `radius_cells` of the origin
/// cell's centre (the origin included).
pub fn disc_offsets(radius_cells: f64) -> Vec<(i32, i32)> {
    let r = radius_cells.max(0.0);
    let reach = r.floor() as i32;
    let mut out = Vec::new();
    for dr in -reach..=reach {
        for dc in -reach..=reach {
            if f64::from(dr * dr + dc * dc) <= r * r + 1e-9 {
                out.push((dr, dc));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_metre_round_trip() {
        let cell = Cell::new(7, 12);
        let (x, y) = cell.centre_m();
        assert_eq!(Cell::from_metres(x, y), cell);
        assert_eq!(Cell::from_metres(-0.01, 0.0), Cell::new(0, -1));
    }

    #[test]
    fn disc_offsets_match_hand_counts() {
        assert_eq!(disc_offsets(0.0).len(), 1);
        assert_eq!(disc_offsets(1.0).len(), 5);
        assert_eq!(disc_offsets(1.5).len(), 9);
        assert_eq!(disc_offsets(2.0).len(), 13);
    }

    #[test]
    fn components_and_flood_fill_agree() {
        // Two blobs separated by a column of false.
        let g = Grid::from_vec(5, 2, vec![true, true, false, true, true, true, false, false, true, false])
            .expect("shape");
        let (labels, sizes) = g.components();
        assert_eq!(sizes, vec![3, 3]);
        assert_eq!(labels.get(Cell::new(0, 0)), Some(&1));
        assert_eq!(labels.get(Cell::new(1, 3)), Some(&2));
        assert_eq!(g.flood_fill(Cell::new(0, 4)).count_true(), 3);
        assert_eq!(g.flood_fill(Cell::new(0, 2)).count_true(), 0);
    }

    #[test]
    fn from_vec_rejects_wrong_length() {
        assert!(Grid::from_vec(3, 3, vec![0u8; 8]).is_none());
    }
}
