//! FMM against exact answers: straight lines, Euclidean distance in open space (first-order error
//! bounds), 4-connected BFS bounds on random mazes, and unreachable cells.

use mantm_common::fmm::{FmmSolver, distance_field};
use mantm_common::grid::{Cell, Grid, NEIGHBOURS_4};
use rand::{Rng, SeedableRng};
use std::collections::VecDeque;

fn bfs4(passable: &Grid<bool>, source: Cell) -> Grid<Option<u32>> {
    let mut d = Grid::filled(passable.width(), passable.height(), None);
    let mut q = VecDeque::from([source]);
    *d.get_mut(source).expect("on grid") = Some(0);
    while let Some(c) = q.pop_front() {
        let dc = d.get(c).copied().flatten().expect("set");
        for (dr, dcol) in NEIGHBOURS_4 {
            let n = c.offset(dr, dcol);
            if passable.is_set(n) && d.get(n).copied().flatten().is_none() {
                *d.get_mut(n).expect("on grid") = Some(dc + 1);
                q.push_back(n);
            }
        }
    }
    d
}

#[test]
fn open_space_is_close_to_euclidean() {
    let passable = Grid::filled(201, 201, true);
    let source = Cell::new(100, 100);
    let f = distance_field(&passable, &[source]);
    let mut worst = 0.0f64;
    for (cell, _) in passable.iter_cells() {
        let e = cell.distance_cells(source);
        let d = f64::from(f.get(cell).expect("reachable"));
        if cell.row == 100 || cell.col == 100 {
            assert!((d - e).abs() < 1e-3, "axis {cell:?}: {d} vs {e}");
        }
        assert!(d >= e - 1e-3, "{cell:?}: {d} < {e}");
        if e > 20.0 {
            worst = worst.max((d - e) / e);
        }
    }
    // First-order 4-connected FMM overestimates diagonals by a few percent from a point source.
    assert!(worst < 0.09, "worst relative error {worst}");
}

#[test]
fn mazes_respect_bfs_bounds() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut solver = FmmSolver::new();
    for _ in 0..20 {
        let passable = Grid::from_vec(60, 40, (0..2400).map(|_| rng.random_bool(0.72)).collect()).expect("shape");
        let source = (0..2400).map(|i| passable.cell_at(i)).find(|&c| passable.is_set(c)).expect("a free cell");
        let f = solver.solve(&passable, &[source]);
        let bfs = bfs4(&passable, source);
        for (cell, &b) in bfs.iter_cells() {
            match (b, f.get(cell)) {
                (Some(b), Some(d)) => {
                    let b = b as f32;
                    assert!(d <= b + 1e-3 && d >= b / std::f32::consts::SQRT_2 - 1e-3, "{cell:?}: fmm {d} bfs {b}");
                }
                (None, None) => {}
                other => panic!("{cell:?}: reachability differs: {other:?}"),
            }
        }
    }
}

#[test]
fn enclosed_cells_are_unreachable_and_multiple_sources_take_the_minimum() {
    // A box of blocked cells around (10, 10).
    let mut passable = Grid::filled(30, 30, true);
    for r in 8..=12 {
        for c in 8..=12 {
            if r == 8 || r == 12 || c == 8 || c == 12 {
                *passable.get_mut(Cell::new(r, c)).expect("on grid") = false;
            }
        }
    }
    let f = distance_field(&passable, &[Cell::new(0, 0), Cell::new(29, 29)]);
    assert!(f.get(Cell::new(10, 10)).is_none());
    assert!(f.get(Cell::new(8, 8)).is_none(), "blocked cells are unreachable");
    assert!((f.get(Cell::new(0, 5)).expect("reachable") - 5.0).abs() < 1e-4);
    assert!((f.get(Cell::new(29, 24)).expect("reachable") - 5.0).abs() < 1e-4);
}
