//! The ghost nearest to a goal cell: how a goal chosen anywhere on the map becomes an action in
//! the HTP's action space (imitation labels, `ghosts:<planner>`).

use crate::grid::Cell;

/// Index of the ghost position nearest to `goal` (straight line); `None` when there is none.
pub fn nearest_ghost(ghosts_m: &[(f64, f64)], goal: Cell) -> Option<usize> {
    let (gx, gy) = goal.centre_m();
    ghosts_m
        .iter()
        .enumerate()
        .min_by(|x, y| (x.1.0 - gx).hypot(x.1.1 - gy).total_cmp(&(y.1.0 - gx).hypot(y.1.1 - gy)))
        .map(|(j, _)| j)
}
