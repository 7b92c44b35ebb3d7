//! Every planner and policy name, at the top of the layers: the baselines of
//! [`mantm_common::planners`], the HTP's names and `ghosts:<planner>`, plus the map-free
//! walkers. Everything that takes a `--planner` or a policy name comes through here.

use crate::checkpoint::CheckpointError;
use crate::config::Architecture;
use crate::planner::HtpPlanner;
use mantm_common::episodes::{EpisodesError, EpisodeOutcome, EpisodeSpec, run_episodes};
use mantm_common::planners::{Explorer, GlobalPlanner, Replan, baseline, on_ghosts};
use mantm_common::policy::{ActionPolicy, BounceWalker, RandomActions};
use mantm_common::sim::{EnvConfig, PlanSpace};
use burn::tensor::Device;
use std::sync::Arc;

/// The planner name that loads the shipped HTP weights (the default of `render`).
pub const SHIPPED_HTP: &str = Architecture::Htp.name();

/// The learned planners with shipped weights (one per [`Architecture`]), which `eval --planner
/// all` and the Evaluation service's list set beside the baselines.
pub const SHIPPED_LEARNED: [&str; Architecture::ALL.len()] = Architecture::NAMES;

/// What follows a network's name for its untrained weights, as in `htp:fresh`.
pub const FRESH: &str = "fresh";

/// Where the weights of a learned planner's name come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LearnedWeights<'a> {
    /// `NAME`: the shipped weights.
    Shipped,
    /// `NAME:fresh`: the untrained network.
    Fresh,
    /// `NAME:PATH`: a weight file.
    File(&'a str),
}

/// A learned planner's name split into its network and weights (`NAME`, `NAME:fresh`,
/// `NAME:PATH` for a network of [`Architecture`]); `None` for every other name. The registry
/// and the Evaluation service (which refuses files) read names through it.
pub fn learned_name(name: &str) -> Option<(Architecture, LearnedWeights<'_>)> {
    if let Ok(architecture) = name.parse::<Architecture>() {
        return Some((architecture, LearnedWeights::Shipped));
    }
    let (network, rest) = name.split_once(':')?;
    let weights = if rest == FRESH { LearnedWeights::Fresh } else { LearnedWeights::File(rest) };
    Some((network.parse::<Architecture>().ok()?, weights))
}

/// A planner or policy that cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// The name is not known.
    #[error("unknown planner `{0}`; known: nearest, utility, coscan, voronoi, tf, random, oracle, tour (privileged teachers), htp, htp:PATH, htp:fresh, ncm, ncm:PATH, ncm:fresh, ans-merge, ans-merge:PATH, ans-merge:fresh, maans, maans:PATH, maans:fresh, ghosts:<planner>, walker, random-actions")]
    Unknown(String),
    /// An HTP weight file could not be used.
    #[error("planner `{name}`: {source}")]
    Weights {
        /// The planner name.
        name: String,
        /// Why the weights failed.
        source: CheckpointError,
    },
}

/// Builds a global planner by name, seeded: a baseline, `htp`, `ncm`, `ans-merge` or `maans` (the
/// shipped weights, see [`crate::planner::shipped_weights_of`]), `htp:PATH` (HTP with weights
/// from a safetensors file, greedy), `htp:fresh` (HTP with the fixed untrained weights of
/// [`crate::planner::fresh_model`]), `ncm:PATH` / `ncm:fresh`, `ans-merge:PATH` /
/// `ans-merge:fresh` and `maans:PATH` / `maans:fresh` (those baselines with weights from a file that must hold their network,
/// or fresh ones) or `ghosts:<name>` (that planner on ghost nodes). The networks run on the CPU ([`planner_on`] picks the device).
pub fn planner_by_name(name: &str, seed: u64) -> Result<Box<dyn GlobalPlanner>, PlannerError> {
    planner_on(name, seed, &Device::flex())
}

/// [`planner_by_name`] with the HTP's network on `device`.
pub fn planner_on(name: &str, seed: u64, device: &Device) -> Result<Box<dyn GlobalPlanner>, PlannerError> {
    let weights = |source| PlannerError::Weights { name: name.to_string(), source };
    if let Some((architecture, source)) = learned_name(name) {
        return Ok(Box::new(match source {
            LearnedWeights::Shipped => HtpPlanner::shipped(architecture, device).map_err(weights)?,
            LearnedWeights::Fresh => HtpPlanner::fresh(architecture, device),
            LearnedWeights::File(path) => HtpPlanner::from_file(architecture, std::path::Path::new(path), device).map_err(weights)?,
        }));
    }
    if let Some(inner) = name.strip_prefix(on_ghosts::PREFIX) {
        return Ok(Box::new(on_ghosts::OnGhosts::new(planner_on(inner, seed, device)?)));
    }
    baseline(name, seed).ok_or_else(|| PlannerError::Unknown(name.to_string()))
}

/// Builds an action policy by name, seeded: `walker`, `random-actions`, or any planner of
/// [`planner_by_name`] driving FMM local planners ([`Explorer`], the default [`Replan`] rule),
/// the HTP on the CPU.
pub fn policy_by_name(name: &str, seed: u64) -> Result<Box<dyn ActionPolicy + Send>, PlannerError> {
    policy_on(&NamedPolicy { name, device: &Device::flex(), replan: Replan::default() }, seed)
}

/// A policy by name and how it runs: what `eval`, `report` and the actor's dry run choose.
#[derive(Debug, Clone, Copy)]
pub struct NamedPolicy<'a> {
    /// Any name of [`policy_by_name`].
    pub name: &'a str,
    /// Where a network's forwards run.
    pub device: &'a Device,
    /// When an [`Explorer`]'s agents replan between global steps.
    pub replan: Replan,
}

/// The `--replan` flag, shared by `mantm eval`, `mantm render` and the actor's dry run.
#[cfg(feature = "clap")]
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct ReplanArgs {
    /// When an agent takes a new goal between global steps: `spent` (once it is reached, or the
    /// team has seen everything within 1.5 m of it) or `reached` (only once reached, the rule
    /// before 2026-12-21). In `mantm-actor`, local mode only.
    #[arg(long = "replan", value_name = "REPLAN", default_value_t, env = "MANTM_REPLAN")]
    pub rule: Replan,
}

/// [`policy_by_name`] as `policy` says.
pub fn policy_on(policy: &NamedPolicy<'_>, seed: u64) -> Result<Box<dyn ActionPolicy + Send>, PlannerError> {
    Ok(match policy.name {
        "walker" => Box::new(BounceWalker::new(seed)),
        "random-actions" => Box::new(RandomActions::new(seed)),
        other => Box::new(Explorer::with_replan(planner_on(other, seed, policy.device)?, policy.replan)),
    })
}

/// Runs every spec with the named policy (checked once before any episode starts); `horizon`
/// `None` picks the paper's horizon per plan. `on_done` is called once per finished episode
/// (from worker threads).
pub fn run_named(
    spaces: &[Arc<PlanSpace>],
    specs: &[EpisodeSpec],
    policy: &NamedPolicy<'_>,
    base: EnvConfig,
    horizon: Option<u32>,
    on_done: &(dyn Fn(&EpisodeOutcome) + Sync),
) -> Result<Vec<EpisodeOutcome>, EpisodesError> {
    let make = |seed| policy_on(policy, seed).map_err(|e| EpisodesError::Policy(Box::new(e)));
    make(0)?;
    run_episodes(spaces, specs, &make, base, horizon, on_done)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_resolves_and_unknown_names_say_which() {
        for name in mantm_common::planners::PLANNER_NAMES.iter().copied().chain(["oracle", "tour", "ghosts:coscan", "htp:fresh", "ncm:fresh", "ans-merge:fresh", "maans:fresh", "htp", "ncm", "ans-merge", "maans"]) {
            assert!(planner_by_name(name, 0).is_ok(), "{name}");
        }
        assert!(matches!(planner_by_name("ghosts:nope", 0), Err(PlannerError::Unknown(n)) if n == "nope"));
        assert!(matches!(policy_by_name("nope", 0), Err(PlannerError::Unknown(n)) if n == "nope"));
        assert!(policy_by_name("walker", 0).is_ok() && policy_by_name("random-actions", 0).is_ok());
        assert!(matches!(planner_by_name("htp:/no/such/file.safetensors", 0), Err(PlannerError::Weights { .. })));
        assert_eq!(planner_by_name("ncm:fresh", 0).expect("ncm").name(), "ncm");
        assert_eq!(planner_by_name("ncm", 0).expect("ncm").name(), "ncm");
        assert_eq!(planner_by_name("htp", 0).expect("htp").name(), "htp");
        assert_eq!(planner_by_name("ans-merge", 0).expect("ans-merge").name(), "ans-merge");
        assert_eq!(planner_by_name("maans", 0).expect("maans").name(), "maans");
        assert_eq!(SHIPPED_LEARNED, ["htp", "ncm", "ans-merge", "maans"]);
        assert_eq!(learned_name("maans:x.safetensors"), Some((Architecture::Maans, LearnedWeights::File("x.safetensors"))));
        assert_eq!(learned_name("ncm"), Some((Architecture::Ncm, LearnedWeights::Shipped)));
        assert_eq!(learned_name("ans-merge:fresh"), Some((Architecture::AnsMerge, LearnedWeights::Fresh)));
        assert_eq!(learned_name("htp:a:b.safetensors"), Some((Architecture::Htp, LearnedWeights::File("a:b.safetensors"))));
        assert_eq!(learned_name("ghosts:coscan"), None);
        assert_eq!(learned_name("htp@latest"), None);
    }
}
