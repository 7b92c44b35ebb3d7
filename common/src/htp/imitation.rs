//! [`Imitation`]: a teacher planner driving the team while the HTP's observation is recorded
//! with the teacher's choice as a label (the ghost nearest to each teacher goal), for a
//! behaviour-cloning warm start before MAPPO.

use super::features::{EpisodeProgress, History, follow, observe};
use super::planner::{Decision, Recorder};
use crate::grid::Cell;
use crate::planners::{GlobalPlanner, PlanContext};
use crate::sim::Env;
use crate::topo::TopoMap;

/// A teacher planner whose decisions are recorded as HTP observations with labels.
pub struct Imitation {
    teacher: Box<dyn GlobalPlanner>,
    topo: Option<TopoMap>,
    history: History,
    episode: EpisodeProgress,
    step: u32,
    record: Recorder,
}

impl Imitation {
    /// Records `teacher`'s full-team decisions into `record`.
    pub fn new(teacher: Box<dyn GlobalPlanner>, record: Recorder) -> Self {
        Self { teacher, topo: None, history: History::default(), episode: EpisodeProgress { coverage: 0.0, progress: 0.0 }, step: 0, record }
    }
}

impl GlobalPlanner for Imitation {
    fn name(&self) -> &'static str {
        self.teacher.name()
    }

    fn observe(&mut self, env: &Env) {
        self.teacher.observe(env);
        (self.step, self.episode) = follow(&mut self.topo, env);
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let goals = self.teacher.plan(ctx);
        let Some(topo) = self.topo.as_mut() else { return goals };
        topo.prune_ghosts(ctx.maps.merged());
        let Some((observation, candidates)) = observe(topo, &self.history, ctx, self.episode) else { return goals };
        let n = ctx.n_agents();
        let mut actions = vec![0u32; n];
        for (a, goal) in goals.iter().enumerate() {
            let (gx, gy) = goal.centre_m();
            let nearest = candidates
                .ghosts_m
                .iter()
                .enumerate()
                .min_by(|x, y| (x.1.0 - gx).hypot(x.1.1 - gy).total_cmp(&(y.1.0 - gx).hypot(y.1.1 - gy)))
                .map_or(0, |(j, _)| j);
            actions[a] = nearest as u32;
            let here = (ctx.poses[a].x_m, ctx.poses[a].y_m);
            self.history.push(here, candidates.parents_m[nearest], candidates.ghosts_m[nearest], n);
        }
        let decision = Decision { step: self.step, observation, acting: vec![true; n], actions, log_probs: vec![0.0; n] };
        self.record.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push(decision);
        goals
    }

    fn replan_agent(&mut self, ctx: &mut PlanContext<'_>, agent: usize) -> Cell {
        self.teacher.replan_agent(ctx, agent)
    }

    fn topo_map(&self) -> Option<&TopoMap> {
        self.topo.as_ref()
    }
}
