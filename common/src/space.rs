//! Configuration space of a disc robot on a free-space grid, and the explorable area the
//! metrics count.

use crate::grid::{CELL_SIZE_M, Cell, Grid};

/// Agent radius, metres (habitat-lab's default agent, as used by ANS / MAANS / MANTM).
pub const AGENT_RADIUS_M: f64 = 0.1;

/// Agent radius in cells.
pub fn agent_radius_cells() -> f64 {
    AGENT_RADIUS_M / CELL_SIZE_M
}

/// Cells where the centre of a disc of `radius_cells` can stand: every cell whose centre lies
/// within the radius of the cell's centre is free.
pub fn navigable(free: &Grid<bool>, radius_cells: f64) -> Grid<bool> {
    let blocked = free.map(|&f| !f);
    let grown = blocked.dilate_disc(radius_cells);
    let mut out = grown.map(|&b| !b);
    // Cells on the grid border have unknown neighbours off the grid: never navigable.
    let (w, h) = (out.width(), out.height());
    let reach = radius_cells.floor() as usize;
    for (i, v) in out.as_mut_slice().iter_mut().enumerate() {
        let (r, c) = (i / w, i % w);
        if r < reach || c < reach || r + reach >= h || c + reach >= w {
            *v = false;
        }
    }
    out
}

/// The explorable area of an episode: free cells the robot's body can cover when its centre moves
/// anywhere in the navigable component that contains `spawn` (the official code counts navmesh
/// points; counting the body's footprint also counts the strip along walls the robot sees).
pub fn explorable(free: &Grid<bool>, navigable: &Grid<bool>, spawn: Cell, radius_cells: f64) -> Grid<bool> {
    let reachable = navigable.flood_fill(spawn);
    let offsets = footprint(radius_cells);
    let mut covered = Grid::filled(free.width(), free.height(), false);
    for (cell, &r) in reachable.iter_cells() {
        if !r {
            continue;
        }
        for &(dr, dc) in &offsets {
            let target = cell.offset(dr, dc);
            if free.is_set(target)
                && let Some(v) = covered.get_mut(target)
            {
                *v = true;
            }
        }
    }
    covered
}

/// Offsets of the cells a robot of `radius_cells` touches when its centre sits at the centre of
/// the origin cell (the disc reaches into the cell's square).
pub fn footprint(radius_cells: f64) -> Vec<(i32, i32)> {
    let reach = radius_cells.ceil() as i32 + 1;
    let gap = |d: i32| (f64::from(d.abs()) - 0.5).max(0.0);
    let mut out = Vec::new();
    for dr in -reach..=reach {
        for dc in -reach..=reach {
            if gap(dr).powi(2) + gap(dc).powi(2) <= radius_cells * radius_cells + 1e-9 {
                out.push((dr, dc));
            }
        }
    }
    out
}

/// Euclidean distance in cells from each cell's centre to the nearest blocked cell's centre
/// (Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled Functions", 2012); cells off
/// the grid count as blocked. Blocked cells get 0.
pub fn clearance_cells(free: &Grid<bool>) -> Grid<f32> {
    let (w, h) = (free.width(), free.height());
    // Squared distances; the grid border stands in for the blocked outside.
    let big = ((w + h) * (w + h)) as f64;
    let mut sq: Vec<f64> = free.as_slice().iter().map(|&f| if f { big } else { 0.0 }).collect();
    let mut line = Vec::new();
    let mut out = Vec::new();
    for c in 0..w {
        line.clear();
        line.push(0.0);
        line.extend((0..h).map(|r| sq[r * w + c]));
        line.push(0.0);
        distance_1d(&line, &mut out);
        for r in 0..h {
            sq[r * w + c] = out[r + 1];
        }
    }
    for r in 0..h {
        line.clear();
        line.push(0.0);
        line.extend_from_slice(&sq[r * w..(r + 1) * w]);
        line.push(0.0);
        distance_1d(&line, &mut out);
        sq[r * w..(r + 1) * w].copy_from_slice(&out[1..=w]);
    }
    Grid::from_vec(w, h, sq.into_iter().map(|d| d.sqrt() as f32).collect()).unwrap_or_else(|| Grid::filled(w, h, 0.0))
}

/// 1-D squared Euclidean distance transform of `f` (lower envelope of parabolas).
fn distance_1d(f: &[f64], out: &mut Vec<f64>) {
    let n = f.len();
    out.clear();
    out.resize(n, 0.0);
    let mut v = vec![0usize; n];
    let mut z = vec![0.0f64; n + 1];
    let mut k = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0 and the new parabola dominates from −∞.
                v[0] = q;
                z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let d = q as f64 - p as f64;
        *o = d * d + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clearance_matches_brute_force() {
        let free = Grid::from_vec(
            9,
            7,
            (0..63).map(|i| !(i == 20 || i == 40 || i % 9 == 0 || !(9..54).contains(&i) || i % 9 == 8)).collect(),
        )
        .expect("shape");
        let fast = clearance_cells(&free);
        for (cell, &d) in fast.iter_cells() {
            let mut best = f64::INFINITY;
            for r in -1..=7 {
                for c in -1..=9 {
                    let other = Cell::new(r, c);
                    if !free.is_set(other) {
                        best = best.min(cell.distance_cells(other));
                    }
                }
            }
            assert!((f64::from(d) - best).abs() < 1e-5, "{cell:?}: {d} vs {best}");
        }
    }

    #[test]
    fn navigable_keeps_clearance_from_walls() {
        // 9×9 free room inside a 1-cell wall ring: 11×11 grid.
        let mut free = Grid::filled(11, 11, false);
        for r in 1..10 {
            for c in 1..10 {
                *free.get_mut(Cell::new(r, c)).expect("on grid") = true;
            }
        }
        let nav = navigable(&free, 2.0);
        // Centres need 2 cells of clearance: rows/cols 3..=7 → 5×5.
        assert_eq!(nav.count_true(), 25);
        let expl = explorable(&free, &nav, Cell::new(5, 5), 2.0);
        // The body reaches every free cell but the four corners, which lie 2.12 cells from the
        // nearest centre.
        assert_eq!(expl.count_true(), 77);
        assert_eq!(footprint(2.0).len(), 21);
    }
}
