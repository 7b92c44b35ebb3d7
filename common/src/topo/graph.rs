//! The topological map (paper, Topological Mapper): main nodes where the agents have been, and
//! ghost nodes — [`GHOSTS_PER_NODE`] directions at λ = 3 m around each main node — for the unexplored places
//! next to them, in one team graph (petgraph) in the shared world frame. Each main node records
//! the agent that made it, so an agent's own graph is the subgraph of its nodes.
//!
//! Rules, with where they come from (paper P, official code M, reference §6):
//! - New main node: when an agent passes within 0.5 m of a ghost (P: "a ghost node can be
//!   converted to a main node"; M: 0.5 m), or when no main node lies within 1 m and the
//!   panorama's cosine similarity to every main node within 3 m is below 0.75 (P). It is linked
//!   to the node the agent last localised at (P).
//! - Cross-agent merge: an agent never creates a main node within 3 m of another agent's node;
//!   it localises there and links to it, which is the paper's "merge nodes from different maps
//!   closer than 3 m and redirect edges" done at insertion time.
//! - Ghost pruning on the merged metric map, each global step: a ghost off the map, on a known
//!   obstacle, already explored (no unknown cell of its 0.5 m disc in its line of sight: the
//!   paper's explored-area test, where an unknown cell behind a known wall cannot be seen from
//!   the ghost, so a ghost against an outer wall is explored once its side is), or behind a known wall
//!   with no path round it within twice the straight line (an FMM test) is removed (P); ghosts
//!   within 2 m of another main node are removed and ghosts within 0.5 m of each other merged
//!   (M, where P is vague).
//! - Frontier ghosts, ours (neither P nor M): at each pruning the merged map's frontier cells
//!   1.5 m from any other ghost join the ring ghosts as candidates. Ring slots 3 m out miss
//!   frontiers between slots or further away; restricted to ring ghosts even the privileged
//!   oracle fell behind CoScan (`models/README.md`).
//! - Edges between main nodes carry FMM geodesic distances on the merged map (P); links whose
//!   geodesic is more than twice their straight line, or unreachable, are deleted (P: "delete
//!   the connection of main nodes with far-distant FMM distance").

use super::descriptor::{PlaceEncoder, RangeRingEncoder, cosine};
use crate::fmm::{FmmSolver, Stop, Window};
use crate::frontier::FrontierCluster;
use crate::geometry::Pose2;
use crate::grid::{CELL_SIZE_M, Cell, Grid, disc_offsets};
use crate::mapping::OccupancyMap;
use petgraph::Undirected;
use petgraph::stable_graph::{NodeIndex, StableGraph};
use petgraph::visit::{EdgeRef, IntoEdgeReferences};

/// Ghost nodes per main node: 24 as in the official train and eval scripts, not the paper's
/// m = 12, because the finer ring is clearly better: with goals restricted to ghost nodes the
/// privileged oracle needs 214.4 Steps instead of 238.2 (N = 3, 52 training plans), and the HTP
/// trained on 12-ghost rings already 233.9 instead of 242.8 (`models/README.md`).
pub const GHOSTS_PER_NODE: usize = 24;
/// Distance of ghosts from their main node, metres (paper λ = 3 m).
pub const GHOST_DISTANCE_M: f64 = 3.0;
/// Cosine similarity under which a place is new (paper 0.75).
pub const NEW_PLACE_SIMILARITY: f32 = 0.75;
/// Main nodes of different agents closer than this are one place, metres (paper 3 m).
pub const MERGE_DISTANCE_M: f64 = 3.0;
/// An agent this close to a ghost has reached it, metres (official 0.5 m).
pub const GHOST_REACHED_M: f64 = 0.5;
/// No new main node this close to an existing one, metres.
pub const MIN_NODE_SPACING_M: f64 = 1.0;
/// Ghosts this close to a main node other than their parent are removed, metres (official 2 m).
pub const GHOST_NEAR_MAIN_M: f64 = 2.0;
/// Ghosts this close to each other are merged, metres (official 0.5 m).
pub const GHOST_DUPLICATE_M: f64 = 0.5;
/// A ghost with no unknown cell in its line of sight within this radius is explored, metres.
pub const GHOST_EXPLORED_RADIUS_M: f64 = 0.5;
/// Frontier ghosts are frontier cells at least this far from every other ghost, metres: the ring
/// alone cannot stand for a frontier that lies between its slots or beyond 3 m (see
/// [`TopoMap::prune_ghosts`]).
pub const FRONTIER_GHOST_SPACING_M: f64 = 1.5;
/// A main-node link longer than this factor times its straight line is spurious.
pub const EDGE_DETOUR_FACTOR: f32 = 2.0;

/// A place an agent has been.
#[derive(Debug, Clone, PartialEq)]
pub struct MainNode {
    /// Position in the world frame, metres.
    pub pos_m: (f64, f64),
    /// Unit place embedding.
    pub embedding: Vec<f32>,
    /// Agent that created the node.
    pub creator: usize,
}

/// Where a ghost node comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GhostKind {
    /// One of the ring of [`GHOSTS_PER_NODE`] around its main node (paper); reaching it makes a
    /// main node.
    Ring,
    /// A frontier cell of the merged map, re-derived at every pruning (see [`FRONTIER_GHOST_SPACING_M`]).
    Frontier,
}

/// An unexplored direction next to a main node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GhostNode {
    /// Position in the world frame, metres.
    pub pos_m: (f64, f64),
    /// The main node it belongs to.
    pub parent: NodeIndex,
    /// Ring or frontier ghost.
    pub kind: GhostKind,
}

/// A node of the topological map.
#[derive(Debug, Clone, PartialEq)]
pub enum TopoNode {
    /// A visited place.
    Main(MainNode),
    /// A candidate goal.
    Ghost(GhostNode),
}

/// The team's topological map.
pub struct TopoMap {
    graph: StableGraph<TopoNode, f32, Undirected>,
    last: Vec<Option<NodeIndex>>,
    encoder: Box<dyn PlaceEncoder>,
}

impl std::fmt::Debug for TopoMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TopoMap")
            .field("main_nodes", &self.main_nodes().count())
            .field("ghosts", &self.ghosts().count())
            .finish()
    }
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

fn cell_of(p: (f64, f64)) -> Cell {
    Cell::from_metres(p.0, p.1)
}

/// True when a path from `from` to `to` over the merged map (unknown free) is at most
/// [`EDGE_DETOUR_FACTOR`] times their straight line.
fn reachable_around(merged: &OccupancyMap, solver: &mut FmmSolver, from: (f64, f64), to: (f64, f64)) -> bool {
    let (w, h) = (merged.explored().width(), merged.explored().height());
    let (a, b) = (cell_of(from), cell_of(to));
    let straight = a.distance_cells(b) as f32;
    let window = Window::around([a, b], (straight * EDGE_DETOUR_FACTOR / 2.0) as i32 + 10, w, h).unwrap_or(Window::full(w, h));
    let field = solver.solve_window_with(w, h, |i| merged.is_traversable_index(i), &[a], window, Stop::After { cell: b, extra: 0.0 });
    field.get(b).is_some_and(|d| d <= EDGE_DETOUR_FACTOR * straight)
}

impl TopoMap {
    /// An empty map for `n_agents` agents with the default range-ring encoder.
    pub fn new(n_agents: usize) -> Self {
        Self::with_encoder(n_agents, Box::new(RangeRingEncoder))
    }

    /// An empty map with a chosen place encoder.
    pub fn with_encoder(n_agents: usize, encoder: Box<dyn PlaceEncoder>) -> Self {
        Self {
            graph: StableGraph::default(),
            last: vec![None; n_agents],
            encoder,
        }
    }

    /// The underlying graph.
    pub fn graph(&self) -> &StableGraph<TopoNode, f32, Undirected> {
        &self.graph
    }

    /// Main nodes with their indices.
    pub fn main_nodes(&self) -> impl Iterator<Item = (NodeIndex, &MainNode)> {
        self.graph.node_indices().filter_map(|i| match &self.graph[i] {
            TopoNode::Main(m) => Some((i, m)),
            TopoNode::Ghost(_) => None,
        })
    }

    /// Ghost nodes with their indices.
    pub fn ghosts(&self) -> impl Iterator<Item = (NodeIndex, &GhostNode)> {
        self.graph.node_indices().filter_map(|i| match &self.graph[i] {
            TopoNode::Ghost(g) => Some((i, g)),
            TopoNode::Main(_) => None,
        })
    }

    /// Links between main nodes with their weights (metres).
    pub fn main_edges(&self) -> Vec<(NodeIndex, NodeIndex, f32)> {
        (&self.graph)
            .edge_references()
            .filter(|e| matches!(self.graph[e.source()], TopoNode::Main(_)) && matches!(self.graph[e.target()], TopoNode::Main(_)))
            .map(|e| (e.source(), e.target(), *e.weight()))
            .collect()
    }

    /// The main node an agent last localised at.
    pub fn localised(&self, agent: usize) -> Option<NodeIndex> {
        self.last.get(agent).copied().flatten()
    }

    fn main_pos(&self, i: NodeIndex) -> Option<(f64, f64)> {
        match self.graph.node_weight(i)? {
            TopoNode::Main(m) => Some(m.pos_m),
            TopoNode::Ghost(_) => None,
        }
    }

    fn add_main(&mut self, agent: usize, pos_m: (f64, f64), embedding: Vec<f32>) -> NodeIndex {
        let node = self.graph.add_node(TopoNode::Main(MainNode { pos_m, embedding, creator: agent }));
        for k in 0..GHOSTS_PER_NODE {
            let a = std::f64::consts::TAU * k as f64 / GHOSTS_PER_NODE as f64;
            let g = (pos_m.0 + GHOST_DISTANCE_M * a.cos(), pos_m.1 + GHOST_DISTANCE_M * a.sin());
            // Slots next to an existing main node are not opened.
            if self.main_nodes().any(|(i, m)| i != node && dist(m.pos_m, g) < GHOST_NEAR_MAIN_M) {
                continue;
            }
            let ghost = self.graph.add_node(TopoNode::Ghost(GhostNode { pos_m: g, parent: node, kind: GhostKind::Ring }));
            self.graph.add_edge(node, ghost, GHOST_DISTANCE_M as f32);
        }
        self.localise(agent, node);
        node
    }

    fn localise(&mut self, agent: usize, node: NodeIndex) {
        if let Some(prev) = self.last[agent]
            && prev != node
            && self.graph.find_edge(prev, node).is_none()
            && let (Some(a), Some(b)) = (self.main_pos(prev), self.main_pos(node))
        {
            self.graph.add_edge(prev, node, dist(a, b) as f32);
        }
        self.last[agent] = Some(node);
    }

    /// Updates the map with one agent's position this env step: `estimated` is where the agent
    /// believes it is (node positions), `true_pose` where its panorama is taken on the plan.
    pub fn observe(&mut self, agent: usize, estimated: Pose2, true_pose: Pose2, plan: &Grid<bool>) {
        let here = (estimated.x_m, estimated.y_m);
        let reached = self
            .ghosts()
            .find(|(_, g)| g.kind == GhostKind::Ring && dist(g.pos_m, here) <= GHOST_REACHED_M)
            .map(|(i, _)| i);
        if let Some(ghost) = reached {
            self.graph.remove_node(ghost);
            let embedding = self.encoder.embed(plan, true_pose);
            self.add_main(agent, here, embedding);
            return;
        }
        let nearest = self
            .main_nodes()
            .map(|(i, m)| (dist(m.pos_m, here), i, m.creator))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match nearest {
            None => {
                let embedding = self.encoder.embed(plan, true_pose);
                self.add_main(agent, here, embedding);
            }
            Some((d, _, _)) if d < MIN_NODE_SPACING_M => {}
            Some(_) => {
                if let Some(other) = self
                    .main_nodes()
                    .filter(|(_, m)| m.creator != agent && dist(m.pos_m, here) < MERGE_DISTANCE_M)
                    .min_by(|a, b| dist(a.1.pos_m, here).total_cmp(&dist(b.1.pos_m, here)))
                    .map(|(i, _)| i)
                {
                    self.localise(agent, other);
                    return;
                }
                let embedding = self.encoder.embed(plan, true_pose);
                let best = self
                    .main_nodes()
                    .filter(|(_, m)| dist(m.pos_m, here) < GHOST_DISTANCE_M)
                    .map(|(i, m)| (cosine(&m.embedding, &embedding), i))
                    .max_by(|a, b| a.0.total_cmp(&b.0));
                match best {
                    Some((sim, node)) if sim >= NEW_PLACE_SIMILARITY => self.localise(agent, node),
                    _ => {
                        self.add_main(agent, here, embedding);
                    }
                }
            }
        }
    }

    /// Updates the map with every agent of `env` after an env step (estimated poses for the
    /// nodes, true poses for the panoramas).
    pub fn observe_team(&mut self, env: &crate::sim::Env) {
        for (i, a) in env.agents().iter().enumerate() {
            self.observe(i, a.estimated_pose, a.true_pose, env.space().plan().free());
        }
    }

    /// Removes ring ghosts the merged map rules out (see the module rules) and returns how many,
    /// then replaces the frontier ghosts with the cells of `frontiers` (the merged map's
    /// clusters, as a [`PlanContext`](crate::planners::PlanContext) already holds them) that lie
    /// at least [`FRONTIER_GHOST_SPACING_M`] from every kept ghost and from each other, each a
    /// child of its nearest main node.
    pub fn prune_ghosts(&mut self, merged: &OccupancyMap, frontiers: &[FrontierCluster]) -> usize {
        self.prune_ghosts_with(merged, frontiers, &mut FmmSolver::new())
    }

    /// [`TopoMap::prune_ghosts`] with a caller's FMM buffers.
    pub fn prune_ghosts_with(&mut self, merged: &OccupancyMap, frontiers: &[FrontierCluster], solver: &mut FmmSolver) -> usize {
        let explored_disc = disc_offsets(GHOST_EXPLORED_RADIUS_M / CELL_SIZE_M);
        let mains: Vec<(NodeIndex, (f64, f64))> = self.main_nodes().map(|(i, m)| (i, m.pos_m)).collect();
        let mut remove = Vec::new();
        let mut kept: Vec<(f64, f64)> = Vec::new();
        let ghosts: Vec<(NodeIndex, GhostNode)> = self.ghosts().map(|(i, g)| (i, *g)).collect();
        for (i, g) in ghosts {
            if g.kind == GhostKind::Frontier {
                self.graph.remove_node(i);
                continue;
            }
            let cell = cell_of(g.pos_m);
            let off_map = || !merged.explored().contains(cell);
            let on_obstacle = || merged.obstacle().is_set(cell);
            let near_main = || mains.iter().any(|&(m, p)| m != g.parent && dist(p, g.pos_m) < GHOST_NEAR_MAIN_M);
            let duplicate = || kept.iter().any(|&k| dist(k, g.pos_m) < GHOST_DUPLICATE_M);
            let explored = || merged.nothing_to_see(cell, &explored_disc);
            // A wall in the way is fine if a path goes round it (through a door): the paper's
            // FMM test between a main node and its ghost. (The ghost's own cell is left out of
            // the line: a ghost on an obstacle goes by `on_obstacle`.)
            let mut behind_wall = || {
                self.main_pos(g.parent).is_some_and(|p| {
                    merged.obstacle_between((p.0 / CELL_SIZE_M, p.1 / CELL_SIZE_M), (g.pos_m.0 / CELL_SIZE_M, g.pos_m.1 / CELL_SIZE_M))
                        && !reachable_around(merged, solver, p, g.pos_m)
                })
            };
            // Cheapest rules first: the line-of-sight and FMM tests run only for ghosts the
            // others keep.
            if off_map() || on_obstacle() || near_main() || duplicate() || explored() || behind_wall() {
                remove.push(i);
            } else {
                kept.push(g.pos_m);
            }
        }
        for &i in &remove {
            self.graph.remove_node(i);
        }
        self.add_frontier_ghosts(frontiers, &mains, kept);
        remove.len()
    }

    /// Adds frontier ghosts (see [`TopoMap::prune_ghosts`]) given the kept ring ghosts.
    fn add_frontier_ghosts(&mut self, frontiers: &[FrontierCluster], mains: &[(NodeIndex, (f64, f64))], kept: Vec<(f64, f64)>) {
        if mains.is_empty() {
            return;
        }
        let bin_of = |p: (f64, f64)| ((p.0 / FRONTIER_GHOST_SPACING_M).floor() as i64, (p.1 / FRONTIER_GHOST_SPACING_M).floor() as i64);
        let mut bins: std::collections::HashMap<(i64, i64), Vec<(f64, f64)>> = std::collections::HashMap::new();
        for p in kept {
            bins.entry(bin_of(p)).or_default().push(p);
        }
        for cluster in frontiers {
            for &cell in &cluster.cells {
                let p = cell.centre_m();
                let (bx, by) = bin_of(p);
                let crowded = (bx - 1..=bx + 1)
                    .flat_map(|x| (by - 1..=by + 1).map(move |y| (x, y)))
                    .any(|b| bins.get(&b).is_some_and(|v| v.iter().any(|&q| dist(p, q) < FRONTIER_GHOST_SPACING_M)));
                if crowded {
                    continue;
                }
                bins.entry((bx, by)).or_default().push(p);
                let Some(&(parent, at)) = mains.iter().min_by(|a, b| dist(a.1, p).total_cmp(&dist(b.1, p))) else { continue };
                let ghost = self.graph.add_node(TopoNode::Ghost(GhostNode { pos_m: p, parent, kind: GhostKind::Frontier }));
                self.graph.add_edge(parent, ghost, dist(at, p) as f32);
            }
        }
    }

    /// Sets every main-node link to its FMM geodesic length on the merged map (metres) and
    /// deletes links that are unreachable or more than [`EDGE_DETOUR_FACTOR`] times their
    /// straight line; returns how many were deleted.
    pub fn refresh_edges(&mut self, merged: &OccupancyMap, solver: &mut FmmSolver) -> usize {
        let (w, h) = (merged.explored().width(), merged.explored().height());
        let mut deleted = 0;
        for (a, b, _) in self.main_edges() {
            let (Some(pa), Some(pb)) = (self.main_pos(a), self.main_pos(b)) else { continue };
            let (ca, cb) = (cell_of(pa), cell_of(pb));
            let straight = dist(pa, pb) as f32;
            let pad = (2.0 * f64::from(straight) / CELL_SIZE_M) as i32 + 10;
            let window = Window::around([ca, cb], pad, w, h).unwrap_or(Window::full(w, h));
            let field = solver.solve_window_with(w, h, |i| merged.is_traversable_index(i), &[ca], window, Stop::After { cell: cb, extra: 0.0 });
            let Some(e) = self.graph.find_edge(a, b) else { continue };
            match field.get(cb).map(|d| d * CELL_SIZE_M as f32) {
                Some(g) if g <= EDGE_DETOUR_FACTOR * straight + 0.5 => self.graph[e] = g,
                _ => {
                    self.graph.remove_edge(e);
                    deleted += 1;
                }
            }
        }
        deleted
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;
    use crate::mapping::{TeamMaps, seen_from};

    /// A 10 m open square with a wall 2.5 m east of an agent that looked all round once.
    fn looked_round_by_a_wall() -> TeamMaps {
        let mut free = Grid::filled(200, 200, true);
        for row in 0..200 {
            for col in 150..153 {
                *free.get_mut(Cell::new(row, col)).expect("in grid") = false;
            }
        }
        let turns: Vec<Pose2> = (0..4).map(|quarter| Pose2::new(100.5 * CELL_SIZE_M, 100.5 * CELL_SIZE_M, f64::from(quarter) * std::f64::consts::FRAC_PI_2)).collect();
        seen_from(&free, &turns)
    }

    #[test]
    fn a_ghost_against_a_seen_wall_has_nothing_left_to_see() {
        let maps = looked_round_by_a_wall();
        let merged = maps.merged();
        let disc = disc_offsets(GHOST_EXPLORED_RADIUS_M / CELL_SIZE_M);
        // 0.25 m from the wall: the unknown cells of its disc are all behind the wall.
        let by_wall = Cell::new(100, 145);
        assert!(disc.iter().any(|&(dr, dc)| !merged.explored().get(by_wall.offset(dr, dc)).is_none_or(|e| *e)), "unknown cells lie within the disc, behind the wall");
        assert!(!disc.iter().all(|&(dr, dc)| merged.is_free_explored(by_wall.offset(dr, dc))), "the disc is not all free: a free-only test keeps this ghost");
        assert!(merged.nothing_to_see(by_wall, &disc));
        // 3 m west, at the edge of the 3.2 m vision range: unknown open space is in sight.
        assert!(!merged.nothing_to_see(Cell::new(100, 40), &disc));
        // Deep in the seen area, with no wall near: explored.
        assert!(merged.nothing_to_see(Cell::new(100, 100), &disc));
    }
}
