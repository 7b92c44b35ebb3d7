//! One multi-agent exploration episode: true and estimated poses, per-agent and merged maps, and
//! ground-truth metrics, advanced one env step at a time. Reproducible from its seed.

use super::motion::{Action, commanded_motion, execute};
use super::noise::{ActionModels, NoiseConfig, OdometryNoise, actuation_models, sensor_models};
use crate::sensor::{DepthScan, Fan, SensorConfig, cast};
use super::spawn::spawn;
use super::SimError;
use crate::floorplan::FloorPlan;
use crate::geometry::{Pose2, RelativeMotion};
use crate::grid::Grid;
use crate::mapping::TeamMaps;
use crate::metrics::{CoverageTracker, EpisodeMetrics, MAX_AGENTS};
use crate::space::{agent_radius_cells, clearance_cells, explorable, navigable};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, LazyLock};

/// Default episode length for middle-size plans, env steps (the paper's Gibson middle horizon).
pub const MIDDLE_HORIZON_STEPS: u32 = 300;
/// Default episode length for large plans, env steps (the paper's Gibson large horizon).
pub const LARGE_HORIZON_STEPS: u32 = 600;
/// Plans with at least this much free area count as large for the default horizon, m². The
/// paper does not state its middle/large split; this keeps HouseExpo's 100–200 m² bucket middle.
pub const LARGE_PLAN_AREA_M2: f64 = 200.0;
/// Default largest geodesic distance between any two spawned agents, metres (paper: 2 m).
pub const SPAWN_MAX_PAIR_M: f64 = 2.0;

static ACTUATION: LazyLock<ActionModels> = LazyLock::new(actuation_models);
static ODOMETRY: LazyLock<ActionModels> = LazyLock::new(sensor_models);

/// The horizon the paper uses for a plan of this size (300 middle, 600 large).
pub fn default_horizon(plan: &FloorPlan) -> u32 {
    if plan.free_area_m2() >= LARGE_PLAN_AREA_M2 {
        LARGE_HORIZON_STEPS
    } else {
        MIDDLE_HORIZON_STEPS
    }
}

/// A plan prepared for simulation: the robot's configuration space and the cells agents may
/// spawn on (the largest navigable component). Shared by every episode on the plan.
#[derive(Debug, Clone)]
pub struct PlanSpace {
    plan: FloorPlan,
    navigable: Grid<bool>,
    spawn_cells: Vec<usize>,
    explorable: Grid<bool>,
    clearance: Grid<f32>,
}

impl PlanSpace {
    /// Prepares a plan; fails when no cell has room for the robot.
    pub fn new(plan: FloorPlan) -> Result<Self, SimError> {
        let navigable = navigable(plan.free(), agent_radius_cells());
        let (labels, sizes) = navigable.components();
        let Some((best, _)) = sizes.iter().enumerate().max_by_key(|&(i, s)| (*s, std::cmp::Reverse(i))) else {
            return Err(SimError::NoExplorableArea(plan.name().to_string()));
        };
        let id = best as u32 + 1;
        let spawn_cells: Vec<usize> = labels
            .as_slice()
            .iter()
            .enumerate()
            .filter_map(|(i, &l)| (l == id).then_some(i))
            .collect();
        let explorable = explorable(plan.free(), &navigable, navigable.cell_at(spawn_cells[0]), agent_radius_cells());
        let clearance = clearance_cells(plan.free());
        Ok(Self {
            plan,
            navigable,
            spawn_cells,
            explorable,
            clearance,
        })
    }

    /// The floor plan.
    pub fn plan(&self) -> &FloorPlan {
        &self.plan
    }

    /// Cells where the robot's centre fits.
    pub fn navigable(&self) -> &Grid<bool> {
        &self.navigable
    }

    /// Explorable area of every episode on this plan: agents always spawn in the largest
    /// navigable component, so it is computed once.
    pub fn explorable(&self) -> &Grid<bool> {
        &self.explorable
    }
}

/// Settings of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EnvConfig {
    /// Number of agents, 1..=8 (default 3).
    pub n_agents: usize,
    /// Episode length, env steps (default 300).
    pub horizon: u32,
    /// Depth sensor.
    pub sensor: SensorConfig,
    /// Actuation and odometry noise.
    pub noise: NoiseConfig,
    /// Largest geodesic distance between any two spawned agents, metres (default 2).
    pub spawn_max_pair_m: f64,
}

/// Longest episode an env accepts, env steps.
pub const MAX_HORIZON_STEPS: u32 = 100_000;

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            n_agents: 3,
            horizon: MIDDLE_HORIZON_STEPS,
            sensor: SensorConfig::default(),
            noise: NoiseConfig::default(),
            spawn_max_pair_m: SPAWN_MAX_PAIR_M,
        }
    }
}

impl EnvConfig {
    /// Checks every field; the error says which and why.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.n_agents == 0 || self.n_agents > MAX_AGENTS {
            return Err(SimError::Config(format!("n_agents must be 1..={MAX_AGENTS}, got {}", self.n_agents)));
        }
        if self.horizon == 0 || self.horizon > MAX_HORIZON_STEPS {
            return Err(SimError::Config(format!("horizon must be 1..={MAX_HORIZON_STEPS}, got {}", self.horizon)));
        }
        if !(self.spawn_max_pair_m.is_finite() && self.spawn_max_pair_m > 0.0) {
            return Err(SimError::Config("spawn_max_pair_m must be positive".into()));
        }
        if !(self.noise.odometry_level.is_finite() && self.noise.odometry_level >= 0.0) {
            return Err(SimError::Config("noise.odometry_level must be finite and ≥ 0".into()));
        }
        self.sensor.validate().map_err(SimError::Config)
    }
}

/// What one agent knows and is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    /// Ground-truth pose (metrics only).
    pub true_pose: Pose2,
    /// Pose from odometry, integrated from the known spawn pose (what maps are built from).
    pub estimated_pose: Pose2,
    /// The last move was blocked in the simulator.
    pub collided: bool,
    /// The last forward move was detected as blocked from odometry (and marked in the map).
    pub collision_detected: bool,
}

/// Outcome of one env step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// Env steps completed, 1-based.
    pub step: u32,
    /// Team coverage ratio after the step.
    pub coverage: f64,
    /// Per agent: explorable cells the team saw for the first time thanks to this agent.
    pub new_team_cells: Vec<u32>,
    /// Per agent: growth over the step of the cells it shares with its teammates, summed over
    /// them ([`CoverageTracker::shared_count`]).
    pub new_shared_cells: Vec<u32>,
    /// The episode reached its horizon (a time limit, not a terminal state).
    pub truncated: bool,
}

/// One episode.
#[derive(Debug, Clone)]
pub struct Env {
    space: Arc<PlanSpace>,
    cfg: EnvConfig,
    seed: u64,
    fan: Fan,
    rng: ChaCha8Rng,
    agents: Vec<AgentState>,
    maps: TeamMaps,
    tracker: CoverageTracker,
    trajectories: Vec<Vec<Pose2>>,
    scan: DepthScan,
}

impl Env {
    /// Spawns the agents from `seed` and takes the first observation (before any step).
    pub fn new(space: Arc<PlanSpace>, cfg: EnvConfig, seed: u64) -> Result<Self, SimError> {
        cfg.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let poses = spawn(&space.navigable, &space.spawn_cells, cfg.n_agents, cfg.spawn_max_pair_m, &mut rng)
            .ok_or_else(|| SimError::SpawnFailed {
                plan: space.plan.name().to_string(),
                n_agents: cfg.n_agents,
                max_pair_m: cfg.spawn_max_pair_m,
            })?;
        let tracker = CoverageTracker::new(space.explorable.clone(), cfg.n_agents)
            .ok_or_else(|| SimError::NoExplorableArea(space.plan.name().to_string()))?;
        let (w, h) = (space.plan.free().width(), space.plan.free().height());
        let agents = poses
            .iter()
            .map(|&p| AgentState {
                true_pose: p,
                estimated_pose: p,
                collided: false,
                collision_detected: false,
            })
            .collect();
        let mut env = Self {
            fan: Fan::new(&cfg.sensor),
            maps: TeamMaps::new(cfg.n_agents, w, h),
            trajectories: poses.iter().map(|&p| vec![p]).collect(),
            space,
            cfg,
            seed,
            rng,
            agents,
            tracker,
            scan: DepthScan::default(),
        };
        let mut scratch = vec![0; cfg.n_agents];
        for i in 0..cfg.n_agents {
            env.sense(i, &mut scratch);
        }
        Ok(env)
    }

    /// Advances every agent by one action (`actions[i]` for agent `i`), then senses and maps.
    pub fn step(&mut self, actions: &[Action]) -> Result<StepReport, SimError> {
        if self.is_done() {
            return Err(SimError::EpisodeOver { horizon: self.cfg.horizon });
        }
        if actions.len() != self.cfg.n_agents {
            return Err(SimError::WrongActionCount {
                expected: self.cfg.n_agents,
                got: actions.len(),
            });
        }
        let actuation = self.cfg.noise.actuation.then_some(&*ACTUATION);
        for (i, &action) in actions.iter().enumerate() {
            let motion = commanded_motion(action, actuation, &mut self.rng);
            let before = self.agents[i];
            let (true_after, collided) = execute(&self.space.navigable, before.true_pose, motion);
            let odometry = self.odometry_reading(action, before.true_pose.motion_to(true_after));
            let estimated_after = before.estimated_pose.compose(odometry);
            let collision_detected =
                action == Action::Forward && self.maps.record_forward(i, before.estimated_pose, estimated_after);
            self.agents[i] = AgentState {
                true_pose: true_after,
                estimated_pose: estimated_after,
                collided,
                collision_detected,
            };
            self.trajectories[i].push(true_after);
        }
        let shared_before: Vec<usize> = (0..self.cfg.n_agents).map(|i| self.tracker.shared_count(i)).collect();
        let mut new_cells = vec![0u32; self.cfg.n_agents];
        for i in 0..self.cfg.n_agents {
            self.sense(i, &mut new_cells);
        }
        self.tracker.end_step();
        let new_shared_cells = shared_before
            .iter()
            .enumerate()
            .map(|(i, &before)| u32::try_from(self.tracker.shared_count(i) - before).unwrap_or(u32::MAX))
            .collect();
        Ok(StepReport {
            step: self.tracker.step(),
            coverage: self.tracker.coverage(),
            new_team_cells: new_cells,
            new_shared_cells,
            truncated: self.is_done(),
        })
    }

    fn odometry_reading(&mut self, action: Action, truth: RelativeMotion) -> RelativeMotion {
        let model = match action {
            Action::Forward => &ODOMETRY.forward,
            Action::TurnLeft => &ODOMETRY.left,
            Action::TurnRight => &ODOMETRY.right,
        };
        let sample = match self.cfg.noise.odometry {
            OdometryNoise::Off => return truth,
            OdometryNoise::Centred => model.sample(&mut self.rng) - model.mean(),
            OdometryNoise::AnsRaw => model.sample(&mut self.rng),
        };
        let s = sample * self.cfg.noise.odometry_level;
        RelativeMotion {
            forward_m: truth.forward_m + s[0],
            left_m: truth.left_m + s[1],
            turn_rad: truth.turn_rad + s[2].to_radians(),
        }
    }

    fn sense(&mut self, agent: usize, new_cells: &mut [u32]) {
        let state = self.agents[agent];
        let free = self.space.plan.free();
        let tracker = &mut self.tracker;
        let mut gained = 0u32;
        cast(free, &self.space.clearance, state.true_pose, &self.cfg.sensor, &self.fan, &mut self.scan, |index| {
            if tracker.mark(agent, index) {
                gained += 1;
            }
        });
        new_cells[agent] += gained;
        self.maps
            .integrate_scan(agent, state.estimated_pose, &self.scan, &self.cfg.sensor, &self.fan);
        self.maps.mark_visited(agent, state.estimated_pose);
    }

    /// True once the horizon is reached.
    pub fn is_done(&self) -> bool {
        self.tracker.step() >= self.cfg.horizon
    }

    /// The prepared plan.
    pub fn space(&self) -> &PlanSpace {
        &self.space
    }

    /// The prepared plan as the shared handle the episode holds: a privileged planner keeps it
    /// and tells a new plan by pointer, without comparing grids.
    pub fn shared_space(&self) -> &Arc<PlanSpace> {
        &self.space
    }

    /// The episode's settings.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The seed the episode was built from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Current agent states.
    pub fn agents(&self) -> &[AgentState] {
        &self.agents
    }

    /// Per-agent and merged occupancy maps (built from estimated poses).
    pub fn maps(&self) -> &TeamMaps {
        &self.maps
    }

    /// Ground-truth coverage bookkeeping.
    pub fn tracker(&self) -> &CoverageTracker {
        &self.tracker
    }

    /// True poses of each agent, from spawn to now.
    pub fn trajectories(&self) -> &[Vec<Pose2>] {
        &self.trajectories
    }

    /// The paper's metrics so far (Steps is the horizon until 90 % is reached).
    pub fn metrics(&self) -> EpisodeMetrics {
        self.tracker.summary(self.cfg.horizon)
    }

    /// A stable 64-bit digest of the episode so far (true and estimated poses, maps, coverage):
    /// equal seeds and actions give equal fingerprints.
    pub fn fingerprint(&self) -> u64 {
        let mut h = crate::hash::Fnv64::new();
        for traj in &self.trajectories {
            for p in traj {
                h.write_f64(p.x_m);
                h.write_f64(p.y_m);
                h.write_f64(p.heading_rad);
            }
        }
        for a in &self.agents {
            h.write_f64(a.estimated_pose.x_m);
            h.write_f64(a.estimated_pose.y_m);
            h.write_f64(a.estimated_pose.heading_rad);
        }
        for i in 0..self.maps.n_agents() {
            let m = self.maps.agent(i);
            h.write_bools(m.explored().as_slice());
            h.write_bools(m.obstacle().as_slice());
        }
        h.write_u64(self.tracker.union_count() as u64);
        h.finish()
    }
}
