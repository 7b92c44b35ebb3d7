//! [`Imitation`]: a teacher planner driving the team while the HTP's observation is recorded
//! with the teacher's choice as a label (the ghost nearest to each teacher goal), for a
//! behaviour-cloning warm start before MAPPO. [`Candidates::label`](crate::features::Candidates::label) is that choice, also used to
//! label the HTP's own decisions (DAgger, [`HtpPlanner::with_teacher`](crate::HtpPlanner::with_teacher)).

use crate::config::Architecture;
use crate::features::EpisodeView;
use crate::planner::{Decision, Recorder, record};
use mantm_common::grid::Cell;
use mantm_common::planners::{GlobalPlanner, PlanContext};
use mantm_common::sim::Env;
use mantm_common::topo::TopoMap;

/// A teacher planner whose decisions are recorded as HTP observations with labels.
pub struct Imitation {
    teacher: Box<dyn GlobalPlanner>,
    view: EpisodeView,
    record: Recorder,
}

impl Imitation {
    /// Records `teacher`'s full-team decisions into `record`, as observations of `architecture`.
    pub fn new(teacher: Box<dyn GlobalPlanner>, record: Recorder, architecture: Architecture) -> Self {
        Self { teacher, view: EpisodeView::new(architecture), record }
    }
}

impl GlobalPlanner for Imitation {
    fn name(&self) -> &'static str {
        self.teacher.name()
    }

    fn observe(&mut self, env: &Env) {
        self.teacher.observe(env);
        self.view.follow(env);
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let goals = self.teacher.plan(ctx);
        let Some((observation, candidates)) = self.view.observe(ctx) else { return goals };
        let n = ctx.n_agents();
        let mut actions = vec![0u32; n];
        for (a, &goal) in goals.iter().enumerate() {
            let nearest = candidates.label(goal);
            actions[a] = nearest as u32;
            self.view.commit(ctx, &candidates, a, nearest);
        }
        record(&self.record, Decision { step: self.view.step(), observation, acting: vec![true; n], actions, log_probs: vec![0.0; n], regions: Vec::new() });
        goals
    }

    fn replan_agent(&mut self, ctx: &mut PlanContext<'_>, agent: usize) -> Cell {
        self.teacher.replan_agent(ctx, agent)
    }

    fn topo_map(&self) -> Option<&TopoMap> {
        self.view.topo()
    }
}
