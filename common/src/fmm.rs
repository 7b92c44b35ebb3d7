//! Fast Marching Method (Sethian 1996) on the grid: geodesic distance fields with unit speed,
//! 4-connected first-order upwind updates, as scikit-fmm's `travel_time` computes them (the
//! official code plans with scikit-fmm).
//!
//! Speed comes from three choices: the solve runs on a padded copy of the (optionally cropped)
//! window, so neighbours need no edge tests; only accepted values are read by the update, kept in
//! their own array where every other cell is infinite; and the queue is an O(1) untidy bucket
//! queue instead of a binary heap.
//! [`FmmSolver`] keeps its buffers between solves.

use crate::grid::{Cell, Grid};

/// A distance field in cells over the window it was solved on; cells outside the window, blocked
/// or unreachable read as `None`. It stores only the window, so small solves on large maps
/// stay cheap.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceField {
    width: usize,
    height: usize,
    window: Window,
    padded_width: usize,
    known: Vec<f32>,
}

impl DistanceField {
    /// Distance at `cell` in cells; `None` outside the window or unreachable.
    #[inline]
    pub fn get(&self, cell: Cell) -> Option<f32> {
        if !self.window.contains(cell) {
            return None;
        }
        let i = ((cell.row - self.window.row0 + 1) as usize) * self.padded_width + (cell.col - self.window.col0 + 1) as usize;
        Some(self.known[i]).filter(|d| d.is_finite())
    }

    /// Every reachable cell with its distance.
    pub fn iter_finite(&self) -> impl Iterator<Item = (Cell, f32)> + '_ {
        let w = self.window;
        (w.row0..w.row1).flat_map(move |r| (w.col0..w.col1).filter_map(move |c| self.get(Cell::new(r, c)).map(|d| (Cell::new(r, c), d))))
    }

    /// The field as a full-size grid (infinite where unreachable or outside the window).
    pub fn into_grid(self) -> Grid<f32> {
        let mut grid = Grid::filled(self.width, self.height, f32::INFINITY);
        let ww = (self.window.col1 - self.window.col0) as usize;
        for r in 0..(self.window.row1 - self.window.row0) as usize {
            let grid_row = (self.window.row0 as usize + r) * self.width + self.window.col0 as usize;
            let pad_row = (r + 1) * self.padded_width + 1;
            grid.as_mut_slice()[grid_row..grid_row + ww].copy_from_slice(&self.known[pad_row..pad_row + ww]);
        }
        grid
    }
}

/// When a march may end early. Cells not settled by then read as unreachable.
#[derive(Clone, Copy)]
pub enum Stop<'a> {
    /// Settle every reachable cell.
    Never,
    /// Settle up to `extra` cells farther than `cell` (a local planner needs the field only
    /// between the goal and the agent).
    After {
        /// The cell whose distance sets the limit.
        cell: Cell,
        /// Margin past that distance, cells.
        extra: f32,
    },
    /// Settle until the first cell with `is_target(row-major index)` at least `min_distance`
    /// away (a nearest-target query).
    FirstTarget {
        /// Which cells are targets.
        is_target: &'a dyn Fn(usize) -> bool,
        /// Targets nearer than this do not end the march, cells.
        min_distance: f32,
    },
}

impl std::fmt::Debug for Stop<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stop::Never => write!(f, "Never"),
            Stop::After { cell, extra } => write!(f, "After({cell:?}, {extra})"),
            Stop::FirstTarget { min_distance, .. } => write!(f, "FirstTarget({min_distance})"),
        }
    }
}

/// An axis-aligned window of a grid, half-open: rows `row0..row1`, columns `col0..col1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// First row.
    pub row0: i32,
    /// One past the last row.
    pub row1: i32,
    /// First column.
    pub col0: i32,
    /// One past the last column.
    pub col1: i32,
}

impl Window {
    /// The whole of a `width × height` grid.
    pub fn full(width: usize, height: usize) -> Self {
        Self {
            row0: 0,
            row1: height as i32,
            col0: 0,
            col1: width as i32,
        }
    }

    /// The smallest window holding every cell, grown by `pad` and clipped to the grid.
    pub fn around(cells: impl IntoIterator<Item = Cell>, pad: i32, width: usize, height: usize) -> Option<Self> {
        let mut w: Option<Self> = None;
        for c in cells {
            let grown = Self {
                row0: c.row - pad,
                row1: c.row + pad + 1,
                col0: c.col - pad,
                col1: c.col + pad + 1,
            };
            w = Some(match w {
                None => grown,
                Some(a) => Self {
                    row0: a.row0.min(grown.row0),
                    row1: a.row1.max(grown.row1),
                    col0: a.col0.min(grown.col0),
                    col1: a.col1.max(grown.col1),
                },
            });
        }
        w.map(|a| a.clipped(width, height)).filter(|a| a.row1 > a.row0 && a.col1 > a.col0)
    }

    /// The window clipped to a `width × height` grid.
    pub fn clipped(self, width: usize, height: usize) -> Self {
        Self {
            row0: self.row0.max(0),
            row1: self.row1.min(height as i32),
            col0: self.col0.max(0),
            col1: self.col1.min(width as i32),
        }
    }

    /// True when the cell lies in the window.
    pub fn contains(&self, c: Cell) -> bool {
        c.row >= self.row0 && c.row < self.row1 && c.col >= self.col0 && c.col < self.col1
    }
}

/// Width of one bucket of the queue, in cells: pops are in order up to this much.
const BUCKET_WIDTH_CELLS: f32 = 1.0 / 64.0;
/// Buckets in the ring: a trial value is at most one cell above the last accepted one.
const BUCKETS: usize = 66;

/// An "untidy" bucket priority queue (Yatziv, Bartesaghi & Sapiro, "O(N) implementation of the
/// fast marching algorithm", 2006): a ring of buckets 1/64 cell wide. FMM only ever pushes keys
/// within one cell above the key last popped, so the ring covers every pending key, push and pop
/// are O(1), and keys in the same bucket come out in any order (an error under 1/64 cell).
#[derive(Debug, Clone)]
struct BucketQueue {
    buckets: Vec<Vec<u32>>,
    current: u64,
    len: usize,
}

impl Default for BucketQueue {
    fn default() -> Self {
        Self {
            buckets: vec![Vec::new(); BUCKETS],
            current: 0,
            len: 0,
        }
    }
}

impl BucketQueue {
    fn clear(&mut self) {
        for b in &mut self.buckets {
            b.clear();
        }
        self.current = 0;
        self.len = 0;
    }

    #[inline]
    fn push(&mut self, key: f32, value: u32) {
        let slot = ((key / BUCKET_WIDTH_CELLS) as u64).max(self.current);
        self.buckets[(slot % BUCKETS as u64) as usize].push(value);
        self.len += 1;
    }

    #[inline]
    fn pop(&mut self) -> Option<u32> {
        if self.len == 0 {
            return None;
        }
        loop {
            let b = (self.current % BUCKETS as u64) as usize;
            if let Some(v) = self.buckets[b].pop() {
                self.len -= 1;
                return Some(v);
            }
            self.current += 1;
        }
    }
}

/// Reusable FMM buffers; one per thread.
#[derive(Debug, Default, Clone)]
pub struct FmmSolver {
    trial: Vec<f32>,
    known: Vec<f32>,
    passable: Vec<bool>,
    queue: BucketQueue,
}

/// First-order upwind update from the smaller accepted neighbour along each axis.
#[inline]
fn upwind(a: f32, b: f32) -> f32 {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    if hi - lo >= 1.0 {
        lo + 1.0
    } else {
        let d = hi - lo;
        0.5 * (lo + hi + (2.0 - d * d).sqrt())
    }
}

impl FmmSolver {
    /// A solver with empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Distances from `sources` over the `passable` cells of the whole grid.
    pub fn solve(&mut self, passable: &Grid<bool>, sources: &[Cell]) -> DistanceField {
        self.solve_window(passable, sources, Window::full(passable.width(), passable.height()))
    }

    /// Distances from `sources` over the `passable` cells inside `window`; cells outside it are
    /// treated as blocked and read as unreachable. Sources outside the window or on blocked cells
    /// are ignored.
    pub fn solve_window(&mut self, passable: &Grid<bool>, sources: &[Cell], window: Window) -> DistanceField {
        let cells = passable.as_slice();
        self.solve_window_with(passable.width(), passable.height(), |i| cells[i], sources, window, Stop::Never)
    }

    /// [`FmmSolver::solve_window`] on a `width × height` grid whose passability is given per
    /// row-major index (so callers need not build a grid first), ending early as `stop` says.
    pub fn solve_window_with(
        &mut self,
        width: usize,
        height: usize,
        is_passable: impl Fn(usize) -> bool,
        sources: &[Cell],
        window: Window,
        stop: Stop<'_>,
    ) -> DistanceField {
        let window = window.clipped(width, height);
        let (ww, wh) = (
            (window.col1 - window.col0).max(0) as usize,
            (window.row1 - window.row0).max(0) as usize,
        );
        let (pw, ph) = (ww + 2, wh + 2);
        let n = pw * ph;
        self.trial.clear();
        self.trial.resize(n, f32::INFINITY);
        self.known.clear();
        self.known.resize(n, f32::INFINITY);
        self.passable.clear();
        self.passable.resize(n, false);
        for r in 0..wh {
            let grid_row = (window.row0 as usize + r) * width + window.col0 as usize;
            let pad_row = (r + 1) * pw + 1;
            for c in 0..ww {
                self.passable[pad_row + c] = is_passable(grid_row + c);
            }
        }
        self.queue.clear();
        let pad_index = |c: Cell| ((c.row - window.row0 + 1) as usize) * pw + (c.col - window.col0 + 1) as usize;
        for &s in sources {
            if window.contains(s) {
                let i = pad_index(s);
                if self.passable[i] && self.trial[i] > 0.0 {
                    self.trial[i] = 0.0;
                    self.queue.push(0.0, i as u32);
                }
            }
        }
        let stop_index = match stop {
            Stop::After { cell, extra } if window.contains(cell) => Some((pad_index(cell), extra)),
            _ => None,
        };
        let (target, min_target) = match stop {
            Stop::FirstTarget { is_target, min_distance } => (Some(is_target), min_distance),
            _ => (None, 0.0),
        };
        let grid_index = |i: usize| (i / pw - 1 + window.row0 as usize) * width + (i % pw - 1 + window.col0 as usize);
        let mut limit = f32::INFINITY;
        while let Some(i) = self.queue.pop() {
            let i = i as usize;
            if self.known[i].is_finite() {
                continue;
            }
            let d = self.trial[i];
            if d > limit {
                break;
            }
            self.known[i] = d;
            if let Some((si, extra)) = stop_index
                && si == i
            {
                limit = d + extra;
            }
            if let Some(is_target) = target
                && d >= min_target
                && is_target(grid_index(i))
            {
                break;
            }
            for j in [i - 1, i + 1, i - pw, i + pw] {
                if !self.passable[j] || self.known[j].is_finite() {
                    continue;
                }
                let a = self.known[j - 1].min(self.known[j + 1]);
                let b = self.known[j - pw].min(self.known[j + pw]);
                let t = upwind(a, b);
                if t < self.trial[j] {
                    self.trial[j] = t;
                    self.queue.push(t, j as u32);
                }
            }
        }
        DistanceField {
            width,
            height,
            window,
            padded_width: pw,
            known: std::mem::take(&mut self.known),
        }
    }
}

/// Distances from `sources` over `passable` with a fresh solver.
pub fn distance_field(passable: &Grid<bool>, sources: &[Cell]) -> DistanceField {
    FmmSolver::new().solve(passable, sources)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bucket_queue_pops_in_bucket_order() {
        let mut q = BucketQueue::default();
        for (i, k) in [0.5f32, 0.0, 0.9, 0.25].iter().enumerate() {
            q.push(*k, i as u32);
        }
        let order: Vec<u32> = std::iter::from_fn(|| q.pop()).collect();
        assert_eq!(order, vec![1, 3, 0, 2]);
        // Keys pushed after pops, up to a cell above the last, keep their order.
        q.push(1.2, 7);
        q.push(1.0, 8);
        assert_eq!(q.pop(), Some(8));
        assert_eq!(q.pop(), Some(7));
        assert_eq!(q.pop(), None);
    }

    #[test]
    fn straight_line_is_exact() {
        let passable = Grid::filled(50, 5, true);
        let f = distance_field(&passable, &[Cell::new(2, 0)]);
        for c in 0..50 {
            assert!((f.get(Cell::new(2, c)).expect("reachable") - c as f32).abs() < 1e-4);
        }
    }

    #[test]
    fn stop_settles_only_what_is_needed() {
        let passable = Grid::filled(100, 1, true);
        let full = Window::full(100, 1);
        let open = |i: usize| passable.as_slice()[i];
        let mut solver = FmmSolver::new();
        let f = solver.solve_window_with(100, 1, open, &[Cell::new(0, 0)], full, Stop::After { cell: Cell::new(0, 10), extra: 5.0 });
        assert!((f.get(Cell::new(0, 15)).expect("settled") - 15.0).abs() < 1e-4);
        assert!(f.get(Cell::new(0, 40)).is_none());
        let targets = |i: usize| i == 3 || i == 30 || i == 60;
        let f = solver.solve_window_with(100, 1, open, &[Cell::new(0, 0)], full, Stop::FirstTarget { is_target: &targets, min_distance: 10.0 });
        assert!(f.get(Cell::new(0, 30)).is_some());
        assert!(f.get(Cell::new(0, 31)).is_none(), "stops at the first target beyond 10");
    }

    #[test]
    fn window_blocks_outside() {
        let passable = Grid::filled(20, 20, true);
        let w = Window { row0: 5, row1: 10, col0: 5, col1: 10 };
        let f = FmmSolver::new().solve_window(&passable, &[Cell::new(7, 7)], w);
        assert!(f.get(Cell::new(7, 9)).is_some());
        assert!(f.get(Cell::new(7, 10)).is_none());
        assert!(f.get(Cell::new(0, 0)).is_none());
    }
}
