//! One HTP episode with sampled actions, turned into training samples: each agent's decisions
//! in time order, each with the reward earned until that agent's next decision (the official
//! runner sums the 15 per-step rewards of a global step the same way), the goal-proximity
//! penalty of full-team decisions, and a done flag on the agent's last decision. A rollout
//! also keeps the team's observation of the state the episode ended in (its tail), so the
//! trainer may bootstrap at the horizon.

use super::reward::{RewardConfig, RewardShaper, RewardTerms};
use crate::batcher::Batcher;
use crate::observation::CriticGlobal;
use crate::{ActionMode, Decision, Htp, HtpObservation, HtpPlanner, Recorder};
use crate::planner::region_count;
use mantm_common::metrics::EpisodeMetrics;
use mantm_common::planners::{Explorer, Replan};
use mantm_common::policy::ActionPolicy;
use mantm_common::sim::{Env, EnvConfig, MAX_HORIZON_STEPS, PlanSpace, SimError};
use burn::tensor::Device;
use std::sync::{Arc, Mutex};

/// Stride between the training-episode seeds of two runs' seeds.
const RUN_SEED_STRIDE: u64 = 1_000_003;

/// Seed of training episode `k` of a run (or actor) seeded `run_seed` (wrapping): one formula
/// for `train --local`, the actors and the load test's real chunks.
pub fn training_episode_seed(run_seed: u64, k: u64) -> u64 {
    run_seed.wrapping_mul(RUN_SEED_STRIDE).wrapping_add(k)
}

/// Stream the sampling generator is derived on, so action sampling never shares the
/// simulator's noise stream.
const ACTION_STREAM: u64 = 0x4854_5031;

/// One agent's decision and what followed it.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Index into [`Rollout::decisions`].
    pub decision: usize,
    /// The agent.
    pub agent: usize,
    /// Chosen ghost index.
    pub action: u32,
    /// Its log-probability under the acting policy.
    pub log_prob: f32,
    /// Reward terms until the agent's next decision.
    pub terms: RewardTerms,
    /// The agent made no later decision in this episode (set on exactly each agent's last
    /// sample): its return ends at the episode's end, bootstrapped from the tail or not.
    pub done: bool,
}

/// Most decisions in one episode (an episode of 600 steps with every agent replanning each
/// step stays below it).
pub const MAX_DECISIONS: usize = 4096;

/// A finished episode as training data. Built only through [`Rollout::try_new`], so every
/// rollout holds what the trainer indexes: an accepted rollout can never fail an update.
#[derive(Debug, Clone)]
pub struct Rollout {
    decisions: Vec<Decision>,
    samples: Vec<Sample>,
    metrics: EpisodeMetrics,
    env_steps: u64,
    tail: Option<HtpObservation>,
}

/// Why a set of decisions and samples is no rollout: the item (`decisions`, `Decision`,
/// `Sample`, `env_steps`) and field at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{item}.{field}: {reason}")]
pub struct RolloutError {
    /// What holds the fault.
    pub item: &'static str,
    /// Its field.
    pub field: &'static str,
    /// What is wrong.
    pub reason: String,
}

fn fault(item: &'static str, field: &'static str, reason: impl Into<String>) -> RolloutError {
    RolloutError { item, field, reason: reason.into() }
}

impl Decision {
    /// Checks what a rollout relies on: a valid observation, one entry per agent in `acting`,
    /// `actions` and `log_probs`, for each acting agent a ghost that exists and a finite
    /// log-probability ≤ 0, and `regions` empty or a team draw in distinct regions: one label
    /// per ghost, at most the regions decoding makes for the team ([`region_count`]), the
    /// acting agents' ghosts in distinct open regions and one joint log-probability for all.
    pub fn check(&self) -> Result<(), RolloutError> {
        self.observation.validate().map_err(|e| fault("Decision", "observation", e.to_string()))?;
        let (a, g) = (self.observation.n_agents(), self.observation.n_ghosts());
        for (field, len) in [("acting", self.acting.len()), ("actions", self.actions.len()), ("log_probs", self.log_probs.len())] {
            if len != a {
                return Err(fault("Decision", field, format!("{len} entries for {a} agents")));
            }
        }
        if let Some((agent, action)) = self.actions.iter().enumerate().find(|(i, x)| self.acting[*i] && **x as usize >= g) {
            return Err(fault("Decision", "actions", format!("agent {agent} chose ghost {action} of {g}")));
        }
        if let Some(agent) = self.log_probs.iter().enumerate().position(|(i, p)| self.acting[i] && !(p.is_finite() && *p <= 0.0)) {
            return Err(fault("Decision", "log_probs", format!("agent {agent}: a log-probability must be finite and ≤ 0")));
        }
        if !self.regions.is_empty() {
            if self.regions.len() != g {
                return Err(fault("Decision", "regions", format!("{} labels for {g} ghosts", self.regions.len())));
            }
            let (open, most) = (self.open_regions(), region_count(a, g));
            if open > most {
                return Err(fault("Decision", "regions", format!("{open} open regions for {a} agents and {g} ghosts (at most {most})")));
            }
            let mut taken = vec![false; open + 1];
            let first = self.acting.iter().position(|&on| on);
            for i in (0..a).filter(|&i| self.acting[i]) {
                let label = self.regions[self.actions[i] as usize] as usize;
                if label == 0 || std::mem::replace(&mut taken[label], true) {
                    return Err(fault("Decision", "regions", format!("agent {i}'s ghost is in a closed region or one another agent took")));
                }
                if self.log_probs[i].to_bits() != self.log_probs[first.unwrap_or(i)].to_bits() {
                    return Err(fault("Decision", "log_probs", "a team draw has one joint log-probability for every acting agent"));
                }
            }
        }
        Ok(())
    }

    /// Open regions of a team draw in distinct regions (the largest of `regions`; 0 for a
    /// per-agent draw).
    pub fn open_regions(&self) -> usize {
        self.regions.iter().max().map_or(0, |&r| r as usize)
    }
}

impl Rollout {
    /// An episode of `decisions` and their `samples`, after every check the trainer relies on:
    /// 1 to [`MAX_DECISIONS`] valid decisions ([`Decision::check`]) of one team size in
    /// non-decreasing steps; at least one sample; samples grouped by agent and in time order,
    /// each on a decision where its agent acted, with that decision's action and
    /// log-probability and finite reward terms; 1 to [`MAX_HORIZON_STEPS`] env steps.
    pub fn try_new(decisions: Vec<Decision>, samples: Vec<Sample>, metrics: EpisodeMetrics, env_steps: u64) -> Result<Self, RolloutError> {
        if decisions.is_empty() || decisions.len() > MAX_DECISIONS {
            return Err(fault("Rollout", "decisions", format!("{} decisions (1..={MAX_DECISIONS} allowed)", decisions.len())));
        }
        for d in &decisions {
            d.check()?;
        }
        let agents = decisions[0].acting.len();
        if decisions.iter().any(|d| d.acting.len() != agents) {
            return Err(fault("Rollout", "decisions", "every decision must have the same agent count"));
        }
        if decisions.windows(2).any(|w| w[1].step < w[0].step) {
            return Err(fault("Rollout", "decisions", "steps must not decrease"));
        }
        let mut last_decision: Vec<Option<usize>> = vec![None; agents];
        let mut last_agent = 0usize;
        for (i, s) in samples.iter().enumerate() {
            let (decision, agent) = (s.decision, s.agent);
            let d = decisions.get(decision).ok_or_else(|| fault("Sample", "decision", format!("sample {i}: decision {decision} of {}", decisions.len())))?;
            if agent >= agents || !d.acting[agent] {
                return Err(fault("Sample", "agent", format!("sample {i}: agent {agent} did not act at decision {decision}")));
            }
            if agent < last_agent || last_decision[agent].is_some_and(|prev| prev >= decision) {
                return Err(fault("Sample", "decision", format!("sample {i}: samples must be grouped by agent and in time order")));
            }
            if s.action != d.actions[agent] || s.log_prob.to_bits() != d.log_probs[agent].to_bits() {
                return Err(fault("Sample", "action", format!("sample {i}: action or log-probability differs from its decision")));
            }
            if let Some((field, _)) = s.terms.out_of_bounds(f64::INFINITY) {
                return Err(fault("Sample", field, format!("sample {i}: reward term `{field}` is not finite")));
            }
            let last_of_agent = samples.get(i + 1).is_none_or(|next| next.agent != agent);
            if s.done != last_of_agent {
                return Err(fault("Sample", "done", format!("sample {i}: done must mark exactly each agent's last sample")));
            }
            last_decision[agent] = Some(decision);
            last_agent = agent;
        }
        if samples.is_empty() {
            return Err(fault("Rollout", "samples", "a rollout needs at least one sample"));
        }
        if env_steps == 0 || env_steps > u64::from(MAX_HORIZON_STEPS) {
            return Err(fault("Rollout", "env_steps", format!("{env_steps} env steps (1..={MAX_HORIZON_STEPS} allowed)")));
        }
        Ok(Self { decisions, samples, metrics, env_steps, tail: None })
    }

    /// The rollout with `tail`, the team's observation of the state the episode ended in
    /// (valid, of the rollout's team size).
    pub fn with_tail(mut self, tail: HtpObservation) -> Result<Self, RolloutError> {
        tail.validate().map_err(|e| fault("Rollout", "tail", e.to_string()))?;
        if tail.n_agents() != self.agents() {
            return Err(fault("Rollout", "tail", format!("{} agents in a rollout of {}", tail.n_agents(), self.agents())));
        }
        self.tail = Some(tail);
        Ok(self)
    }

    /// The observation of the state the episode ended in, when known (older actors send none).
    pub fn tail(&self) -> Option<&HtpObservation> {
        self.tail.as_ref()
    }

    /// Every recorded decision (observations shared by the agents that chose together).
    pub fn decisions(&self) -> &[Decision] {
        &self.decisions
    }

    /// Samples, grouped by agent and in time order within an agent.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// The episode's metrics.
    pub fn metrics(&self) -> EpisodeMetrics {
        self.metrics
    }

    /// Env steps taken.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Team size (every decision has one entry per agent).
    pub fn agents(&self) -> usize {
        self.decisions[0].acting.len()
    }
}

/// How a training episode is run and scored: its reward weights, when its agents replan
/// between global steps, and how their actions are sampled. One value for every episode of a
/// run, local or on remote actors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpisodeRules {
    /// Reward weights.
    pub rewards: RewardConfig,
    /// The [`Explorer`]'s replan rule.
    pub replan: Replan,
    /// How the acting agents' ghosts are drawn.
    pub sampling: Sampling,
    /// Under [`Sampling::Joint`], the smallest team that draws jointly; smaller teams draw
    /// independently, so one run can train each team size under its own rule (0: every team).
    pub joint_from_agents: usize,
    /// What the critic's last global holds in the episodes' observations.
    pub critic_global: CriticGlobal,
}

impl EpisodeRules {
    /// The sampling rule of an episode with `agents` agents.
    pub fn sampling_for(&self, agents: usize) -> Sampling {
        if agents < self.joint_from_agents { Sampling::Independent } else { self.sampling }
    }
}

/// How a training episode draws the agents' ghosts. Config files name it as the command line
/// does (`sampling: joint`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// Each agent samples from its own distribution ([`ActionMode::Sample`]), as the paper's
    /// MAPPO does; the evaluation then decodes the same distributions into distinct regions.
    #[default]
    Independent,
    /// The team's choice is sampled from the agents' choices conditioned on distinct regions
    /// ([`ActionMode::SampleJoint`]), whose mode is the evaluation's decoding, and is scored
    /// by its joint log-probability, so MAPPO trains the policy that is evaluated.
    Joint,
}

mantm_common::cli_names!(Sampling, "sampling rule", [Independent => "independent", Joint => "joint"]);

impl Sampling {
    /// The action mode of an episode's samples from a generator seeded with `seed`.
    pub fn mode(self, seed: u64) -> ActionMode {
        match self {
            Self::Independent => ActionMode::sampled(seed),
            Self::Joint => ActionMode::sampled_joint(seed),
        }
    }
}

/// Runs one episode of `actor` (sampling actions from `seed`) under `rules` and returns its
/// samples.
pub fn rollout(space: Arc<PlanSpace>, cfg: EnvConfig, seed: u64, actor: Htp, device: Device, rules: &EpisodeRules) -> Result<Rollout, SimError> {
    run(space, cfg, seed, HtpPlanner::new(actor, device, action_mode(rules, &cfg, seed)), rules)
}

/// [`rollout`] with the actor's forwards batched across envs through `batcher`.
pub fn rollout_batched(space: Arc<PlanSpace>, cfg: EnvConfig, seed: u64, batcher: Arc<Batcher>, rules: &EpisodeRules) -> Result<Rollout, SimError> {
    run(space, cfg, seed, HtpPlanner::batched(batcher, action_mode(rules, &cfg, seed)), rules)
}

/// The action mode of an episode of `cfg`'s team under `rules`, its generator on the episode
/// seed's action stream.
fn action_mode(rules: &EpisodeRules, cfg: &EnvConfig, seed: u64) -> ActionMode {
    rules.sampling_for(cfg.n_agents).mode(seed ^ ACTION_STREAM)
}

fn run(space: Arc<PlanSpace>, cfg: EnvConfig, seed: u64, planner: HtpPlanner, rules: &EpisodeRules) -> Result<Rollout, SimError> {
    let mut env = Env::new(space, cfg, seed)?;
    let n = env.agents().len();
    let recorder: Recorder = Arc::new(Mutex::new(Vec::new()));
    let planner = planner.with_recorder(recorder.clone()).with_critic_global(rules.critic_global);
    let mut explorer = Explorer::with_replan(Box::new(planner), rules.replan);
    let mut shaper = RewardShaper::new(rules.rewards.clone());
    let mut decisions = Vec::new();
    let mut per_agent: Vec<Vec<Sample>> = vec![Vec::new(); n];
    let mut env_steps = 0u64;
    while !env.is_done() {
        let actions = explorer.act(&env);
        let fresh = crate::planner::drain(&recorder);
        for d in fresh {
            let index = decisions.len();
            let proximity = if d.acting.iter().all(|&a| a) {
                let goals: Vec<_> = explorer.goals().iter().flatten().copied().collect();
                shaper.proximity(&goals, env.tracker().coverage())
            } else {
                vec![0.0; n]
            };
            for (a, samples) in per_agent.iter_mut().enumerate().filter(|(a, _)| d.acting[*a]) {
                let terms = RewardTerms { proximity: proximity.get(a).copied().unwrap_or(0.0), ..RewardTerms::default() };
                samples.push(Sample { decision: index, agent: a, action: d.actions[a], log_prob: d.log_probs[a], terms, done: false });
            }
            decisions.push(d);
        }
        let report = env.step(&actions)?;
        env_steps += 1;
        for (samples, terms) in per_agent.iter_mut().zip(shaper.step(&report)) {
            if let Some(open) = samples.last_mut() {
                open.terms.add(&terms);
            }
        }
    }
    for samples in &mut per_agent {
        if let Some(last) = samples.last_mut() {
            last.done = true;
        }
    }
    // One more look at the state the episode ended in: the HTP records it as a decision,
    // whose observation is the tail (its goals are never acted on).
    explorer.plan_now(&env);
    let tail = crate::planner::drain(&recorder).pop().map(|d| d.observation);
    let rollout = Rollout::try_new(decisions, per_agent.into_iter().flatten().collect(), env.metrics(), env_steps)
        .map_err(|e| SimError::Config(format!("the episode made no valid rollout: {e}")))?;
    match tail {
        Some(t) => rollout.with_tail(t).map_err(|e| SimError::Config(format!("the episode's tail: {e}"))),
        None => Ok(rollout),
    }
}

/// Runs one episode driven by `teacher` under `replan` and returns its labelled decisions
/// (behaviour cloning data, observations of `architecture`), its metrics and the env steps it
/// took.
pub fn teacher_episode(
    space: Arc<PlanSpace>,
    cfg: EnvConfig,
    seed: u64,
    replan: Replan,
    teacher: Box<dyn mantm_common::planners::GlobalPlanner>,
    architecture: crate::config::Architecture,
) -> Result<(Vec<Decision>, EpisodeMetrics, u64), SimError> {
    let recorder: Recorder = Arc::new(Mutex::new(Vec::new()));
    labelled(space, cfg, seed, replan, Box::new(crate::imitation::Imitation::new(teacher, recorder.clone(), architecture)), &recorder)
}

/// Runs one episode driven by `actor` (decoded by `mode`) under `replan` with every decision
/// labelled by `teacher`'s choice on the actor's own states (DAgger data), its metrics and env
/// steps.
pub fn student_episode(
    space: Arc<PlanSpace>,
    cfg: EnvConfig,
    seed: u64,
    replan: Replan,
    (actor, device, mode): (Htp, Device, ActionMode),
    teacher: Box<dyn mantm_common::planners::GlobalPlanner>,
) -> Result<(Vec<Decision>, EpisodeMetrics, u64), SimError> {
    let recorder: Recorder = Arc::new(Mutex::new(Vec::new()));
    let planner = HtpPlanner::new(actor, device, mode).with_recorder(recorder.clone()).with_teacher(teacher);
    labelled(space, cfg, seed, replan, Box::new(planner), &recorder)
}

/// Runs `planner`, which records labelled decisions into `recorder`, to the horizon.
fn labelled(
    space: Arc<PlanSpace>,
    cfg: EnvConfig,
    seed: u64,
    replan: Replan,
    planner: Box<dyn mantm_common::planners::GlobalPlanner>,
    recorder: &Recorder,
) -> Result<(Vec<Decision>, EpisodeMetrics, u64), SimError> {
    let mut env = Env::new(space, cfg, seed)?;
    let mut explorer = Explorer::with_replan(planner, replan);
    let metrics = mantm_common::policy::run_to_horizon(&mut env, &mut explorer, |_| {})?;
    Ok((crate::planner::drain(recorder), metrics, u64::from(env.tracker().step())))
}

impl Rollout {
    /// A valid episode of `decisions` full-team decisions on synthetic observations of `sizes`
    /// (every agent acts at every decision, uniform log-probabilities, small rewards), for
    /// benchmarks and load tests; the same seed gives the same episode. An error for sizes no
    /// rollout can have (no decisions, or more env steps than the longest horizon).
    pub fn synthetic(sizes: crate::observation::SyntheticSizes, decisions: usize, seed: u64) -> Result<Self, RolloutError> {
        let a = sizes.agents;
        let decisions: Vec<Decision> = (0..decisions)
            .map(|k| {
                let observation = HtpObservation::synthetic(sizes, seed.wrapping_add(k as u64));
                let g = observation.n_ghosts().max(1);
                let actions = (0..a).map(|i| ((k * 7 + i * 3) % g) as u32).collect();
                Decision { step: (k * 15) as u32, observation, acting: vec![true; a], actions, log_probs: vec![-(g as f32).ln(); a], regions: Vec::new() }
            })
            .collect();
        let samples = (0..a)
            .flat_map(|agent| {
                let last = decisions.len().saturating_sub(1);
                decisions.iter().enumerate().map(move |(i, d)| Sample {
                    decision: i,
                    agent,
                    action: d.actions[agent],
                    log_prob: d.log_probs[agent],
                    terms: RewardTerms { individual: 0.01 * (i % 5) as f64, team: 0.02, bonus: 0.0, time: -0.01, proximity: 0.0, overlap: 0.0 },
                    done: i == last,
                })
            })
            .collect();
        let env_steps = (decisions.len() * 15) as u64;
        let metrics = EpisodeMetrics { steps: env_steps as u32, coverage: 0.5, mutual_overlap: 0.2, reached_target: false };
        Self::try_new(decisions, samples, metrics, env_steps)?.with_tail(HtpObservation::synthetic(sizes, seed.wrapping_add(u64::MAX / 2)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mantm_common::floorplan::procedural::{ProceduralConfig, generate};
    use crate::planner::{drain, fresh_model};
    use crate::registry::planner_by_name as by_name;

    /// An episode sampled by the untrained HTP on the flex device under `rules`.
    fn sampled_rollout(space: &Arc<PlanSpace>, cfg: EnvConfig, seed: u64, rules: &EpisodeRules) -> Rollout {
        rollout(space.clone(), cfg, seed, fresh_model().actor.clone(), Device::flex(), rules).expect("rollout")
    }

    /// DAgger episodes: the HTP drives exactly as without a teacher, and each decision carries
    /// the teacher's label for the HTP's own state rather than the HTP's choice.
    #[test]
    fn student_episodes_are_driven_by_the_student_and_labelled_by_the_teacher() {
        let space = Arc::new(PlanSpace::new(generate(21, &ProceduralConfig::default()).expect("plan")).expect("space"));
        let cfg = EnvConfig { n_agents: 2, horizon: 90, ..EnvConfig::default() };
        let student = || (fresh_model().actor.clone(), Device::flex(), ActionMode::EVALUATION);
        let teacher = || by_name("nearest", 0).expect("planner");
        let (labelled, metrics, steps) = student_episode(space.clone(), cfg, 3, Replan::default(), student(), teacher()).expect("student episode");

        let recorder: Recorder = Arc::new(Mutex::new(Vec::new()));
        let (actor, device, mode) = student();
        let mut explorer = Explorer::new(Box::new(HtpPlanner::new(actor, device, mode).with_recorder(recorder.clone())));
        let mut env = Env::new(space.clone(), cfg, 3).expect("env");
        let alone = mantm_common::policy::run_to_horizon(&mut env, &mut explorer, |_| {}).expect("episode");
        let own = drain(&recorder);
        assert_eq!((metrics, steps), (alone, u64::from(env.tracker().step())), "the teacher must not drive");
        assert_eq!(labelled.len(), own.len());
        assert!(labelled.iter().zip(&own).all(|(l, o)| l.observation == o.observation && l.acting == o.acting));
        assert!(labelled.iter().zip(&own).any(|(l, o)| l.actions != o.actions), "labels are the student's own choices");

        // At the first decision both episodes are in the same state: the labels are the teacher's.
        let (taught, _, _) = teacher_episode(space, cfg, 3, Replan::default(), teacher(), crate::config::Architecture::Htp).expect("teacher episode");
        assert_eq!(labelled[0].observation, taught[0].observation);
        assert_eq!(labelled[0].actions, taught[0].actions);
    }

    /// A rollout's tail is the state after its last env step: a valid observation of the
    /// team, with the episode's progress at the horizon, taken without changing the episode.
    #[test]
    fn a_rollout_ends_with_the_observation_of_its_last_state() {
        let space = Arc::new(PlanSpace::new(generate(22, &ProceduralConfig::default()).expect("plan")).expect("space"));
        let cfg = EnvConfig { n_agents: 2, horizon: 50, ..EnvConfig::default() };
        let run = || sampled_rollout(&space, cfg, 4, &EpisodeRules::default());
        let r = run();
        let tail = r.tail().expect("a tail");
        assert_eq!(tail.n_agents(), 2);
        let last = &r.decisions().last().expect("decisions").observation;
        assert!(tail.globals[1] > last.globals[1], "later progress than the last decision's");
        assert!((f64::from(tail.globals[1]) - 1.0).abs() < 1e-6, "progress at the horizon is 1: {}", tail.globals[1]);
        let again = run();
        assert_eq!((again.decisions(), again.samples(), again.tail()), (r.decisions(), r.samples(), r.tail()), "the same seed gives the same rollout");
    }

    /// Under [`Sampling::Joint`] team decisions are drawn in distinct regions: they carry
    /// region labels, the agents' ghosts lie in distinct open regions, the recorded joint
    /// log-probability is the network's product conditioned on them (recomputed here from the
    /// labels), and the same seed repeats the rollout. Independent sampling records no labels,
    /// nor do teams smaller than `joint_from_agents`.
    #[test]
    fn joint_sampling_draws_team_choices_apart_with_their_joint_log_probs() {
        let space = Arc::new(PlanSpace::new(generate(23, &ProceduralConfig::default()).expect("plan")).expect("space"));
        let cfg = EnvConfig { n_agents: 3, horizon: 120, ..EnvConfig::default() };
        let run = |sampling| {
            sampled_rollout(&space, cfg, 5, &EpisodeRules { sampling, ..EpisodeRules::default() })
        };
        assert!(run(Sampling::Independent).decisions().iter().all(|d| d.regions.is_empty()));
        let r = run(Sampling::Joint);
        let joint: Vec<&Decision> = r.decisions().iter().filter(|d| !d.regions.is_empty()).collect();
        assert!(joint.iter().any(|d| d.acting.iter().all(|&a| a)), "team decisions are drawn apart");
        assert!(joint.iter().any(|d| d.open_regions() > d.acting.len()), "team draws choose among more regions than agents");
        for d in joint {
            let g = d.observation.n_ghosts();
            let batch = crate::HtpBatch::new(&[&d.observation], &Device::flex()).expect("batch");
            let lp = fresh_model().actor.forward(&batch).log_probs.into_data().try_to_vec::<f32>().expect("f32");
            let acting: Vec<usize> = (0..d.acting.len()).filter(|&a| d.acting[a]).collect();
            let rows: Vec<&[f32]> = acting.iter().map(|&a| &lp[a * g..(a + 1) * g]).collect();
            let z = mantm_common::distinct::DistinctRegions::new(crate::planner::region_masses(&rows, &d.regions, d.open_regions())).expect("a distribution").normaliser();
            let expected = acting.iter().map(|&a| f64::from(lp[a * g + d.actions[a] as usize])).sum::<f64>() - z.ln();
            for &a in &acting {
                assert!((f64::from(d.log_probs[a]) - expected).abs() < 1e-3, "agent {a}: {} against {expected}", d.log_probs[a]);
            }
            let labels: Vec<u32> = acting.iter().map(|&a| d.regions[d.actions[a] as usize]).collect();
            assert!(labels.iter().all(|&l| l > 0) && (1..labels.len()).all(|i| !labels[..i].contains(&labels[i])), "regions {labels:?}");
        }
        assert_eq!(run(Sampling::Joint).decisions(), r.decisions(), "the same seed gives the same rollout");
        let larger_only = EpisodeRules { sampling: Sampling::Joint, joint_from_agents: 4, ..EpisodeRules::default() };
        let three = sampled_rollout(&space, cfg, 5, &larger_only);
        assert_eq!(three.decisions(), run(Sampling::Independent).decisions(), "teams under `joint_from_agents` draw independently");
        let four = sampled_rollout(&space, EnvConfig { n_agents: 4, ..cfg }, 5, &larger_only);
        assert!(four.decisions().iter().any(|d| !d.regions.is_empty()), "teams of `joint_from_agents` draw jointly");
    }

    /// A run's replan rule reaches every kind of training episode: sampled rollouts, teacher
    /// episodes and DAgger episodes take other decisions under `reached` than under `spent`,
    /// and each rule repeats. (Under `reached` the sampled and teacher episodes decide less
    /// often, as agents keep goals whose surroundings were seen; a fresh student's count can go
    /// either way, since the episodes part after the first spent goal.)
    #[test]
    fn training_episodes_replan_by_the_runs_rule() {
        let space = Arc::new(PlanSpace::new(generate(24, &ProceduralConfig::default()).expect("plan")).expect("space"));
        let cfg = EnvConfig { n_agents: 3, horizon: 150, ..EnvConfig::default() };
        let sampled = |replan| {
            sampled_rollout(&space, cfg, 6, &EpisodeRules { replan, ..EpisodeRules::default() }).decisions().to_vec()
        };
        let taught = |replan| teacher_episode(space.clone(), cfg, 6, replan, by_name("nearest", 0).expect("planner"), crate::config::Architecture::Htp).expect("teacher episode").0;
        let student = |replan| {
            let actor = (fresh_model().actor.clone(), Device::flex(), ActionMode::EVALUATION);
            student_episode(space.clone(), cfg, 6, replan, actor, by_name("nearest", 0).expect("planner")).expect("student episode").0
        };
        // Each kind, and whether it decides less often under `reached`.
        let kinds = [("rollout", &sampled as &dyn Fn(Replan) -> Vec<Decision>, true), ("teacher", &taught, true), ("student", &student, false)];
        for (kind, episode, fewer_when_reached) in kinds {
            let (reached, spent) = (episode(Replan::Reached), episode(Replan::Spent));
            assert_ne!(reached, spent, "{kind}: the rule changes the decisions");
            assert_eq!(episode(Replan::Reached), reached, "{kind}: the same seed and rule repeat");
            if fewer_when_reached {
                assert!(reached.len() < spent.len(), "{kind}: {} decisions under `reached`, {} under `spent`", reached.len(), spent.len());
            }
        }
    }

    /// A 120-step rollout of `architecture`'s fresh network on a procedural plan (N = 3) with
    /// `rewards`, after checking that its decisions are valid and the same seed repeats it
    /// exactly.
    fn fresh_rollout(architecture: crate::config::Architecture, rewards: &RewardConfig) -> (Arc<PlanSpace>, EnvConfig, Rollout) {
        let rules = EpisodeRules { rewards: rewards.clone(), ..EpisodeRules::default() };
        let space = Arc::new(PlanSpace::new(generate(23, &ProceduralConfig::default()).expect("plan")).expect("space"));
        let cfg = EnvConfig { n_agents: 3, horizon: 120, ..EnvConfig::default() };
        let run = || {
            let actor = crate::planner::fresh_model_of(architecture).actor.clone();
            rollout(space.clone(), cfg, 5, actor, Device::flex(), &rules).expect("rollout")
        };
        let r = run();
        assert!(r.decisions().len() >= 2 && !r.samples().is_empty());
        for d in r.decisions() {
            d.observation.validate().expect("a valid observation");
        }
        let again = run();
        assert_eq!((again.decisions(), again.samples()), (r.decisions(), r.samples()), "the same seed gives the same rollout");
        (space, cfg, r)
    }

    /// Runs `planner`, which must be named `name`, for one episode of [`fresh_rollout`]'s plan
    /// and seed, and checks that the team explores: the first step sees 4 % of this plan.
    fn explores(planner: HtpPlanner, name: &str, space: Arc<PlanSpace>, cfg: EnvConfig) {
        assert_eq!(mantm_common::planners::GlobalPlanner::name(&planner), name);
        let mut explorer = Explorer::new(Box::new(planner));
        let mut env = Env::new(space, cfg, 5).expect("env");
        let metrics = mantm_common::policy::run_to_horizon(&mut env, &mut explorer, |_| {}).expect("episode");
        assert!(metrics.coverage > 0.2, "the team explores: coverage {}", metrics.coverage);
    }

    /// NCM end to end: its rollouts decide among the merged map's frontiers, with no memory,
    /// valid for the learner and reproducible; its evaluation planner gives the team distinct
    /// frontiers at each team decision and explores.
    #[test]
    fn ncm_decides_among_frontiers_in_rollouts_and_evaluation() {
        use crate::config::Architecture;
        let (space, cfg, r) = fresh_rollout(Architecture::Ncm, &RewardConfig::default());
        for d in r.decisions() {
            let o = &d.observation;
            assert!(o.agent_history.is_empty() && o.main_history.is_empty() && o.ghost_history.is_empty(), "NCM has no memory");
            assert_eq!((&o.main, &o.agent_main_distance), (&o.ghosts, &o.agent_ghost_distance), "frontiers are their own main nodes");
            assert!(o.ghost_parent.iter().enumerate().all(|(j, &p)| p as usize == j));
        }

        // Untrained NCM weights from ten seeds reach 32–46 %.
        explores_apart(Architecture::Ncm, space, cfg);
    }

    /// [`explores`] with `architecture`'s fresh evaluation planner, which must give the team
    /// distinct candidates at each team decision (N = 3).
    fn explores_apart(architecture: crate::config::Architecture, space: Arc<PlanSpace>, cfg: EnvConfig) {
        let recorder: Recorder = Arc::new(Mutex::new(Vec::new()));
        let actor = crate::planner::fresh_model_of(architecture).actor.clone();
        explores(HtpPlanner::new(actor, Device::flex(), ActionMode::EVALUATION).with_recorder(recorder.clone()), architecture.name(), space, cfg);
        let team: Vec<Decision> = drain(&recorder).into_iter().filter(|d| d.acting.iter().all(|&a| a) && d.observation.n_ghosts() >= 3).collect();
        assert!(!team.is_empty());
        for d in &team {
            let mut chosen = d.actions.clone();
            chosen.sort_unstable();
            chosen.dedup();
            assert_eq!(chosen.len(), 3, "a team decision sends the agents to distinct candidates: {:?}", d.actions);
        }
    }

    /// ANS-Merge end to end: its rollouts carry a map image per agent and one candidate per
    /// goal region, valid for the learner and reproducible; its evaluation planner explores.
    #[test]
    fn ans_merge_decides_among_goal_regions_from_map_images() {
        use crate::config::Architecture;
        use crate::observation::{GOAL_CELLS, MAP_VALUES};
        let (space, cfg, r) = fresh_rollout(Architecture::AnsMerge, &RewardConfig::default());
        assert!(r.samples().iter().all(|s| s.terms.overlap == 0.0), "no overlap penalty unless configured");
        for d in r.decisions() {
            let o = &d.observation;
            assert_eq!((o.n_ghosts(), o.maps.len()), (GOAL_CELLS, 3 * MAP_VALUES));
            assert!(o.agent_history.is_empty() && o.ghost_history.is_empty(), "ANS-Merge has no graph memory");
            let images: Vec<&[u8]> = o.maps.chunks(MAP_VALUES).collect();
            assert!(images.iter().all(|i| i.iter().any(|&v| v > 0)), "every image shows some map");
            assert_ne!(images[0], images[1], "each agent has its own image");
        }

        let actor = crate::planner::fresh_model_of(Architecture::AnsMerge).actor.clone();
        explores(HtpPlanner::new(actor, Device::flex(), ActionMode::EVALUATION), "ans-merge", space, cfg);
    }

    /// MAANS end to end: its rollouts carry the map images and goal regions and, with MAANS's
    /// rewards, the overlap penalty; its evaluation planner sends the team to distinct regions
    /// and explores.
    #[test]
    fn maans_decides_among_goal_regions_with_its_overlap_penalty() {
        use crate::config::Architecture;
        use crate::observation::{GOAL_CELLS, MAP_VALUES};
        let rewards = RewardConfig { overlap_per_m2: 0.02, ..RewardConfig::default() };
        let (space, cfg, r) = fresh_rollout(Architecture::Maans, &rewards);
        assert!(r.decisions().iter().all(|d| (d.observation.n_ghosts(), d.observation.maps.len()) == (GOAL_CELLS, 3 * MAP_VALUES)));
        assert!(r.samples().iter().all(|s| s.terms.overlap <= 0.0));
        assert!(r.samples().iter().any(|s| s.terms.overlap < 0.0), "agents spawned together share what they see");
        explores_apart(Architecture::Maans, space, cfg);
    }
}
