//! [`Tour`]: a privileged teacher that plans tours, never a baseline. It reads the ground truth
//! through [`GlobalPlanner::observe`] (the true plan, which explorable cells nobody has seen,
//! the agents' true poses), picks viewpoints that see the true unseen area (a greedy set cover:
//! unseen samples within [`VIEW_RADIUS_M`] and in line of sight on the true plan), and routes
//! the team over them with the longest route minimised ([`crate::routing`]), using geodesic
//! distances on a 20 cm grid of the true navigable space. Each agent's goal is the first
//! viewpoint of its route. The oracle ([`super::oracle`]) splits the unseen area into N blobs
//! and sends each agent to its blob's nearest cell; a tour also orders the visits, so the team
//! does not leave pockets behind that cost a walk back. Its Steps bound what a teacher in this
//! action space can show.

use super::coscan::CoScan;
use super::global::{GlobalPlanner, PlanContext};
use crate::grid::{Cell, Grid};
use crate::raycast::wall_between;
use crate::routing::{Distances, min_max_routes};
use crate::sim::{Env, PlanSpace};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::Arc;

/// An unseen cell counts as seen from a viewpoint within this distance in line of sight
/// (under the 3.2 m mapping range: the 90° fan sees a room only while facing it).
pub const VIEW_RADIUS_M: f64 = 2.0;
/// Fine cells per side of a routing-grid block (20 cm blocks).
const BLOCK_CELLS: usize = 4;
/// Unseen samples and viewpoint candidates lie on a lattice of this pitch, fine cells (40 cm).
const SAMPLE_PITCH_CELLS: usize = 8;
/// The cover stops once this share of the reachable unseen samples is seen from a viewpoint.
const COVER_FRACTION: f64 = 0.97;
/// Most viewpoints one decision routes over.
const MAX_VIEWPOINTS: usize = 120;
/// A route's first viewpoint closer than this to the agent (fine cells) is skipped as the goal:
/// the agent stands there already.
const MIN_GOAL_CELLS: f32 = 12.0;
/// Routing-grid step costs: orthogonal and diagonal, in tenths of a block.
const STEP_COST: u32 = 10;
const DIAGONAL_COST: u32 = 14;

/// The privileged tour teacher.
pub struct Tour {
    ground: Option<Ground>,
    unseen: Vec<Cell>,
    true_cells: Vec<Cell>,
    /// Goals when nothing unseen is reachable (the end of an episode).
    coscan: CoScan,
}

/// What stays fixed over an episode: the true plan and its routing grid.
struct Ground {
    space: Arc<PlanSpace>,
    blocks: Blocks,
}

impl Tour {
    /// A tour teacher; the seed only drives the CoScan fallback at an episode's end.
    pub fn new(seed: u64) -> Self {
        Self { ground: None, unseen: Vec::new(), true_cells: Vec::new(), coscan: CoScan::new(seed) }
    }
}

impl GlobalPlanner for Tour {
    fn name(&self) -> &'static str {
        "tour"
    }

    fn observe(&mut self, env: &Env) {
        let space = env.shared_space();
        if self.ground.as_ref().is_none_or(|g| !Arc::ptr_eq(&g.space, space)) {
            self.ground = Some(Ground { space: space.clone(), blocks: Blocks::new(space.navigable()) });
        }
        self.unseen = env.tracker().unseen_on_lattice(SAMPLE_PITCH_CELLS, SAMPLE_PITCH_CELLS / 2);
        self.true_cells = env.agents().iter().map(|a| Cell::from_metres(a.true_pose.x_m, a.true_pose.y_m)).collect();
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let n = ctx.n_agents();
        let Some(ground) = &self.ground else { return self.coscan.plan(ctx) };
        let starts: Option<Vec<usize>> = (0..n).map(|a| ground.blocks.node_near(self.true_cells.get(a).copied().unwrap_or_else(|| ctx.agent_cell(a)))).collect();
        let Some(starts) = starts else { return self.coscan.plan(ctx) };
        let reachable = ground.blocks.distances(&starts).into_iter().map(|d| d != u32::MAX).collect::<Vec<_>>();
        let viewpoints = cover(ground, &reachable, &self.unseen);
        if viewpoints.is_empty() {
            return self.coscan.plan(ctx);
        }
        let fine = |d: u32| if d == u32::MAX { f32::INFINITY } else { (d as f32) * (BLOCK_CELLS as f32) / (STEP_COST as f32) };
        let fields: Vec<Vec<u32>> = viewpoints.iter().map(|&v| ground.blocks.distances(&[v])).collect();
        let between: Vec<Vec<f32>> = fields.iter().map(|f| viewpoints.iter().map(|&v| fine(f[v])).collect()).collect();
        let from_start: Vec<Vec<f32>> = starts.iter().map(|&s| fields.iter().map(|f| fine(f[s])).collect()).collect();
        let routes = min_max_routes(Distances { from_start: &from_start, between: &between });
        (0..n)
            .map(|a| {
                let route = &routes[a];
                // An agent with no stops heads for the viewpoint nearest to it.
                let nearest = || (0..viewpoints.len()).min_by(|&i, &j| from_start[a][i].total_cmp(&from_start[a][j]));
                let stop = route.iter().copied().find(|&s| from_start[a][s] >= MIN_GOAL_CELLS).or(route.last().copied()).or_else(nearest);
                stop.map_or_else(|| ctx.agent_cell(a), |s| ground.blocks.cell_of(viewpoints[s]))
            })
            .collect()
    }
}

/// Viewpoints (block nodes) that see the unseen samples: greedy set cover, the candidate that
/// sees the most still-uncovered samples first, until [`COVER_FRACTION`] of the coverable
/// samples are covered or [`MAX_VIEWPOINTS`] are chosen.
fn cover(ground: &Ground, reachable: &[bool], unseen: &[Cell]) -> Vec<usize> {
    let blocks = &ground.blocks;
    let radius = VIEW_RADIUS_M / crate::grid::CELL_SIZE_M;
    let reach = (radius / SAMPLE_PITCH_CELLS as f64).floor() as i32;
    let pitch = (SAMPLE_PITCH_CELLS / BLOCK_CELLS) as i32;
    // Candidates: reachable blocks on the sample lattice, each with the samples it sees.
    let mut candidates: Vec<usize> = Vec::new();
    let mut index_of = std::collections::HashMap::new();
    let mut sees: Vec<Vec<u32>> = Vec::new();
    let mut seen_from: Vec<Vec<u32>> = vec![Vec::new(); unseen.len()];
    for (u, &sample) in unseen.iter().enumerate() {
        let (br, bc) = (sample.row / BLOCK_CELLS as i32, sample.col / BLOCK_CELLS as i32);
        let (br, bc) = (br - br.rem_euclid(pitch), bc - bc.rem_euclid(pitch));
        for dr in -reach..=reach {
            for dc in -reach..=reach {
                let Some(node) = blocks.node(br + dr * pitch, bc + dc * pitch) else { continue };
                if !reachable[node] {
                    continue;
                }
                let at = blocks.cell_of(node);
                if at.distance_cells(sample) > radius || wall_between(at.centre_cells(), sample.centre_cells(), |c| !ground.space.plan().free().get(c).copied().unwrap_or(false)) {
                    continue;
                }
                let c = *index_of.entry(node).or_insert_with(|| {
                    candidates.push(node);
                    sees.push(Vec::new());
                    candidates.len() - 1
                });
                sees[c].push(u as u32);
                seen_from[u].push(c as u32);
            }
        }
    }
    let coverable = seen_from.iter().filter(|s| !s.is_empty()).count();
    let target = (coverable as f64 * COVER_FRACTION).ceil() as usize;
    let mut gain: Vec<usize> = sees.iter().map(Vec::len).collect();
    let mut covered = vec![false; unseen.len()];
    let (mut done, mut chosen) = (0, Vec::new());
    while done < target && chosen.len() < MAX_VIEWPOINTS {
        let Some(best) = (0..candidates.len()).max_by_key(|&c| (gain[c], Reverse(c))) else { break };
        if gain[best] == 0 {
            break;
        }
        chosen.push(candidates[best]);
        for &u in &sees[best] {
            if !std::mem::replace(&mut covered[u as usize], true) {
                done += 1;
                for &c in &seen_from[u as usize] {
                    gain[c as usize] -= 1;
                }
            }
        }
    }
    chosen
}

/// The routing grid: 20 cm blocks of the navigable space, a block passable when at least half
/// its cells are navigable. Two passable neighbours then never face each other across a wall
/// (their navigable cells would be at most 4 cells apart, and navigable space keeps the robot's
/// radius, 2 cells, off each side of any wall), and every passage at least 5 cells wide keeps a
/// passable line of blocks.
struct Blocks {
    width: usize,
    height: usize,
    passable: Vec<bool>,
    /// The navigable cell of each block nearest its centre.
    cell: Vec<Cell>,
}

impl Blocks {
    fn new(navigable: &Grid<bool>) -> Self {
        let (width, height) = (navigable.width().div_ceil(BLOCK_CELLS), navigable.height().div_ceil(BLOCK_CELLS));
        let mut passable = vec![false; width * height];
        let mut cell = vec![Cell::new(0, 0); width * height];
        let centre = (BLOCK_CELLS as f64 - 1.0) / 2.0;
        for br in 0..height {
            for bc in 0..width {
                let cells: Vec<Cell> = (0..BLOCK_CELLS * BLOCK_CELLS)
                    .map(|i| Cell::new((br * BLOCK_CELLS + i / BLOCK_CELLS) as i32, (bc * BLOCK_CELLS + i % BLOCK_CELLS) as i32))
                    .filter(|&c| navigable.get(c).copied().unwrap_or(false))
                    .collect();
                let b = br * width + bc;
                passable[b] = cells.len() * 2 >= BLOCK_CELLS * BLOCK_CELLS;
                let off_centre = |c: &Cell| (f64::from(c.row) - (br * BLOCK_CELLS) as f64 - centre).hypot(f64::from(c.col) - (bc * BLOCK_CELLS) as f64 - centre);
                if let Some(best) = cells.iter().min_by(|a, b| off_centre(a).total_cmp(&off_centre(b))) {
                    cell[b] = *best;
                }
            }
        }
        Self { width, height, passable, cell }
    }

    /// The passable block at block coordinates, if any.
    fn node(&self, row: i32, col: i32) -> Option<usize> {
        let (r, c) = (usize::try_from(row).ok()?, usize::try_from(col).ok()?);
        (r < self.height && c < self.width && self.passable[r * self.width + c]).then_some(r * self.width + c)
    }

    /// The passable block holding `cell`, or the nearest one within two blocks.
    fn node_near(&self, cell: Cell) -> Option<usize> {
        let (br, bc) = (cell.row.div_euclid(BLOCK_CELLS as i32), cell.col.div_euclid(BLOCK_CELLS as i32));
        (0..=2).find_map(|ring: i32| {
            (-ring..=ring)
                .flat_map(|dr| (-ring..=ring).map(move |dc| (dr, dc)))
                .filter(|&(dr, dc)| dr.abs().max(dc.abs()) == ring)
                .filter_map(|(dr, dc)| self.node(br + dr, bc + dc))
                .min_by_key(|&b| (self.cell[b].distance_cells(cell) * 100.0) as u64)
        })
    }

    /// The navigable cell that stands for a block.
    fn cell_of(&self, node: usize) -> Cell {
        self.cell[node]
    }

    /// Dijkstra from the source blocks over 8-connected passable blocks (no corner cutting), in
    /// tenths of a block; `u32::MAX` where unreachable.
    fn distances(&self, sources: &[usize]) -> Vec<u32> {
        let mut dist = vec![u32::MAX; self.passable.len()];
        let mut heap = BinaryHeap::new();
        for &s in sources {
            dist[s] = 0;
            heap.push(Reverse((0u32, s)));
        }
        while let Some(Reverse((d, b))) = heap.pop() {
            if d > dist[b] {
                continue;
            }
            let (r, c) = ((b / self.width) as i32, (b % self.width) as i32);
            for (dr, dc) in crate::grid::NEIGHBOURS_8 {
                let Some(next) = self.node(r + dr, c + dc) else { continue };
                let diagonal = dr != 0 && dc != 0;
                if diagonal && (self.node(r + dr, c).is_none() || self.node(r, c + dc).is_none()) {
                    continue;
                }
                let nd = d + if diagonal { DIAGONAL_COST } else { STEP_COST };
                if nd < dist[next] {
                    dist[next] = nd;
                    heap.push(Reverse((nd, next)));
                }
            }
        }
        dist
    }
}
