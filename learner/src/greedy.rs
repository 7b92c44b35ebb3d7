//! The fixed greedy evaluation set of a training run: the same seeded episodes after every few
//! updates (and after each warm-start round), so the curve compares like with like.

use burn::tensor::Device;
use mantm_common::planners::{Explorer, Replan};
use mantm_common::policy::run_to_horizon;
use mantm_common::render::Overlay;
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use mantm_htp::{ActionMode, Htp, HtpPlanner};
use rayon::prelude::*;
use std::sync::Arc;

/// Team size of the evaluation episodes.
pub const EVAL_TEAM_SIZE: usize = 3;
/// Seed of the first evaluation episode (apart from training and warm-start seeds).
const EVAL_SEED: u64 = 1_000_000;

/// Means over the greedy evaluation set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// Steps to 90 % coverage (the horizon when not reached).
    pub steps: f64,
    /// Coverage at the horizon.
    pub coverage: f64,
    /// Episode horizon (plans may have their own).
    pub horizon: f64,
}

/// `agents` on `space` for `horizon` env steps, or the plan's default horizon when it is 0.
pub fn episode_config(space: &PlanSpace, agents: usize, horizon: u32) -> EnvConfig {
    let horizon = if horizon == 0 { mantm_common::sim::default_horizon(space.plan()) } else { horizon };
    EnvConfig { n_agents: agents, horizon, ..EnvConfig::default() }
}

/// Greedy episodes of `actor` on the fixed evaluation set (`episodes` seeded episodes cycling
/// through `spaces`, [`EVAL_TEAM_SIZE`] agents, the run's `replan` rule), averaged.
pub fn evaluate(actor: &Htp, spaces: &[Arc<PlanSpace>], episodes: u64, horizon: u32, replan: Replan) -> anyhow::Result<Evaluation> {
    Ok(evaluate_drawing(actor, spaces, episodes, horizon, replan, false)?.0)
}

/// [`evaluate`], and with `picture` a PNG of the set's first episode at its end as `mantm
/// render` draws it (none when drawing failed: the failure is logged, the evaluation stands).
pub fn evaluate_drawing(actor: &Htp, spaces: &[Arc<PlanSpace>], episodes: u64, horizon: u32, replan: Replan, picture: bool) -> anyhow::Result<(Evaluation, Option<Vec<u8>>)> {
    let agents = EVAL_TEAM_SIZE;
    let results: Vec<(Evaluation, Option<Vec<u8>>)> = (0..episodes)
        .into_par_iter()
        .map(|i| -> anyhow::Result<(Evaluation, Option<Vec<u8>>)> {
            let space = spaces[i as usize % spaces.len()].clone();
            let cfg = episode_config(&space, agents, horizon);
            let mut env = Env::new(space, cfg, EVAL_SEED + i)?;
            let mut explorer = Explorer::with_replan(Box::new(HtpPlanner::new(actor.clone(), Device::flex(), ActionMode::EVALUATION)), replan);
            let m = run_to_horizon(&mut env, &mut explorer, |_| {})?;
            let png = (picture && i == 0).then(|| draw(&env, &explorer, EVAL_SEED + i)).flatten();
            Ok((Evaluation { steps: f64::from(m.steps), coverage: m.coverage, horizon: f64::from(cfg.horizon) }, png))
        })
        .collect::<anyhow::Result<_>>()?;
    let n = results.len().max(1) as f64;
    let mean = |f: fn(&Evaluation) -> f64| results.iter().map(|(e, _)| f(e)).sum::<f64>() / n;
    let evaluation = Evaluation { steps: mean(|e| e.steps), coverage: mean(|e| e.coverage), horizon: mean(|e| e.horizon) };
    Ok((evaluation, results.into_iter().find_map(|(_, png)| png)))
}

/// The episode's picture, titled like `mantm render`'s.
fn draw(env: &Env, explorer: &Explorer, seed: u64) -> Option<Vec<u8>> {
    let title = mantm_common::render::episode_title(env, seed, "greedy evaluation");
    mantm_common::render::render_png_bytes(env, &title, &Overlay::of_explorer(env, explorer))
        .map_err(|e| tracing::warn!(error = %e, "the evaluation episode was not drawn"))
        .ok()
}
