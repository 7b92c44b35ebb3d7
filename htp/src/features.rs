//! Building an [`HtpObservation`] from the team's topological map, the merged metric map and
//! FMM fields, and the [`History`] of past decisions behind the history graphs.

use crate::observation::{
    DISTANCE_SCALE_M, GLOBAL_FEATURES, HISTORY_STEPS, HtpObservation, MAX_AGENTS, MAX_MAIN_NODES, NodeFeatures, POSITION_SCALE_M,
    UNKNOWN_RADIUS_M, UNREACHABLE_DISTANCE,
};
use mantm_common::grid::{CELL_SIZE_M, Cell, disc_offsets};
use mantm_common::mapping::OccupancyMap;
use mantm_common::planners::PlanContext;
use mantm_common::topo::TopoMap;
use petgraph::stable_graph::NodeIndex;
use std::collections::VecDeque;

/// Every this many cells of the feature disc is sampled (the fraction needs no more).
const UNKNOWN_SAMPLE_STRIDE: i32 = 3;

/// Past agent positions, chosen main nodes and chosen ghosts, newest last, bounded to
/// [`HISTORY_STEPS`] decisions per agent.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct History {
    agents: VecDeque<(f64, f64)>,
    main: VecDeque<(f64, f64)>,
    ghosts: VecDeque<(f64, f64)>,
}

impl History {
    /// Records one agent's decision: where it stood, the main node and the ghost it chose.
    pub fn push(&mut self, agent_m: (f64, f64), main_m: (f64, f64), ghost_m: (f64, f64), n_agents: usize) {
        let cap = HISTORY_STEPS * n_agents.clamp(1, MAX_AGENTS);
        for (q, p) in [(&mut self.agents, agent_m), (&mut self.main, main_m), (&mut self.ghosts, ghost_m)] {
            q.push_back(p);
            while q.len() > cap {
                q.pop_front();
            }
        }
    }

    /// Decisions recorded (across agents).
    pub fn len(&self) -> usize {
        self.agents.len()
    }

    /// True before the first decision.
    pub fn is_empty(&self) -> bool {
        self.agents.is_empty()
    }
}

/// The candidate goals behind an observation's ghost list.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidates {
    /// Ghost positions (metres), in observation order.
    pub ghosts_m: Vec<(f64, f64)>,
    /// Each ghost's main-node position (metres).
    pub parents_m: Vec<(f64, f64)>,
}

impl Candidates {
    /// The ghost standing for a teacher's `goal`: the candidate nearest to it (0 when none), the
    /// label of imitation and of DAgger.
    pub fn label(&self, goal: Cell) -> usize {
        mantm_common::topo::nearest_ghost(&self.ghosts_m, goal).unwrap_or(0)
    }
}

/// Episode-level numbers for the critic's globals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeProgress {
    /// Merged coverage of the explorable area, 0..1.
    pub coverage: f64,
    /// Env steps done ÷ horizon.
    pub progress: f64,
}

/// What an HTP-style planner keeps of an episode: the team's topological map (created at the
/// first step), the decision history, and the step and progress of the last env step seen.
#[derive(Debug, Default)]
pub struct EpisodeView {
    topo: Option<TopoMap>,
    history: History,
    episode: Option<EpisodeProgress>,
    step: u32,
}

impl EpisodeView {
    /// Follows one env step: every agent's pose into the map, and the episode's progress.
    pub fn follow(&mut self, env: &mantm_common::sim::Env) {
        self.topo.get_or_insert_with(|| TopoMap::new(env.agents().len())).observe_team(env);
        self.step = env.tracker().step();
        self.episode = Some(EpisodeProgress {
            coverage: env.tracker().coverage(),
            progress: f64::from(self.step) / f64::from(env.config().horizon.max(1)),
        });
    }

    /// Prunes the ghosts on the merged map and builds the decision's observation; `None` before
    /// the first step or when no ghost is left.
    pub fn observe(&mut self, ctx: &mut PlanContext<'_>) -> Option<(HtpObservation, Candidates)> {
        let topo = self.topo.as_mut()?;
        let maps = ctx.maps;
        topo.prune_ghosts(maps.merged(), ctx.frontiers());
        observe(topo, &self.history, ctx, self.episode?)
    }

    /// Records agent `a`'s choice of ghost `j` in the history and returns its goal cell.
    pub fn commit(&mut self, ctx: &PlanContext<'_>, candidates: &Candidates, a: usize, j: usize) -> Cell {
        let here = (ctx.poses[a].x_m, ctx.poses[a].y_m);
        let g = candidates.ghosts_m[j];
        self.history.push(here, candidates.parents_m[j], g, ctx.n_agents());
        Cell::from_metres(g.0, g.1)
    }

    /// Env step of the last followed step.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// Decisions in the history.
    pub fn history_len(&self) -> usize {
        self.history.len()
    }

    /// The topological map, once the first step was followed.
    pub fn topo(&self) -> Option<&TopoMap> {
        self.topo.as_ref()
    }
}

/// Fraction of the disc around a point that is unknown on the merged map and in the point's
/// line of sight (what a visit there could still reveal).
fn unknown_fraction(merged: &OccupancyMap, disc: &[(i32, i32)], at_m: (f64, f64)) -> f32 {
    let c = Cell::from_metres(at_m.0, at_m.1);
    let unknown = disc.iter().filter(|&&(dr, dc)| merged.unseen_in_sight(c, c.offset(dr, dc))).count();
    unknown as f32 / disc.len().max(1) as f32
}

/// The main nodes the network sees: all if at most [`MAX_MAIN_NODES`], else those with ghosts
/// first, then those nearest the team.
fn visible_main(topo: &TopoMap, centroid: (f64, f64)) -> Vec<(NodeIndex, (f64, f64))> {
    let with_ghost: std::collections::HashSet<NodeIndex> = topo.ghosts().map(|(_, g)| g.parent).collect();
    let mut main: Vec<(NodeIndex, (f64, f64))> = topo.main_nodes().map(|(i, m)| (i, m.pos_m)).collect();
    if main.len() > MAX_MAIN_NODES {
        main.sort_by(|a, b| {
            let key = |n: &(NodeIndex, (f64, f64))| (!with_ghost.contains(&n.0), (n.1.0 - centroid.0).hypot(n.1.1 - centroid.1));
            key(a).partial_cmp(&key(b)).unwrap_or(std::cmp::Ordering::Equal)
        });
        main.truncate(MAX_MAIN_NODES);
        main.sort_by_key(|n| n.0);
    }
    main
}

/// The HTP's observation of a decision, with the goals behind its ghost list; `None` when the
/// map has no ghost nodes (nothing to choose).
pub fn observe(topo: &TopoMap, history: &History, ctx: &mut PlanContext<'_>, episode: EpisodeProgress) -> Option<(HtpObservation, Candidates)> {
    let n = ctx.n_agents();
    let agents_m: Vec<(f64, f64)> = ctx.poses.iter().map(|p| (p.x_m, p.y_m)).collect();
    let centroid = (
        agents_m.iter().map(|p| p.0).sum::<f64>() / n.max(1) as f64,
        agents_m.iter().map(|p| p.1).sum::<f64>() / n.max(1) as f64,
    );
    let main = visible_main(topo, centroid);
    let slot: std::collections::HashMap<NodeIndex, u32> = main.iter().enumerate().map(|(i, m)| (m.0, i as u32)).collect();
    let mut ghosts_m = Vec::new();
    let mut parents_m = Vec::new();
    let mut ghost_parent = Vec::new();
    for (_, g) in topo.ghosts() {
        if let Some(&p) = slot.get(&g.parent) {
            ghosts_m.push(g.pos_m);
            parents_m.push(main[p as usize].1);
            ghost_parent.push(p);
        }
    }
    if ghosts_m.is_empty() {
        return None;
    }
    let merged = ctx.maps.merged();
    let disc: Vec<(i32, i32)> = disc_offsets(UNKNOWN_RADIUS_M / CELL_SIZE_M)
        .into_iter()
        .filter(|(dr, dc)| dr % UNKNOWN_SAMPLE_STRIDE == 0 && dc % UNKNOWN_SAMPLE_STRIDE == 0)
        .collect();
    let feature = |p: (f64, f64), history: bool, unknown: f32| -> NodeFeatures {
        let (s1, s2) = if history { (1.0, 0.0) } else { (0.0, 1.0) };
        [((p.0 - centroid.0) / POSITION_SCALE_M) as f32, ((p.1 - centroid.1) / POSITION_SCALE_M) as f32, s1, s2, unknown]
    };
    let current = |points: &[(f64, f64)]| -> Vec<NodeFeatures> {
        points.iter().map(|&p| feature(p, false, unknown_fraction(merged, &disc, p))).collect()
    };
    let past = |q: &VecDeque<(f64, f64)>| -> Vec<NodeFeatures> { q.iter().map(|&p| feature(p, true, 0.0)).collect() };
    let main_m: Vec<(f64, f64)> = main.iter().map(|m| m.1).collect();
    let mut observation = HtpObservation {
        agents: current(&agents_m),
        main: current(&main_m),
        ghosts: current(&ghosts_m),
        ghost_parent,
        agent_history: past(&history.agents),
        main_history: past(&history.main),
        ghost_history: past(&history.ghosts),
        agent_main_distance: Vec::with_capacity(n * main_m.len()),
        agent_ghost_distance: Vec::with_capacity(n * ghosts_m.len()),
        globals: [0.0; GLOBAL_FEATURES],
    };
    let normalise = |d: Option<f32>| d.map_or(UNREACHABLE_DISTANCE, |d| (f64::from(d) * CELL_SIZE_M / DISTANCE_SCALE_M) as f32);
    for a in 0..n {
        let field = ctx.field_through_unknown(a);
        let at = |p: &(f64, f64)| normalise(field.get(Cell::from_metres(p.0, p.1)));
        observation.agent_main_distance.extend(main_m.iter().map(at));
        observation.agent_ghost_distance.extend(ghosts_m.iter().map(at));
    }
    observation.globals = [
        episode.coverage as f32,
        episode.progress as f32,
        n as f32 / MAX_AGENTS as f32,
        ghosts_m.len() as f32 / 100.0,
    ];
    Some((observation, Candidates { ghosts_m, parents_m }))
}
