//! Building an [`HtpObservation`] from the team's topological map, the merged metric map and
//! FMM fields, and the [`History`] of past decisions behind the history graphs; for the NCM
//! baseline, from the merged map's frontier clusters instead ([`observe_frontiers`]); for the
//! ANS-Merge and MAANS baselines, from map images and a goal grid ([`observe_map`]).

use crate::config::Architecture;
use crate::map_image::{GlobalFrame, MergedView, map_images};
use crate::observation::{
    CriticGlobal, DISTANCE_SCALE_M, GLOBAL_FEATURES, HISTORY_STEPS, HtpObservation, MAX_AGENTS, MAX_MAIN_NODES, NodeFeatures, POSITION_SCALE_M,
    UNKNOWN_RADIUS_M, UNREACHABLE_DISTANCE, UNSEEN_AREA_SCALE_M2, WIDE_UNKNOWN_RADIUS_M, feature_scale,
};
use mantm_common::grid::{CELL_SIZE_M, Cell, disc_offsets};
use mantm_common::mapping::OccupancyMap;
use mantm_common::planners::PlanContext;
use mantm_common::topo::TopoMap;
use petgraph::stable_graph::NodeIndex;
use std::collections::VecDeque;
use std::sync::LazyLock;

/// Every this many cells of the feature disc is sampled (the fraction needs no more).
const UNKNOWN_SAMPLE_STRIDE: i32 = 3;
/// Every this many cells of the wide feature disc is sampled: about as many samples as the
/// narrow disc's.
const WIDE_UNKNOWN_SAMPLE_STRIDE: i32 = 8;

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
    /// Explorable area not yet seen by the team, m².
    pub unseen_m2: f64,
    /// What the critic's last global holds.
    pub critic_global: CriticGlobal,
}

/// What an HTP-style planner keeps of an episode: the team's topological map (created at the
/// first step; never for NCM, ANS-Merge and MAANS, which plan on frontiers and map images), the decision history, and the step and
/// progress of the last env step seen.
#[derive(Debug, Default)]
pub struct EpisodeView {
    architecture: Architecture,
    topo: Option<TopoMap>,
    history: History,
    episode: Option<EpisodeProgress>,
    step: u32,
    critic_global: CriticGlobal,
}

impl EpisodeView {
    /// The view `architecture`'s observations are built from.
    pub fn new(architecture: Architecture) -> Self {
        Self { architecture, ..Self::default() }
    }

    /// The view with the critic's last global set to `critic_global`.
    pub fn with_critic_global(self, critic_global: CriticGlobal) -> Self {
        Self { critic_global, ..self }
    }

    /// Follows one env step: every agent's pose into the map, and the episode's progress.
    pub fn follow(&mut self, env: &mantm_common::sim::Env) {
        if self.architecture == Architecture::Htp {
            self.topo.get_or_insert_with(|| TopoMap::new(env.agents().len())).observe_team(env);
        }
        self.step = env.tracker().step();
        self.episode = Some(EpisodeProgress {
            coverage: env.tracker().coverage(),
            progress: f64::from(self.step) / f64::from(env.config().horizon.max(1)),
            unseen_m2: env.tracker().unseen_area_m2(),
            critic_global: self.critic_global,
        });
    }

    /// Prunes the ghosts on the merged map and builds the decision's observation; `None` before
    /// the first step or when no ghost (NCM: frontier) is left.
    pub fn observe(&mut self, ctx: &mut PlanContext<'_>) -> Option<(HtpObservation, Candidates)> {
        match self.architecture {
            Architecture::Ncm => return observe_frontiers(ctx, self.episode?),
            Architecture::AnsMerge | Architecture::Maans => return observe_map(ctx, self.episode?),
            Architecture::Htp => {}
        }
        let topo = self.topo.as_mut()?;
        let maps = ctx.maps;
        topo.prune_ghosts(maps.merged(), ctx.frontiers());
        observe(topo, &self.history, ctx, self.episode?)
    }

    /// Records agent `a`'s choice of ghost `j` in the history (the HTP's memory; NCM keeps
    /// none) and returns its goal cell.
    pub fn commit(&mut self, ctx: &PlanContext<'_>, candidates: &Candidates, a: usize, j: usize) -> Cell {
        let here = (ctx.poses[a].x_m, ctx.poses[a].y_m);
        let g = candidates.ghosts_m[j];
        if self.architecture == Architecture::Htp {
            self.history.push(here, candidates.parents_m[j], g, ctx.n_agents());
        }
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
/// line of sight (what a visit there could still reveal); 0 for an empty disc.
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

/// What every observation measures nodes against: the team's centroid, the wide unexplored
/// fraction's disc where the network reads it, and the factor on the position and distance
/// scales.
struct Frame {
    agents_m: Vec<(f64, f64)>,
    centroid: (f64, f64),
    /// The wide fraction's disc; empty (the feature 0) for the networks that do not read it.
    wide_disc: &'static [(i32, i32)],
    scale: f64,
}

/// The offsets of a disc of `radius_m`, every `stride` cells.
fn sampled_disc(radius_m: f64, stride: i32) -> Vec<(i32, i32)> {
    disc_offsets(radius_m / CELL_SIZE_M).into_iter().filter(|(dr, dc)| dr % stride == 0 && dc % stride == 0).collect()
}

/// The narrow unexplored fraction's sampled disc, built once (every observation reads it).
static NARROW_DISC: LazyLock<Vec<(i32, i32)>> = LazyLock::new(|| sampled_disc(UNKNOWN_RADIUS_M, UNKNOWN_SAMPLE_STRIDE));
/// The wide unexplored fraction's sampled disc, built once (every HTP observation reads it).
static WIDE_DISC: LazyLock<Vec<(i32, i32)>> = LazyLock::new(|| sampled_disc(WIDE_UNKNOWN_RADIUS_M, WIDE_UNKNOWN_SAMPLE_STRIDE));

impl Frame {
    /// The frame of `ctx` with the fixed scales and no wide fraction (NCM's, ANS-Merge's and
    /// MAANS's, whose shipped files were trained so).
    fn new(ctx: &PlanContext<'_>) -> Self {
        Self::scaled(ctx, 1.0, &[])
    }

    /// The HTP's frame: scales grown with the team's explored area ([`feature_scale`]), and
    /// the wide unexplored fraction.
    fn explored(ctx: &PlanContext<'_>) -> Self {
        Self::scaled(ctx, feature_scale(ctx.maps.merged().explored_area_m2()), &WIDE_DISC)
    }

    fn scaled(ctx: &PlanContext<'_>, scale: f64, wide_disc: &'static [(i32, i32)]) -> Self {
        let agents_m: Vec<(f64, f64)> = ctx.poses.iter().map(|p| (p.x_m, p.y_m)).collect();
        let n = agents_m.len().max(1) as f64;
        let centroid = (agents_m.iter().map(|p| p.0).sum::<f64>() / n, agents_m.iter().map(|p| p.1).sum::<f64>() / n);
        Self { agents_m, centroid, wide_disc, scale }
    }

    /// A node at `p`; `unknown` holds its narrow and wide unexplored fractions (0 for history).
    fn feature(&self, p: (f64, f64), history: bool, unknown: [f32; 2]) -> NodeFeatures {
        let (s1, s2) = if history { (1.0, 0.0) } else { (0.0, 1.0) };
        let scale_m = POSITION_SCALE_M * self.scale;
        [((p.0 - self.centroid.0) / scale_m) as f32, ((p.1 - self.centroid.1) / scale_m) as f32, s1, s2, unknown[0], unknown[1]]
    }

    /// Current-graph nodes at `points`, with their unexplored fractions on `merged`.
    fn current(&self, merged: &OccupancyMap, points: &[(f64, f64)]) -> Vec<NodeFeatures> {
        points.iter().map(|&p| self.feature(p, false, [unknown_fraction(merged, &NARROW_DISC, p), unknown_fraction(merged, self.wide_disc, p)])).collect()
    }
}

/// Normalised FMM distances from every agent (through unknown space) to each of `points`,
/// row-major agents × points, one call per agent for each list in `lists`, on `frame`'s scale.
fn distances<const L: usize>(ctx: &mut PlanContext<'_>, frame: &Frame, lists: [&[(f64, f64)]; L]) -> [Vec<f32>; L] {
    let scale_m = DISTANCE_SCALE_M * frame.scale;
    let normalise = |d: Option<f32>| d.map_or(UNREACHABLE_DISTANCE, |d| (f64::from(d) * CELL_SIZE_M / scale_m) as f32);
    let n = ctx.n_agents();
    let mut out: [Vec<f32>; L] = std::array::from_fn(|i| Vec::with_capacity(n * lists[i].len()));
    for a in 0..n {
        let field = ctx.field_through_unknown(a);
        for (o, points) in out.iter_mut().zip(lists) {
            o.extend(points.iter().map(|p| normalise(field.get(Cell::from_metres(p.0, p.1)))));
        }
    }
    out
}

/// The critic's globals: merged coverage, episode progress, team size, and the candidate count
/// or the unseen area ([`CriticGlobal`]).
fn globals(episode: EpisodeProgress, agents: usize, candidates: usize) -> [f32; GLOBAL_FEATURES] {
    let last = match episode.critic_global {
        CriticGlobal::Candidates => candidates as f64 / 100.0,
        CriticGlobal::UnseenArea => episode.unseen_m2 / UNSEEN_AREA_SCALE_M2,
    };
    [episode.coverage as f32, episode.progress as f32, agents as f32 / MAX_AGENTS as f32, last as f32]
}

/// The HTP's observation of a decision, with the goals behind its ghost list; `None` when the
/// map has no ghost nodes (nothing to choose).
pub fn observe(topo: &TopoMap, history: &History, ctx: &mut PlanContext<'_>, episode: EpisodeProgress) -> Option<(HtpObservation, Candidates)> {
    let frame = Frame::explored(ctx);
    let main = visible_main(topo, frame.centroid);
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
    let past = |q: &VecDeque<(f64, f64)>| -> Vec<NodeFeatures> { q.iter().map(|&p| frame.feature(p, true, [0.0; 2])).collect() };
    let main_m: Vec<(f64, f64)> = main.iter().map(|m| m.1).collect();
    let (agents, main, ghosts) = (frame.current(merged, &frame.agents_m), frame.current(merged, &main_m), frame.current(merged, &ghosts_m));
    let [agent_main_distance, agent_ghost_distance] = distances(ctx, &frame, [&main_m, &ghosts_m]);
    let observation = HtpObservation {
        agents,
        main,
        ghosts,
        ghost_parent,
        agent_history: past(&history.agents),
        main_history: past(&history.main),
        ghost_history: past(&history.ghosts),
        agent_main_distance,
        agent_ghost_distance,
        globals: globals(episode, frame.agents_m.len(), ghosts_m.len()),
        maps: Vec::new(),
    };
    Some((observation, Candidates { ghosts_m, parents_m }))
}

/// An observation with no history whose candidates are also its main nodes, each its own
/// parent (NCM's, ANS-Merge's and MAANS's), so the shared graph critic relates agents to them.
fn flat_observation(agents: Vec<NodeFeatures>, nodes: Vec<NodeFeatures>, agent_distance: Vec<f32>, globals: [f32; GLOBAL_FEATURES], maps: Vec<u8>) -> HtpObservation {
    HtpObservation {
        agents,
        main: nodes.clone(),
        ghost_parent: (0..nodes.len() as u32).collect(),
        ghosts: nodes,
        agent_history: Vec::new(),
        main_history: Vec::new(),
        ghost_history: Vec::new(),
        agent_main_distance: agent_distance.clone(),
        agent_ghost_distance: agent_distance,
        globals,
        maps,
    }
}

/// NCM's observation of a decision: the merged map's frontier clusters of at least
/// [`MIN_CLUSTER_CELLS`](mantm_common::frontier::MIN_CLUSTER_CELLS) cells, each a node at its
/// centre cell (the member nearest its centroid) with the HTP's node features, stand where the
/// ghosts stand, so an action is a frontier. At most [`MAX_MAIN_NODES`] of them, those nearest
/// the team's centroid. The main nodes are the same frontiers, each its own parent, so the
/// shared graph critic relates agents to the frontier graph. No history: NCM has no memory.
/// `None` when the map has no frontier left.
pub fn observe_frontiers(ctx: &mut PlanContext<'_>, episode: EpisodeProgress) -> Option<(HtpObservation, Candidates)> {
    let frame = Frame::new(ctx);
    let mut frontiers_m: Vec<(f64, f64)> = ctx.frontiers().iter().map(|c| c.centre.centre_m()).collect();
    if frontiers_m.is_empty() {
        return None;
    }
    if frontiers_m.len() > MAX_MAIN_NODES {
        let away = |p: &(f64, f64)| (p.0 - frame.centroid.0).hypot(p.1 - frame.centroid.1);
        frontiers_m.sort_by(|a, b| away(a).total_cmp(&away(b)));
        frontiers_m.truncate(MAX_MAIN_NODES);
    }
    let nodes = frame.current(ctx.maps.merged(), &frontiers_m);
    let agents = frame.current(ctx.maps.merged(), &frame.agents_m);
    let [agent_ghost_distance] = distances(ctx, &frame, [&frontiers_m]);
    let observation = flat_observation(agents, nodes, agent_ghost_distance, globals(episode, frame.agents_m.len(), frontiers_m.len()), Vec::new());
    Some((observation, Candidates { ghosts_m: frontiers_m.clone(), parents_m: frontiers_m }))
}

/// An observation that is not shaped as a network's planner builds them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("an observation {what} does not fit the {network} network")]
pub struct NetworkMismatch {
    /// What the observation holds or lacks.
    pub what: &'static str,
    /// The network it was given to.
    pub network: &'static str,
}

/// Checks that `o` is shaped as `architecture`'s observations are: ANS-Merge's and MAANS's hold
/// a map image per agent and one candidate per goal region, the graph networks' no map images. A
/// learner checks what actors send with it, so it never trains one network on another's inputs
/// (the HTP's and NCM's observations share one shape and are not told apart).
pub fn fits(architecture: Architecture, o: &HtpObservation) -> Result<(), NetworkMismatch> {
    let what = match architecture {
        Architecture::AnsMerge | Architecture::Maans if o.maps.is_empty() => Some("without map images"),
        Architecture::AnsMerge | Architecture::Maans if o.n_ghosts() != crate::observation::GOAL_CELLS => Some("whose candidates are not the goal grid's regions"),
        Architecture::Htp | Architecture::Ncm if !o.maps.is_empty() => Some("with map images"),
        _ => None,
    };
    what.map_or(Ok(()), |what| Err(NetworkMismatch { what, network: architecture.name() }))
}

/// ANS-Merge's and MAANS's observation of a decision: every agent's map image ([`map_images`]), and
/// the [`GOAL_CELLS`](crate::observation::GOAL_CELLS) regions of the goal grid as the ghosts, in
/// action order. Neural-SLAM's planner heads for its goal cell through unknown space; our FMM local
/// planner takes known cells, so a region's goal is the frontier cluster centre nearest the
/// region's centre (an explored region thus points at the nearest unexplored edge). Each region is
/// a node at its goal with the HTP's node features and FMM distances, and the main nodes are the
/// same, each its own parent, for the shared graph critic. `None` when the map has no frontier
/// left.
pub fn observe_map(ctx: &mut PlanContext<'_>, episode: EpisodeProgress) -> Option<(HtpObservation, Candidates)> {
    let frame = Frame::new(ctx);
    let frontiers: Vec<(f64, f64)> = ctx.frontiers().iter().map(|c| c.centre.centre_m()).collect();
    if frontiers.is_empty() {
        return None;
    }
    let merged = ctx.maps.merged();
    let nearest = |p: (f64, f64)| frontiers.iter().copied().min_by(|a, b| (a.0 - p.0).hypot(a.1 - p.1).total_cmp(&(b.0 - p.0).hypot(b.1 - p.1)));
    let goals_m: Vec<(f64, f64)> = GlobalFrame::of(merged.explored()).region_centres_m().into_iter().filter_map(nearest).collect();
    let trails: Vec<_> = (0..ctx.n_agents()).map(|a| ctx.maps.agent(a).visited()).collect();
    let view = MergedView { obstacle: merged.obstacle(), explored: merged.explored() };
    let frontier_cells: Vec<Cell> = ctx.frontiers().iter().flat_map(|c| c.cells.iter().copied()).collect();
    let maps = map_images(view, &trails, &frame.agents_m, frontier_cells);
    let nodes = frame.current(merged, &goals_m);
    let agents = frame.current(merged, &frame.agents_m);
    let [agent_ghost_distance] = distances(ctx, &frame, [&goals_m]);
    let observation = flat_observation(agents, nodes, agent_ghost_distance, globals(episode, frame.agents_m.len(), frontiers.len()), maps);
    Some((observation, Candidates { ghosts_m: goals_m.clone(), parents_m: goals_m }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::FEATURE_SCALE_SIDE_M;
    use mantm_common::fmm::FmmSolver;
    use mantm_common::floorplan::procedural::office;
    use mantm_common::planners::{Explorer, baseline};
    use mantm_common::policy::ActionPolicy;
    use mantm_common::sim::{Env, EnvConfig, PlanSpace};
    use std::sync::Arc;

    /// The factor is 1 up to a home-sized explored area, then the explored side over
    /// [`FEATURE_SCALE_SIDE_M`].
    #[test]
    fn feature_scales_grow_with_the_explored_side_beyond_a_home() {
        let home_m2 = FEATURE_SCALE_SIDE_M * FEATURE_SCALE_SIDE_M;
        assert_eq!((feature_scale(0.0), feature_scale(home_m2 / 2.0), feature_scale(home_m2)), (1.0, 1.0, 1.0));
        assert!((feature_scale(4.0 * home_m2) - 2.0).abs() < 1e-12);
        assert!(feature_scale(9.0 * home_m2) > feature_scale(4.0 * home_m2));
    }

    /// After 500 steps on an office floor the HTP's observation measures positions and FMM
    /// distances on the scale grown with the explored area, and NCM's on the fixed scales; only
    /// the HTP's carries the wide unexplored fraction.
    #[test]
    fn the_htp_sees_a_large_floor_on_its_explored_scale() {
        let space = Arc::new(PlanSpace::new(office(0).expect("plan")).expect("space"));
        let mut env = Env::new(space, EnvConfig { n_agents: 3, horizon: 600, ..EnvConfig::default() }, 1).expect("env");
        let mut explorer = Explorer::new(baseline("nearest", 1).expect("planner"));
        let (mut htp, mut ncm) = (EpisodeView::new(Architecture::Htp), EpisodeView::new(Architecture::Ncm));
        for _ in 0..500 {
            let actions = explorer.act(&env);
            env.step(&actions).expect("step");
            htp.follow(&env);
            ncm.follow(&env);
        }
        let poses: Vec<_> = env.agents().iter().map(|a| a.estimated_pose).collect();
        let centroid = (poses.iter().map(|p| p.x_m).sum::<f64>() / 3.0, poses.iter().map(|p| p.y_m).sum::<f64>() / 3.0);
        let scale = feature_scale(env.maps().merged().explored_area_m2());
        assert!(scale > 1.5, "an office floor explored beyond a home ({scale})");
        let previous = vec![None; 3];
        let mut solver = FmmSolver::new();
        let mut ctx = PlanContext::new(env.maps(), poses.clone(), &previous, &mut solver);
        let (seen_by_htp, ghosts) = htp.observe(&mut ctx).expect("ghosts");
        let (seen_by_ncm, _) = ncm.observe(&mut ctx).expect("frontiers");
        for ((h, n), p) in seen_by_htp.agents.iter().zip(&seen_by_ncm.agents).zip(&poses) {
            let dx_m = p.x_m - centroid.0;
            assert!((f64::from(h[0]) - dx_m / (POSITION_SCALE_M * scale)).abs() < 1e-5, "{h:?} at {dx_m} m");
            assert!((f64::from(n[0]) - dx_m / POSITION_SCALE_M).abs() < 1e-5, "{n:?} at {dx_m} m");
        }
        // The wide unexplored fraction is the HTP's alone; ghosts stand where unknown space is.
        assert!(seen_by_ncm.agents.iter().chain(&seen_by_ncm.ghosts).all(|n| n[5] == 0.0), "NCM has no wide fraction");
        assert!(seen_by_htp.ghosts.iter().all(|n| (0.0..=1.0).contains(&n[5])));
        assert!(seen_by_htp.ghosts.iter().any(|n| n[5] > 0.0), "some ghost opens onto unknown space");
        assert!(seen_by_htp.agent_history.iter().all(|n| n[4] == 0.0 && n[5] == 0.0), "history nodes carry no fraction");
        let field = ctx.field_through_unknown(0);
        let reachable: Vec<(f32, f32)> = ghosts.ghosts_m.iter().zip(&seen_by_htp.agent_ghost_distance).filter_map(|(g, &seen)| Some((field.get(Cell::from_metres(g.0, g.1))?, seen))).collect();
        assert!(!reachable.is_empty(), "agent 0 reaches a ghost");
        for (d_cells, seen) in reachable {
            let expected = f64::from(d_cells) * CELL_SIZE_M / (DISTANCE_SCALE_M * scale);
            assert!((f64::from(seen) - expected).abs() < 1e-4, "distance {seen} against {expected}");
        }
    }

    /// The critic's last global is the ghost count ÷ 100 by default, and with
    /// [`CriticGlobal::UnseenArea`] the explorable area the team has not seen, which shrinks as
    /// it explores; the other globals and the actor's inputs are the same either way.
    #[test]
    fn the_critic_reads_the_unseen_area_when_asked() {
        let space = Arc::new(PlanSpace::new(office(1).expect("plan")).expect("space"));
        let mut env = Env::new(space, EnvConfig { n_agents: 2, horizon: 300, ..EnvConfig::default() }, 2).expect("env");
        let mut explorer = Explorer::new(baseline("nearest", 2).expect("planner"));
        let mut count = EpisodeView::new(Architecture::Htp);
        let mut area = EpisodeView::new(Architecture::Htp).with_critic_global(CriticGlobal::UnseenArea);
        let mut unseen = Vec::new();
        for step in 0..120 {
            let actions = explorer.act(&env);
            env.step(&actions).expect("step");
            count.follow(&env);
            area.follow(&env);
            if step % 40 == 39 {
                let poses: Vec<_> = env.agents().iter().map(|a| a.estimated_pose).collect();
                let previous = vec![None; 2];
                let mut solver = FmmSolver::new();
                let mut ctx = PlanContext::new(env.maps(), poses, &previous, &mut solver);
                let (by_count, ghosts) = count.observe(&mut ctx).expect("ghosts");
                let (by_area, _) = area.observe(&mut ctx).expect("ghosts");
                let tracker = env.tracker();
                let unseen_m2 = (tracker.explorable_count() - tracker.union_count()) as f64 * CELL_SIZE_M * CELL_SIZE_M;
                assert!((f64::from(by_count.globals[3]) - ghosts.ghosts_m.len() as f64 / 100.0).abs() < 1e-6, "{:?}", by_count.globals);
                assert!((f64::from(by_area.globals[3]) - unseen_m2 / UNSEEN_AREA_SCALE_M2).abs() < 1e-4, "{:?} against {unseen_m2} m²", by_area.globals);
                assert_eq!((by_count.globals[..3].to_vec(), &by_count.ghosts, &by_count.agent_ghost_distance), (by_area.globals[..3].to_vec(), &by_area.ghosts, &by_area.agent_ghost_distance));
                unseen.push(by_area.globals[3]);
            }
        }
        assert!(unseen[0] > 0.0 && unseen.windows(2).all(|w| w[1] < w[0]), "the unseen area shrinks: {unseen:?}");
    }
}
