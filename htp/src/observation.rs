//! [`HtpObservation`]: what the HTP sees at one global step of one episode, as plain vectors
//! (the wire format of actors and the input of [`HtpBatch`](crate::HtpBatch)).
//!
//! Every node is [`NODE_FEATURES`] numbers: position relative to the team's centroid divided by
//! [`POSITION_SCALE_M`] (on floors larger than a home, times [`feature_scale`]), the paper's
//! two-bit semantic label ((0, 1) current, (1, 0) history), and the unexplored fraction of the
//! merged map within [`UNKNOWN_RADIUS_M`] of the node, counting only unknown cells in the node's
//! line of sight. The paper uses absolute grid positions in [0, map size]; positions relative to
//! the team generalise across plans of any size and origin, so we use those. The unexplored
//! fraction is our addition: the paper's nodes carry no sign of how much is left to see near them,
//! which our depth-only agents cannot learn from images. It leaves out unknown cells behind known
//! obstacles (the inside of a wall, a desk, the outside of the building), which no visit would
//! reveal: counted, they made cluttered real buildings look unexplored for good
//! (`models/README.md`). The sixth number is the same fraction within the wider
//! [`WIDE_UNKNOWN_RADIUS_M`], a room's reach: how much a ghost opens onto, not only what its
//! own visit reveals (HTP files from before it read the first five, [`LEGACY_NODE_FEATURES`]).

use serde::{Deserialize, Serialize};

/// Numbers per node.
pub const NODE_FEATURES: usize = 6;
/// Numbers per node that files written before the wide unexplored fraction read (the NCM,
/// ANS-Merge and MAANS files, and HTP files without `node_features` in their config).
pub const LEGACY_NODE_FEATURES: usize = 5;
/// Numbers in the critic's global vector (see [`HtpObservation::globals`]).
pub const GLOBAL_FEATURES: usize = 4;
/// The critic's unseen area is m² divided by this.
pub const UNSEEN_AREA_SCALE_M2: f64 = 100.0;

/// What the last of the critic's globals holds. The returns of a team are mostly the area it
/// has still to see (0.02 per m²), which the merged coverage alone leaves to the plan's size;
/// that area is privileged as the coverage is, and only the critic reads it. Config files name
/// it as `critic_global: unseen_area`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticGlobal {
    /// The candidate (ghost or frontier) count ÷ 100: what the shipped NCM, ANS-Merge and
    /// MAANS files' critics were trained with, kept as the default so their recipes still
    /// make them.
    #[default]
    Candidates,
    /// The explorable area the team has not seen, m² ÷ [`UNSEEN_AREA_SCALE_M2`]: the HTP
    /// recipe's MAPPO stage (`models/htp-finetune.yaml`; models/README.md, session 45).
    UnseenArea,
}

mantm_common::cli_names!(CriticGlobal, "critic global", [Candidates => "candidates", UnseenArea => "unseen_area"]);

/// Positions are metres from the team centroid divided by this (times [`feature_scale`]).
pub const POSITION_SCALE_M: f64 = 20.0;
/// FMM distances are metres divided by this (official: 300 cells = 15 m), times
/// [`feature_scale`].
pub const DISTANCE_SCALE_M: f64 = 15.0;
/// Side of the explored area (its square root) up to which the HTP's position and distance
/// scales stay fixed; beyond it they grow with the explored side ([`feature_scale`]).
pub const FEATURE_SCALE_SIDE_M: f64 = 8.0;

/// The factor on [`POSITION_SCALE_M`] and [`DISTANCE_SCALE_M`] in the HTP's observation once
/// the team has explored `explored_m2`: 1 up to [`FEATURE_SCALE_SIDE_M`]², then the explored
/// side over it. On large floors it keeps positions and distances in the range the homes of
/// training gave (and reachable ghosts nearer than [`UNREACHABLE_DISTANCE`]); the paper's
/// fixed 15 m is the official code's choice for its homes (`models/README.md`, "Feature scales
/// that grow with the explored area").
pub fn feature_scale(explored_m2: f64) -> f64 {
    (explored_m2.max(0.0).sqrt() / FEATURE_SCALE_SIDE_M).max(1.0)
}
/// Normalised distance given to targets the FMM cannot reach.
pub const UNREACHABLE_DISTANCE: f32 = 3.0;
/// Radius of the unexplored-fraction feature (unknown cells in line of sight), metres.
pub const UNKNOWN_RADIUS_M: f64 = 1.5;
/// Radius of the wide unexplored fraction (the sixth node feature), metres: about a room.
pub const WIDE_UNKNOWN_RADIUS_M: f64 = 4.0;
/// Past global steps kept in the history graphs (official 20 per agent).
pub const HISTORY_STEPS: usize = 20;
/// Most main nodes in one observation (official `graph_memory_size` 100).
pub const MAX_MAIN_NODES: usize = 100;
/// Most agents in one observation.
pub const MAX_AGENTS: usize = 8;

/// Channels of each agent's map image (ANS-Merge's and MAANS's input; see
/// [`observe_map`](crate::features::observe_map)).
pub const MAP_CHANNELS: usize = 8;
/// Side of every map channel, in map-image pixels.
pub const MAP_SIDE: usize = 32;
/// Numbers in one agent's map image, `[channel, row, col]` row-major.
pub const MAP_VALUES: usize = MAP_CHANNELS * MAP_SIDE * MAP_SIDE;
/// Side of the map networks' goal grid over the global map: their actions are the
/// `GOAL_GRID_SIDE²` regions, row-major.
pub const GOAL_GRID_SIDE: usize = 8;
/// ANS-Merge's and MAANS's actions per agent (their observation's ghost count).
pub const GOAL_CELLS: usize = GOAL_GRID_SIDE * GOAL_GRID_SIDE;

/// One node's features.
pub type NodeFeatures = [f32; NODE_FEATURES];

/// The HTP's input for one decision of one episode, for all its agents at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HtpObservation {
    /// Current agent nodes.
    pub agents: Vec<NodeFeatures>,
    /// Main nodes.
    pub main: Vec<NodeFeatures>,
    /// Ghost nodes (the candidate goals; an action is an index into this list).
    pub ghosts: Vec<NodeFeatures>,
    /// Index into `main` of each ghost's main node.
    pub ghost_parent: Vec<u32>,
    /// Agent positions at past global steps.
    pub agent_history: Vec<NodeFeatures>,
    /// Main nodes of past goals.
    pub main_history: Vec<NodeFeatures>,
    /// Past goals (ghost nodes).
    pub ghost_history: Vec<NodeFeatures>,
    /// Normalised FMM distance from each agent to each main node, row-major agents × main.
    pub agent_main_distance: Vec<f32>,
    /// Normalised FMM distance from each agent to each ghost, row-major agents × ghosts.
    pub agent_ghost_distance: Vec<f32>,
    /// Critic-only globals: merged coverage, episode progress, agent count ÷ [`MAX_AGENTS`],
    /// and by [`CriticGlobal`] the ghost count ÷ 100 or the unseen explorable area.
    pub globals: [f32; GLOBAL_FEATURES],
    /// ANS-Merge's and MAANS's map images, agents × [`MAP_VALUES`], each number 0..=255 standing for
    /// 0..1 (a quarter of f32's size on the wire and in the learner's buffers); empty for the
    /// graph networks.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub maps: Vec<u8>,
}

/// Why an observation is not usable.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum ObservationError {
    /// No agents, or more than [`MAX_AGENTS`].
    #[error("observation has {0} agents (1..={MAX_AGENTS} allowed)")]
    Agents(usize),
    /// No ghost nodes: there is nothing to choose.
    #[error("observation has no ghost nodes")]
    NoGhosts,
    /// Too many main nodes.
    #[error("observation has {0} main nodes (at most {MAX_MAIN_NODES})")]
    MainNodes(usize),
    /// A list's length does not match the graph sizes.
    #[error("`{field}` has {got} entries, expected {expected}")]
    Length {
        /// Field name.
        field: &'static str,
        /// Entries present.
        got: usize,
        /// Entries expected.
        expected: usize,
    },
    /// A ghost's parent index is out of range.
    #[error("ghost {ghost} has parent {parent}, but there are {main} main nodes")]
    Parent {
        /// Ghost index.
        ghost: usize,
        /// Its parent index.
        parent: u32,
        /// Main nodes present.
        main: usize,
    },
    /// NaN or infinity.
    #[error("`{field}` holds a non-finite number at index {index}")]
    NonFinite {
        /// Field name.
        field: &'static str,
        /// Flat index of the bad number.
        index: usize,
    },
    /// Too many history nodes.
    #[error("`{field}` has {got} nodes, at most {max}")]
    History {
        /// Field name.
        field: &'static str,
        /// Nodes present.
        got: usize,
        /// Allowed.
        max: usize,
    },
}

fn check_finite<'a>(field: &'static str, values: impl IntoIterator<Item = &'a f32>) -> Result<(), ObservationError> {
    match values.into_iter().position(|v| !v.is_finite()) {
        Some(index) => Err(ObservationError::NonFinite { field, index }),
        None => Ok(()),
    }
}

impl HtpObservation {
    /// Number of agents.
    pub fn n_agents(&self) -> usize {
        self.agents.len()
    }

    /// Number of candidate ghosts (the size of each agent's action space).
    pub fn n_ghosts(&self) -> usize {
        self.ghosts.len()
    }

    /// Checks sizes, indices and finiteness, so a batch built from it cannot fail.
    pub fn validate(&self) -> Result<(), ObservationError> {
        let (a, m, g) = (self.agents.len(), self.main.len(), self.ghosts.len());
        if a == 0 || a > MAX_AGENTS {
            return Err(ObservationError::Agents(a));
        }
        if g == 0 {
            return Err(ObservationError::NoGhosts);
        }
        if m == 0 || m > MAX_MAIN_NODES {
            return Err(ObservationError::MainNodes(m));
        }
        let lengths = [
            ("ghost_parent", self.ghost_parent.len(), g),
            ("agent_main_distance", self.agent_main_distance.len(), a * m),
            ("agent_ghost_distance", self.agent_ghost_distance.len(), a * g),
        ];
        for (field, got, expected) in lengths {
            if got != expected {
                return Err(ObservationError::Length { field, got, expected });
            }
        }
        if !self.maps.is_empty() && self.maps.len() != a * MAP_VALUES {
            return Err(ObservationError::Length { field: "maps", got: self.maps.len(), expected: a * MAP_VALUES });
        }
        let max_history = HISTORY_STEPS * MAX_AGENTS;
        for (field, got) in [
            ("agent_history", self.agent_history.len()),
            ("main_history", self.main_history.len()),
            ("ghost_history", self.ghost_history.len()),
        ] {
            if got > max_history {
                return Err(ObservationError::History { field, got, max: max_history });
            }
        }
        if let Some((ghost, &parent)) = self.ghost_parent.iter().enumerate().find(|(_, p)| **p as usize >= m) {
            return Err(ObservationError::Parent { ghost, parent, main: m });
        }
        for (field, nodes) in [
            ("agents", &self.agents),
            ("main", &self.main),
            ("ghosts", &self.ghosts),
            ("agent_history", &self.agent_history),
            ("main_history", &self.main_history),
            ("ghost_history", &self.ghost_history),
        ] {
            check_finite(field, nodes.iter().flatten())?;
        }
        check_finite("agent_main_distance", &self.agent_main_distance)?;
        check_finite("agent_ghost_distance", &self.agent_ghost_distance)?;
        check_finite("globals", &self.globals)
    }
}

/// Sizes of a synthetic observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyntheticSizes {
    /// Agents.
    pub agents: usize,
    /// Main nodes.
    pub main: usize,
    /// Ghosts per main node.
    pub ghosts_per_main: usize,
    /// Past global steps in the history graphs.
    pub history_steps: usize,
}

impl HtpObservation {
    /// A valid observation with random positions and distances of the given sizes, for
    /// benchmarks and load tests; the same seed gives the same observation.
    pub fn synthetic(sizes: SyntheticSizes, seed: u64) -> Self {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let node = |history: bool, rng: &mut rand_chacha::ChaCha8Rng| -> NodeFeatures {
            let (s1, s2) = if history { (1.0, 0.0) } else { (0.0, 1.0) };
            [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), s1, s2, rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)]
        };
        let SyntheticSizes { agents: a, main: m, ghosts_per_main, history_steps } = sizes;
        let g = m * ghosts_per_main;
        let agents = (0..a).map(|_| node(false, &mut rng)).collect();
        let main = (0..m).map(|_| node(false, &mut rng)).collect();
        let ghosts = (0..g).map(|_| node(false, &mut rng)).collect();
        let ghost_parent = (0..g).map(|i| (i / ghosts_per_main.max(1)) as u32).collect();
        let h = history_steps * a;
        let agent_history = (0..h).map(|_| node(true, &mut rng)).collect();
        let main_history = (0..h).map(|_| node(true, &mut rng)).collect();
        let ghost_history = (0..h).map(|_| node(true, &mut rng)).collect();
        let agent_main_distance = (0..a * m).map(|_| rng.random_range(0.0..2.0)).collect();
        let agent_ghost_distance = (0..a * g).map(|_| rng.random_range(0.0..2.0)).collect();
        Self {
            agents,
            main,
            ghosts,
            ghost_parent,
            agent_history,
            main_history,
            ghost_history,
            agent_main_distance,
            agent_ghost_distance,
            globals: [rng.random_range(0.0..1.0), rng.random_range(0.0..1.0), a as f32 / MAX_AGENTS as f32, g as f32 / 100.0],
            maps: Vec::new(),
        }
    }
}
