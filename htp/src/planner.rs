//! [`HtpPlanner`]: the HTP as a [`GlobalPlanner`]. It keeps the team's topological map up to
//! date every env step; at each decision it prunes ghosts, builds an [`HtpObservation`], runs
//! the actor once for all agents and sends each deciding agent to its chosen ghost (for
//! evaluation the most likely assignment of agents to distinct regions of ghosts, for training
//! a sample per agent).
//! Decisions can be recorded for training. An NCM network ([`Architecture::Ncm`]) makes it the
//! NCM baseline: observations of frontiers, and for evaluation the bipartite matching of agents
//! to distinct frontiers that minimises the sum of neural distances (−log p), as NCM assigns.

use crate::HtpBatch;
use crate::batcher::Batcher;
use crate::checkpoint::{self, CheckpointError};
use crate::config::{Architecture, HtpConfig};
use crate::features::EpisodeView;
use crate::network::{Htp, HtpModel};
use crate::observation::HtpObservation;
use mantm_common::grid::Cell;
use mantm_common::distinct::{DistinctRegions, MAX_REGIONS, categorical};
use mantm_common::kmeans::kmeans;
use mantm_common::hungarian::assign;
use mantm_common::planners::nearest::{fallback_goal, nearest_goal};
use mantm_common::planners::{GlobalPlanner, PlanContext};
use mantm_common::sim::Env;
use mantm_common::topo::TopoMap;
use burn::module::Module;
use burn::tensor::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// How an agent's ghost is picked from its distribution.
#[derive(Debug, Clone)]
pub enum ActionMode {
    /// The most likely *joint* choice with the agents in different regions: the ghosts are
    /// split into [`region_count`] regions (k-means of their positions, twice the team size:
    /// CoScan's partition of the frontier, applied to ghost nodes, made finer); the deciding
    /// agents take distinct regions that hold no ghost another agent already heads to, by the
    /// assignment maximising the sum of each agent's best log-probability in its region
    /// (Hungarian algorithm on −log p), and each takes its most likely ghost there
    /// ([`region_choice`]). With fewer free regions than deciding agents, distinct ghosts
    /// instead ([`joint_choice`]). The official code couples agents inside the network
    /// (Sinkhorn over agents); the paper's network scores agents independently, so agents pick
    /// neighbouring ghosts and overlap; this decodes the same distributions apart. Distinct
    /// ghosts alone, on the paired training set with the stage 6 weights (N = 3 / 4 Steps):
    /// 158.2 / 142.6; regions 161.1 / 130.3 (`models/README.md`).
    Assign,
    /// A sample per agent (training), from a seeded generator.
    Sample(Box<ChaCha8Rng>),
    /// A sample of the team's choice whose mode is [`ActionMode::Assign`]'s decoding (training
    /// under [`crate::rl::rollout::Sampling::Joint`]): the agents' independent choices
    /// conditioned on distinct open regions ([`sample_joint`]); per-agent samples where regions
    /// are too few, and for networks that decode without regions.
    SampleJoint(Box<ChaCha8Rng>),
}

impl ActionMode {
    /// How every evaluation decodes (`eval`, `render`, the Evaluation service, training's
    /// greedy evaluation set): [`ActionMode::Assign`], measured better than per-agent argmax (the
    /// official code's evaluation) on
    /// the training plans (`eval --maps ../shared/floorplans/train --agents 3 --episodes 1
    /// --seed 100`, shipped weights: Steps 269.6 → 249.9, Mutual Overlap 0.55 → 0.47).
    pub const EVALUATION: Self = Self::Assign;

    /// Sampling from a generator seeded with `seed`.
    pub fn sampled(seed: u64) -> Self {
        Self::Sample(Box::new(ChaCha8Rng::seed_from_u64(seed)))
    }

    /// [`ActionMode::SampleJoint`] from a generator seeded with `seed`.
    pub fn sampled_joint(seed: u64) -> Self {
        Self::SampleJoint(Box::new(ChaCha8Rng::seed_from_u64(seed)))
    }
}

/// One recorded decision: the observation, which agents chose, and what.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// Env step of the decision.
    pub step: u32,
    /// What the network saw.
    pub observation: HtpObservation,
    /// Agents that chose at this decision (all at a global step, one when it replans early).
    pub acting: Vec<bool>,
    /// Chosen ghost index per agent (meaningful where `acting`).
    pub actions: Vec<u32>,
    /// Log-probability of each chosen ghost; for a team draw in distinct regions (`regions`
    /// given), every acting agent's entry is the joint choice's log-probability.
    pub log_probs: Vec<f32>,
    /// Per ghost, its region in a team draw in distinct regions ([`ActionMode::SampleJoint`]):
    /// 0 for a ghost of a closed region, r + 1 for open region r; empty for per-agent draws.
    pub regions: Vec<u32>,
}

/// Where the planner's forwards run.
enum Net {
    /// One forward per decision, in the calling thread.
    Direct {
        /// The actor (boxed: the network is large beside a batcher handle).
        actor: Box<Htp>,
        /// Its device.
        device: Device,
    },
    /// Shared with other envs' planners through a [`Batcher`].
    Batched(std::sync::Arc<Batcher>),
}

/// The HTP global planner.
pub struct HtpPlanner {
    architecture: Architecture,
    net: Net,
    mode: ActionMode,
    view: EpisodeView,
    record: Option<Recorder>,
    teacher: Option<Box<dyn GlobalPlanner>>,
}

/// Where a recording planner appends its decisions (shared with whoever drives the episode,
/// since the planner itself sits inside an [`Explorer`](mantm_common::planners::Explorer)).
pub type Recorder = std::sync::Arc<std::sync::Mutex<Vec<Decision>>>;

/// Appends a decision to a recorder (a poisoned lock still holds every decision pushed).
pub fn record(recorder: &Recorder, decision: Decision) {
    recorder.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push(decision);
}

/// Takes every decision recorded so far.
pub fn drain(recorder: &Recorder) -> Vec<Decision> {
    std::mem::take(&mut *recorder.lock().unwrap_or_else(std::sync::PoisonError::into_inner))
}

impl std::fmt::Debug for HtpPlanner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HtpPlanner").field("mode", &self.mode).field("history", &self.view.history_len()).finish()
    }
}

impl HtpPlanner {
    /// A planner around an actor on `device`.
    pub fn new(actor: Htp, device: Device, mode: ActionMode) -> Self {
        let architecture = actor.architecture();
        Self {
            architecture,
            net: Net::Direct { actor: Box::new(actor), device },
            mode,
            view: EpisodeView::new(architecture),
            record: None,
            teacher: None,
        }
    }

    /// A planner whose forwards go through `batcher`, batched with other envs' decisions.
    pub fn batched(batcher: std::sync::Arc<Batcher>, mode: ActionMode) -> Self {
        let architecture = batcher.architecture();
        Self { architecture, net: Net::Batched(batcher), mode, view: EpisodeView::new(architecture), record: None, teacher: None }
    }

    /// An evaluation planner ([`ActionMode::EVALUATION`]) with weights from a file, on `device`;
    /// the file must hold an `architecture` network.
    pub fn from_file(architecture: Architecture, path: &Path, device: &Device) -> Result<Self, CheckpointError> {
        let (model, config) = checkpoint::load(path, device)?;
        Self::evaluating(architecture, path, model, &config, device)
    }

    /// An evaluation planner with the shipped `architecture` weights ([`shipped_weights_of`]),
    /// on `device`.
    pub fn shipped(architecture: Architecture, device: &Device) -> Result<Self, CheckpointError> {
        let (source, bytes) = shipped_weights_of(architecture)?;
        let (model, config) = checkpoint::from_bytes(&source, bytes, device)?;
        Self::evaluating(architecture, &source, model, &config, device)
    }

    /// An evaluation planner around `model`, read from `source`, which must be `architecture`'s.
    fn evaluating(architecture: Architecture, source: &Path, model: HtpModel, config: &HtpConfig, device: &Device) -> Result<Self, CheckpointError> {
        if config.architecture != architecture {
            return Err(CheckpointError::Architecture { path: source.to_path_buf(), expected: architecture.name(), found: config.architecture.name() });
        }
        Ok(Self::new(model.actor, device.clone(), ActionMode::EVALUATION))
    }

    /// An evaluation planner with the untrained `architecture` network of [`fresh_model_of`] on
    /// `device` (explores poorly; the end-to-end check that needs no weight file).
    pub fn fresh(architecture: Architecture, device: &Device) -> Self {
        let actor = fresh_model_of(architecture).actor.clone();
        let actor = if *device == Device::flex() { actor } else { actor.to_device(device) };
        Self::new(actor, device.clone(), ActionMode::EVALUATION)
    }

    /// Appends every decision to `recorder`.
    pub fn with_recorder(mut self, recorder: Recorder) -> Self {
        self.record = Some(recorder);
        self
    }

    /// Fills the critic's last global of every observation as `critic_global` says.
    pub fn with_critic_global(mut self, critic_global: crate::observation::CriticGlobal) -> Self {
        self.view = std::mem::take(&mut self.view).with_critic_global(critic_global);
        self
    }

    /// Records `teacher`'s choices (the ghost nearest each of its goals) as the actions of the
    /// recorded decisions, while the HTP still drives: DAgger's labels on the student's own
    /// states, which behaviour cloning on the teacher's episodes never visits. Log-probabilities
    /// stay the HTP's own choice's, so the recording is for imitation only.
    pub fn with_teacher(mut self, teacher: Box<dyn GlobalPlanner>) -> Self {
        self.teacher = Some(teacher);
        self
    }

    /// Chooses for the `acting` agents; `None` when the map has no ghosts.
    fn decide(&mut self, ctx: &mut PlanContext<'_>, acting: &[bool]) -> Option<Vec<Option<Cell>>> {
        let (observation, candidates) = self.view.observe(ctx)?;
        let log_probs = match &self.net {
            Net::Direct { actor, device } => {
                let batch = HtpBatch::new(&[&observation], device).ok()?;
                actor.forward(&batch).log_probs.into_data().try_to_vec::<f32>().ok()?
            }
            Net::Batched(batcher) => batcher.log_probs(observation.clone())?,
        };
        let g = observation.n_ghosts();
        let deciding: Vec<usize> = acting.iter().enumerate().filter(|(_, on)| **on).map(|(a, _)| a).collect();
        let row = |a: usize| &log_probs[a * g..(a + 1) * g];
        // Ghosts that an agent not deciding now is already heading to are taken too.
        let ghosts: Vec<Cell> = candidates.ghosts_m.iter().map(|&(x, y)| Cell::from_metres(x, y)).collect();
        let taken = || -> Vec<bool> {
            let busy: Vec<Cell> = (0..acting.len()).filter(|&a| !acting[a]).filter_map(|a| ctx.previous_goals.get(a).copied().flatten()).collect();
            ghosts.iter().map(|g| busy.contains(g)).collect()
        };
        let regions = || kmeans(&ghosts, region_count(acting.len(), ghosts.len()), &mut ChaCha8Rng::seed_from_u64(u64::from(self.view.step())));
        let rows: Vec<&[f32]> = deciding.iter().map(|&a| row(a)).collect();
        let mut drawn = None;
        let joint = match (&mut self.mode, self.architecture) {
            // ANS-Merge's agents choose alone (in evaluation by a sample too: see `observe`).
            // MAANS decodes as the HTP and NCM do: MAPPO evaluates its policy greedily, and the
            // joint choice is the greedy one with no two agents sent to one region.
            (ActionMode::Sample(_), _) | (_, Architecture::AnsMerge) => None,
            (ActionMode::SampleJoint(rng), Architecture::Htp) => {
                drawn = sample_joint(&rows, &taken(), &regions(), rng.as_mut());
                drawn.as_ref().map(|s| s.ghosts.clone())
            }
            (ActionMode::SampleJoint(_), _) => None,
            (ActionMode::Assign, network) => {
                let taken = taken();
                if network == Architecture::Htp {
                    region_choice(&rows, &taken, &regions()).or_else(|| joint_choice(&rows, &taken))
                } else {
                    joint_choice(&rows, &taken)
                }
            }
        };
        let mut actions = vec![0u32; acting.len()];
        let mut chosen = vec![0.0f32; acting.len()];
        let mut goals = vec![None; acting.len()];
        for (k, &a) in deciding.iter().enumerate() {
            let j = joint.as_ref().map_or_else(|| pick(row(a), &mut self.mode), |cols| cols[k]);
            actions[a] = j as u32;
            chosen[a] = drawn.as_ref().map_or(row(a)[j], |s| s.log_prob);
            goals[a] = Some(self.view.commit(ctx, &candidates, a, j));
        }
        if let Some(teacher) = &mut self.teacher {
            let team = deciding.len() == acting.len();
            let goals = if team { teacher.plan(ctx) } else { Vec::new() };
            for &a in &deciding {
                let goal = if team { goals.get(a).copied() } else { Some(teacher.replan_agent(ctx, a)) };
                if let Some(goal) = goal {
                    actions[a] = candidates.label(goal) as u32;
                }
            }
        }
        if let Some(recorder) = &self.record {
            record(recorder, Decision { step: self.view.step(), observation, acting: acting.to_vec(), actions, log_probs: chosen, regions: drawn.map(|s| s.regions).unwrap_or_default() });
        }
        Some(goals)
    }
}

/// The shipped weights (`models/<name>.safetensors` of each [`Architecture`], indexed by it),
/// compiled into every binary as the bundled plans are, so an installed or copied binary still
/// knows `htp`, `ncm`, `ans-merge` and `maans`.
static SHIPPED_WEIGHTS: [&[u8]; Architecture::ALL.len()] = [
    include_bytes!("../../models/htp.safetensors"),
    include_bytes!("../../models/ncm.safetensors"),
    include_bytes!("../../models/ans-merge.safetensors"),
    include_bytes!("../../models/maans.safetensors"),
];

/// The shipped weights of `architecture` and where they came from:
/// `$MANTM_MODELS/<name>.safetensors` when that is set, else the copy compiled into this binary
/// (the name is for error messages).
pub fn shipped_weights_of(architecture: Architecture) -> Result<(std::path::PathBuf, Vec<u8>), CheckpointError> {
    let file = format!("{}.safetensors", architecture.name());
    match std::env::var_os("MANTM_MODELS") {
        Some(dir) => {
            let path = std::path::Path::new(&dir).join(&file);
            let bytes = std::fs::read(&path).map_err(|source| CheckpointError::Io { path: path.clone(), source })?;
            Ok((path, bytes))
        }
        None => Ok((std::path::PathBuf::from(format!("<compiled-in models/{file}>")), SHIPPED_WEIGHTS[architecture as usize].to_vec())),
    }
}

/// The shipped `architecture` model (see [`shipped_weights_of`]) on `device`.
pub fn shipped_model_of(architecture: Architecture, device: &Device) -> Result<(HtpModel, HtpConfig), CheckpointError> {
    let (source, bytes) = shipped_weights_of(architecture)?;
    checkpoint::from_bytes(&source, bytes, device)
}

/// Seed of the untrained network behind `htp:fresh`.
pub const FRESH_SEED: u64 = 0;

/// The default-config HTP initialised from [`FRESH_SEED`] on the CPU ([`fresh_model_of`]).
pub fn fresh_model() -> &'static HtpModel {
    fresh_model_of(Architecture::Htp)
}

/// The default-config `architecture` network initialised from [`FRESH_SEED`] on the CPU, built
/// once per process and shared (its weights drawn under [`HtpModel::seeded`]'s lock).
pub fn fresh_model_of(architecture: Architecture) -> &'static HtpModel {
    static MODELS: [std::sync::OnceLock<HtpModel>; Architecture::ALL.len()] = [const { std::sync::OnceLock::new() }; Architecture::ALL.len()];
    MODELS[architecture as usize].get_or_init(|| {
        let config = HtpConfig { architecture, ..HtpConfig::default() };
        HtpModel::seeded(&config, &Device::flex(), FRESH_SEED).unwrap_or_else(|e| unreachable!("default config is valid: {e}"))
    })
}

/// Cost of a ghost another agent already heads to, in [`ActionMode::Assign`]: above any
/// −log p of a valid ghost, finite as the assignment needs.
const TAKEN_COST: f64 = 1.0e6;

/// [`ActionMode::Assign`]'s choice: distinct ghosts for the deciding agents' log-probability
/// `rows`, maximising their sum and avoiding `taken` ghosts while others remain; `None` when
/// there are fewer ghosts than rows.
pub fn joint_choice(rows: &[&[f32]], taken: &[bool]) -> Option<Vec<usize>> {
    let cost: Vec<Vec<f64>> = rows.iter().map(|row| row.iter().zip(taken).map(|(&lp, &t)| if t { TAKEN_COST } else { -f64::from(lp) }).collect()).collect();
    assign(&cost)
}

/// [`ActionMode::Assign`]'s choice with regions: for the deciding agents' log-probability
/// `rows`, one ghost each from distinct regions (`region[g]` of ghost g, 0..k) that hold no
/// `taken` ghost, maximising the sum of log-probabilities; `None` when fewer such regions than
/// rows remain.
pub fn region_choice(rows: &[&[f32]], taken: &[bool], region: &[usize]) -> Option<Vec<usize>> {
    let closed = closed_regions(taken, region);
    if closed.iter().filter(|c| !**c).count() < rows.len() {
        return None;
    }
    let k = closed.len();
    let best = |row: &[f32], r: usize| (0..region.len()).filter(|&g| region[g] == r).max_by(|&a, &b| row[a].total_cmp(&row[b]));
    let cost: Vec<Vec<f64>> = rows
        .iter()
        .map(|row| (0..k).map(|r| if closed[r] { TAKEN_COST } else { best(row, r).map_or(TAKEN_COST, |g| -f64::from(row[g])) }).collect())
        .collect();
    let chosen = assign(&cost)?;
    rows.iter().zip(chosen).map(|(row, r)| best(row, r)).collect()
}

/// k-means regions per agent that decoding splits the ghosts into. Two, not CoScan's one: with
/// one region per agent a replanning agent is sent to whichever region its teammates left, and a
/// team cannot put two agents in one large region. On the paired training set (shipped file,
/// N = 3 / 4 Steps, paired against N regions): N + 1 regions −3.6 / −0.8, N + 2 −5.6 / −3.4,
/// 2N −4.7 / −5.0, 3N −3.1 / −4.3 (`models/README.md`, session 47).
pub const REGIONS_PER_AGENT: usize = 2;

/// How many regions [`ActionMode::Assign`] and [`ActionMode::SampleJoint`] split `ghosts`
/// into for a team of `agents`: [`REGIONS_PER_AGENT`] each, at most [`MAX_REGIONS`] (which a
/// team draw's tables bound; never fewer than the agents) and never more than the ghosts.
pub fn region_count(agents: usize, ghosts: usize) -> usize {
    (REGIONS_PER_AGENT * agents).min(MAX_REGIONS.max(agents)).min(ghosts)
}

/// Per region (`region[g]` of ghost g, 0..k): whether it is closed, because another agent
/// heads to one of its ghosts (`taken`) or because k-means left it empty.
fn closed_regions(taken: &[bool], region: &[usize]) -> Vec<bool> {
    let k = region.iter().max().map_or(0, |&r| r + 1);
    (0..k).map(|r| region.iter().zip(taken).any(|(&g, &t)| g == r && t) || !region.contains(&r)).collect()
}

/// [`ActionMode::SampleJoint`]'s draw of the team's choice.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSample {
    /// Chosen ghost per row.
    pub ghosts: Vec<usize>,
    /// Per ghost, its open region as [`Decision::regions`] records it (0 closed, r + 1 open).
    pub regions: Vec<u32>,
    /// The joint choice's log-probability, `Σ ln p_i(g_i) − ln Z`.
    pub log_prob: f32,
}

/// The rows' region weights: per row, the probability mass of each open region of `labels`
/// ([`Decision::regions`]; `k` open regions), in `f64`.
pub fn region_masses(rows: &[&[f32]], labels: &[u32], k: usize) -> Vec<Vec<f64>> {
    rows.iter()
        .map(|row| {
            let mut mass = vec![0.0; k];
            for (lp, &l) in row.iter().zip(labels) {
                if l > 0 {
                    mass[l as usize - 1] += f64::from(*lp).exp();
                }
            }
            mass
        })
        .collect()
}

/// A draw of the team's choice whose mode is [`region_choice`]'s: the rows' independent
/// choices conditioned on distinct open regions (those not [`closed_regions`]). Regions come
/// exactly from that conditioned product ([`DistinctRegions`], each agent weighing a region by
/// its probability mass there), then each agent's ghost from its row within its region. The
/// joint log-probability is `Σ ln p_i(g_i) − ln Z`, `Z` the chance that independent draws land
/// apart, which the learner recomputes from the recorded regions, so PPO scores the joint
/// choice the evaluation decodes. `None` when fewer open regions than rows remain or none
/// holds mass.
pub fn sample_joint(rows: &[&[f32]], taken: &[bool], region: &[usize], rng: &mut impl Rng) -> Option<JointSample> {
    let closed = closed_regions(taken, region);
    let mut open_index = vec![0u32; closed.len()];
    let mut k = 0;
    for (r, _) in closed.iter().enumerate().filter(|(_, c)| !**c) {
        k += 1;
        open_index[r] = k as u32;
    }
    let labels: Vec<u32> = region.iter().map(|&r| open_index[r]).collect();
    let dist = DistinctRegions::new(region_masses(rows, &labels, k)).ok()?;
    let drawn = dist.draw(|_| rng.random_range(0.0..1.0));
    let mut ghosts = Vec::with_capacity(rows.len());
    let mut log_prob = -dist.normaliser().ln();
    for (row, r) in rows.iter().zip(drawn) {
        let inside: Vec<(usize, f64)> = (0..row.len()).filter(|&g| labels[g] as usize == r + 1).map(|g| (g, f64::from(row[g].exp()))).collect();
        let pick = categorical(&inside, rng.random_range(0.0..1.0))?;
        log_prob += f64::from(row[pick]);
        ghosts.push(pick);
    }
    Some(JointSample { ghosts, regions: labels, log_prob: log_prob.min(0.0) as f32 })
}

/// Index of the chosen entry of a log-probability row.
fn pick(row: &[f32], mode: &mut ActionMode) -> usize {
    match mode {
        ActionMode::Assign => row.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map_or(0, |(i, _)| i),
        ActionMode::Sample(rng) | ActionMode::SampleJoint(rng) => {
            let u: f64 = rng.random_range(0.0..1.0);
            let mut acc = 0.0;
            for (i, lp) in row.iter().enumerate() {
                acc += f64::from(lp.exp());
                if u < acc {
                    return i;
                }
            }
            row.iter().rposition(|lp| lp.exp() > 0.0).unwrap_or(0)
        }
    }
}

/// Mixed into the episode seed for ANS-Merge's evaluation samples, so they are not the env's
/// own random stream.
const ANS_SAMPLING_SALT: u64 = 0x414e_535f_4d45_5247;

/// The goal when the HTP cannot choose: the nearest frontier, else stay.
fn fallback(ctx: &mut PlanContext<'_>, a: usize) -> Cell {
    nearest_goal(ctx, a).unwrap_or_else(|| fallback_goal(ctx, a))
}

impl GlobalPlanner for HtpPlanner {
    fn name(&self) -> &'static str {
        self.architecture.name()
    }

    fn observe(&mut self, env: &Env) {
        // ANS's global policy samples its goals in evaluation too (Neural-SLAM `main.py` acts
        // with `deterministic=False` throughout), so ANS-Merge decodes by a sample seeded from
        // the episode; its agents, which see nearly the same merged map, would otherwise all
        // take the same most likely region (Mutual Overlap 0.85 in a rendered episode).
        if self.architecture == Architecture::AnsMerge && matches!(self.mode, ActionMode::Assign) {
            self.mode = ActionMode::Sample(Box::new(ChaCha8Rng::seed_from_u64(env.seed() ^ ANS_SAMPLING_SALT)));
        }
        self.view.follow(env);
        if let Some(teacher) = &mut self.teacher {
            teacher.observe(env);
        }
    }

    fn topo_map(&self) -> Option<&TopoMap> {
        self.view.topo()
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let n = ctx.n_agents();
        let goals = self.decide(ctx, &vec![true; n]).unwrap_or_else(|| vec![None; n]);
        goals.into_iter().enumerate().map(|(a, g)| g.unwrap_or_else(|| fallback(ctx, a))).collect()
    }

    fn replan_agent(&mut self, ctx: &mut PlanContext<'_>, agent: usize) -> Cell {
        let mut acting = vec![false; ctx.n_agents()];
        acting[agent] = true;
        self.decide(ctx, &acting).and_then(|g| g[agent]).unwrap_or_else(|| fallback(ctx, agent))
    }
}

#[cfg(test)]
mod tests {
    use super::{MAX_REGIONS, joint_choice, region_choice, region_count, sample_joint};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn region_count_is_two_per_agent_within_the_ghosts_and_the_draw_tables() {
        assert_eq!(region_count(3, 40), 6);
        assert_eq!(region_count(4, 5), 5, "never more regions than ghosts");
        assert_eq!(region_count(8, 100), MAX_REGIONS, "a team draw's tables bound the regions");
        assert!((1..=8).all(|n| region_count(n, 100) >= n), "every agent can have a region of its own");
        assert_eq!(region_count(3, 0), 0);
    }

    #[test]
    fn region_choice_puts_agents_in_different_regions_with_the_best_total() {
        let ln = |p: [f32; 4]| p.map(f32::ln);
        // Ghosts 0, 1 form region 0, ghosts 2, 3 region 1. Both agents like region 0 best;
        // distinct ghosts give them 1 and 0, side by side. The best split: a takes its best of
        // region 1 (ghost 2, ln .1) and b region 0 (ghost 0, ln .6), since
        // ln .1 + ln .6 > ln .5 + ln .1 (b in region 1).
        let (a, b) = (ln([0.5, 0.4, 0.1, 0.0001]), ln([0.6, 0.3, 0.0001, 0.1]));
        let region = [0, 0, 1, 1];
        assert_eq!(joint_choice(&[&a, &b], &[false; 4]), Some(vec![1, 0]), "distinct ghosts alone stay in region 0");
        assert_eq!(region_choice(&[&a, &b], &[false; 4], &region), Some(vec![2, 0]));
        // A region holding a ghost another agent heads to is left to that agent.
        assert_eq!(region_choice(&[&b], &[false, false, false, true], &region), Some(vec![0]));
        assert_eq!(region_choice(&[&a], &[true, false, false, false], &region), Some(vec![2]));
        assert_eq!(region_choice(&[&a, &b], &[true, false, false, false], &region), None, "one free region for two agents");
        // k-means may leave a region empty: it is not a place to send anyone.
        assert_eq!(region_choice(&[&a, &b], &[false; 4], &[0, 0, 2, 2]), Some(vec![2, 0]));
        assert_eq!(region_choice(&[&a, &b, &a], &[false; 4], &[0, 0, 2, 2]), None, "two non-empty regions for three agents");
    }

    #[test]
    fn joint_choice_gives_distinct_ghosts_with_the_best_total() {
        let ln = |p: [f32; 3]| p.map(f32::ln);
        // Both prefer ghost 0; the best distinct pair is (1, 0): ln .4 + ln .9 > ln .6 + ln .05.
        let (a, b) = (ln([0.6, 0.4, 0.0001]), ln([0.9, 0.05, 0.05]));
        assert_eq!(joint_choice(&[&a, &b], &[false; 3]), Some(vec![1, 0]));
        // A ghost another agent already heads to is avoided while others remain.
        assert_eq!(joint_choice(&[&b], &[true, false, false]), Some(vec![1]));
        assert_eq!(joint_choice(&[&a, &b, &a, &b], &[false; 3]), None, "more agents than ghosts");
    }

    #[test]
    fn sample_joint_draws_the_product_conditioned_on_distinct_regions() {
        let ln = |p: [f32; 4]| p.map(f32::ln);
        let (a, b) = (ln([0.5, 0.4, 0.1, 0.0001]), ln([0.6, 0.3, 0.0001, 0.1]));
        let region = [0, 0, 1, 1];
        // Brute force: p(g, h) ∝ a[g]·b[h] over ghosts of different regions.
        let p = |row: &[f32; 4], g: usize| f64::from(row[g].exp());
        let pairs: Vec<(usize, usize)> = (0..4).flat_map(|g| (0..4).map(move |h| (g, h))).filter(|&(g, h)| region[g] != region[h]).collect();
        let z: f64 = pairs.iter().map(|&(g, h)| p(&a, g) * p(&b, h)).sum();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut counts = std::collections::HashMap::new();
        let n = 20_000;
        for _ in 0..n {
            let s = sample_joint(&[&a, &b], &[false; 4], &region, &mut rng).expect("two regions for two agents");
            assert_eq!(s.regions, vec![1, 1, 2, 2]);
            let (g, h) = (s.ghosts[0], s.ghosts[1]);
            assert_ne!(region[g], region[h], "agents in one region: {s:?}");
            let want = (p(&a, g) * p(&b, h) / z).ln();
            assert!((f64::from(s.log_prob) - want).abs() < 1e-4, "{s:?}: want {want}");
            *counts.entry((g, h)).or_insert(0usize) += 1;
        }
        for &(g, h) in &pairs {
            let (got, want) = (counts.get(&(g, h)).copied().unwrap_or(0) as f64 / n as f64, p(&a, g) * p(&b, h) / z);
            assert!((got - want).abs() < 0.012, "({g}, {h}) in {got} of the draws, want {want}");
        }
        // A region holding a ghost another agent heads to is closed: one agent draws from
        // region 1 only, by its restricted softmax there.
        let s = sample_joint(&[&a], &[true, false, false, false], &region, &mut rng).expect("one open region");
        assert_eq!(s.regions, vec![0, 0, 1, 1]);
        assert!(s.ghosts[0] >= 2);
        let want = (p(&a, s.ghosts[0]) / (p(&a, 2) + p(&a, 3))).ln();
        assert!((f64::from(s.log_prob) - want).abs() < 1e-4);
        assert!(sample_joint(&[&a, &b], &[true, false, false, false], &region, &mut rng).is_none(), "one free region for two agents");
        // The same seed gives the same draws.
        let draw = |seed| sample_joint(&[&a, &b], &[false; 4], &region, &mut ChaCha8Rng::seed_from_u64(seed));
        assert_eq!(draw(3), draw(3));
    }
}
