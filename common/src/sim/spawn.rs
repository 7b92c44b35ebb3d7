//! Seeded spawning: N agents on navigable cells, every pair within a geodesic distance limit
//! (the paper's 2 m; the official code used 2 m Euclidean, reference §1.4, and the paper's rule is
//! followed here).

use crate::geometry::Pose2;
use crate::grid::{CELL_SIZE_M, Cell, Grid, NEIGHBOURS_8};
use rand::Rng;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet};
use std::f64::consts::PI;

/// Tries for each later agent before the first agent is redrawn.
const TRIES_PER_AGENT: usize = 200;
/// Redraws of the first agent before spawning gives up.
const RESTARTS: usize = 50;

#[derive(Debug, PartialEq)]
struct Entry {
    dist: f64,
    index: usize,
}
impl Eq for Entry {}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other.dist.total_cmp(&self.dist).then(other.index.cmp(&self.index))
    }
}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// 8-connected Dijkstra distances (cells; diagonal √2, no corner cutting) from `source` over
/// `navigable`, up to `max_cells`; returns `(cell index, distance)` for the cells reached, in
/// the order they were settled. Works in the square around `source` that `max_cells` can reach.
pub fn geodesic_within(navigable: &Grid<bool>, source: Cell, max_cells: f64) -> Vec<(usize, f64)> {
    let mut out = Vec::new();
    if !navigable.is_set(source) {
        return out;
    }
    let reach = max_cells.ceil() as i32 + 1;
    let side = (2 * reach + 1) as usize;
    let local = |c: Cell| ((c.row - source.row + reach) as usize) * side + (c.col - source.col + reach) as usize;
    let mut dist = vec![f64::INFINITY; side * side];
    let mut heap = BinaryHeap::new();
    dist[local(source)] = 0.0;
    heap.push(Entry { dist: 0.0, index: local(source) });
    while let Some(Entry { dist: d, index }) = heap.pop() {
        if d > dist[index] {
            continue;
        }
        let cell = Cell::new(source.row - reach + (index / side) as i32, source.col - reach + (index % side) as i32);
        if let Some(global) = navigable.index(cell) {
            out.push((global, d));
        }
        for (dr, dc) in NEIGHBOURS_8 {
            let next = cell.offset(dr, dc);
            if !navigable.is_set(next) {
                continue;
            }
            let diagonal = dr != 0 && dc != 0;
            if diagonal && !(navigable.is_set(cell.offset(dr, 0)) && navigable.is_set(cell.offset(0, dc))) {
                continue;
            }
            let nd = d + if diagonal { std::f64::consts::SQRT_2 } else { 1.0 };
            if nd > max_cells {
                continue;
            }
            let ni = local(next);
            if nd < dist[ni] {
                dist[ni] = nd;
                heap.push(Entry { dist: nd, index: ni });
            }
        }
    }
    out
}

/// Draws `n` poses on `candidates` (navigable cell indices of one component) with every pair
/// within `max_pair_m` geodesic metres; positions are jittered inside their cells, headings
/// uniform. `None` when no such placement was found.
pub fn spawn(
    navigable: &Grid<bool>,
    candidates: &[usize],
    n: usize,
    max_pair_m: f64,
    rng: &mut impl Rng,
) -> Option<Vec<Pose2>> {
    if candidates.is_empty() || n == 0 {
        return None;
    }
    let max_cells = max_pair_m / CELL_SIZE_M;
    for _ in 0..RESTARTS {
        let first = candidates[rng.random_range(0..candidates.len())];
        let mut chosen = vec![first];
        let within = |from: usize| -> HashSet<usize> {
            geodesic_within(navigable, navigable.cell_at(from), max_cells).into_iter().map(|(i, _)| i).collect()
        };
        let first_field = geodesic_within(navigable, navigable.cell_at(first), max_cells);
        let mut near: Vec<usize> = first_field.iter().map(|&(i, _)| i).collect();
        near.sort_unstable();
        let mut fields = vec![near.iter().copied().collect::<HashSet<usize>>()];
        'agents: while chosen.len() < n {
            for _ in 0..TRIES_PER_AGENT {
                let pick = near[rng.random_range(0..near.len())];
                if fields.iter().all(|f| f.contains(&pick)) {
                    chosen.push(pick);
                    fields.push(within(pick));
                    continue 'agents;
                }
            }
            break;
        }
        if chosen.len() == n {
            return Some(
                chosen
                    .into_iter()
                    .map(|i| {
                        let cell = navigable.cell_at(i);
                        let x = (f64::from(cell.col) + rng.random_range(0.05..0.95)) * CELL_SIZE_M;
                        let y = (f64::from(cell.row) + rng.random_range(0.05..0.95)) * CELL_SIZE_M;
                        Pose2::new(x, y, rng.random_range(-PI..PI))
                    })
                    .collect(),
            );
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn geodesic_goes_around_walls() {
        // 20×20 open grid with a wall at col 10, rows 0..=15.
        let nav = Grid::from_vec(20, 20, (0..400).map(|i| !(i % 20 == 10 && i / 20 <= 15)).collect()).expect("shape");
        let d = geodesic_within(&nav, Cell::new(0, 9), 100.0);
        let idx = nav.index(Cell::new(0, 11)).expect("on grid");
        let found = d.iter().find(|(i, _)| *i == idx).map(|(_, v)| *v).expect("reached");
        // Straight line is 2 cells; around the wall is far longer.
        assert!(found > 30.0, "{found}");
    }

    #[test]
    fn spawned_agents_are_pairwise_close() {
        let nav = Grid::filled(200, 200, true);
        let candidates: Vec<usize> = (0..nav.len()).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let poses = spawn(&nav, &candidates, 4, 2.0, &mut rng).expect("spawn");
        for a in &poses {
            for b in &poses {
                assert!(a.distance_m(*b) <= 2.0 + 2.0 * CELL_SIZE_M);
            }
        }
    }
}
