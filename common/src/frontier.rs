//! Frontiers of the merged map: explored free cells next to unknown space (and not next to an
//! obstacle, as in the official planners, reference §9), grouped into 8-connected clusters.

use crate::grid::{Cell, NEIGHBOURS_4, NEIGHBOURS_8};
use crate::mapping::OccupancyMap;

/// Clusters smaller than this are noise (the official `ft_cluster` keeps ≥ 5 members).
pub const MIN_CLUSTER_CELLS: usize = 5;

/// One group of touching frontier cells.
#[derive(Debug, Clone, PartialEq)]
pub struct FrontierCluster {
    /// Member cells.
    pub cells: Vec<Cell>,
    /// The member nearest the cluster's centroid.
    pub centre: Cell,
}

/// True when `cell` is a frontier cell of `map`.
pub fn is_frontier(map: &OccupancyMap, cell: Cell) -> bool {
    if !map.is_free_explored(cell) {
        return false;
    }
    let mut unknown = false;
    for (dr, dc) in NEIGHBOURS_4 {
        let n = cell.offset(dr, dc);
        if map.obstacle().is_set(n) {
            return false;
        }
        if map.explored().get(n).is_some_and(|&e| !e) {
            unknown = true;
        }
    }
    unknown
}

/// All frontier clusters of `map` with at least [`MIN_CLUSTER_CELLS`] members, in scan order.
pub fn clusters(map: &OccupancyMap) -> Vec<FrontierCluster> {
    let Some((lo, hi)) = map.explored_bounds() else {
        return Vec::new();
    };
    let grid = map.explored();
    let mut seen = vec![false; grid.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for row in lo.row.max(0)..=hi.row {
        for col in lo.col.max(0)..=hi.col {
            let start = Cell::new(row, col);
            let Some(si) = grid.index(start) else { continue };
            if seen[si] || !is_frontier(map, start) {
                continue;
            }
            seen[si] = true;
            stack.push(start);
            let mut cells = Vec::new();
            while let Some(c) = stack.pop() {
                cells.push(c);
                for (dr, dc) in NEIGHBOURS_8 {
                    let n = c.offset(dr, dc);
                    if let Some(ni) = grid.index(n)
                        && !seen[ni]
                        && is_frontier(map, n)
                    {
                        seen[ni] = true;
                        stack.push(n);
                    }
                }
            }
            if cells.len() >= MIN_CLUSTER_CELLS {
                let (sr, sc) = cells.iter().fold((0.0, 0.0), |(a, b), c| (a + f64::from(c.row), b + f64::from(c.col)));
                let k = cells.len() as f64;
                let centroid = Cell::new((sr / k).round() as i32, (sc / k).round() as i32);
                let centre = *cells
                    .iter()
                    .min_by(|a, b| a.distance_cells(centroid).total_cmp(&b.distance_cells(centroid)))
                    .unwrap_or(&cells[0]);
                out.push(FrontierCluster { cells, centre });
            }
        }
    }
    out
}

/// Unknown cells of `map` within `radius_cells` of `centre` not yet in `claimed` (the utility
/// of a goal: how much it may reveal).
pub fn unknown_near(map: &OccupancyMap, centre: Cell, disc: &[(i32, i32)], claimed: &[bool]) -> usize {
    disc.iter()
        .filter(|&&(dr, dc)| {
            let c = centre.offset(dr, dc);
            map.explored().index(c).is_some_and(|i| !map.explored().as_slice()[i] && !claimed[i])
        })
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose2;
    use crate::grid::{CELL_SIZE_M, Grid};
    use crate::mapping::seen_from;

    #[test]
    fn frontier_lies_at_the_edge_of_the_seen_fan() {
        let free = Grid::filled(200, 200, true);
        let maps = seen_from(&free, &[Pose2::new(100.5 * CELL_SIZE_M, 100.5 * CELL_SIZE_M, 0.0)]);
        let found = clusters(maps.merged());
        // One fan, one connected frontier (its arc and its two edges).
        assert_eq!(found.len(), 1, "{}", found.len());
        for c in &found[0].cells {
            let d = c.distance_cells(Cell::new(100, 100));
            assert!(d < 66.0, "{c:?} at {d}");
            assert!(is_frontier(maps.merged(), *c));
        }
    }
}
