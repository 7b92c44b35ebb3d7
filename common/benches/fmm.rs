//! `fmm`: one Fast Marching solve on a 480 × 480 map (a bundled HouseExpo plan centred on the
//! canvas), from the free cell nearest the centre. Compare with scikit-fmm on the same map with
//! `common/benches/fmm_compare.py`. Run: `cargo bench -p mantm-common --bench fmm`.

#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use mantm_common::fmm::FmmSolver;
use mantm_common::floorplan::{LoadOptions, bundled};
use mantm_common::grid::{Cell, Grid};

fn map_480() -> (Grid<bool>, Cell) {
    let plan = bundled::by_name("cd2b548a", &LoadOptions::default()).expect("bundled plan");
    let src = plan.free();
    let mut canvas = Grid::filled(480, 480, false);
    let (dr, dc) = ((480 - src.height() as i32) / 2, (480 - src.width() as i32) / 2);
    for (cell, &f) in src.iter_cells() {
        if let Some(v) = canvas.get_mut(Cell::new(cell.row + dr, cell.col + dc)) {
            *v = f;
        }
    }
    let source = canvas
        .iter_cells()
        .filter(|(_, f)| **f)
        .map(|(c, _)| c)
        .min_by(|a, b| a.distance_cells(Cell::new(240, 240)).total_cmp(&b.distance_cells(Cell::new(240, 240))))
        .expect("a free cell");
    (canvas, source)
}

fn fmm(c: &mut Criterion) {
    let (map, source) = map_480();
    let mut solver = FmmSolver::new();
    c.bench_function("fmm_480x480", |b| b.iter(|| solver.solve(&map, &[source])));
}

criterion_group!(benches, fmm);
criterion_main!(benches);
