//! [`Imitation`]: a teacher planner driving the team while the HTP's observation is recorded
//! with the teacher's choice as a label (the ghost nearest to each teacher goal), for a
//! behaviour-cloning warm start before MAPPO. [`label`] is that choice, also used to label the
//! HTP's own decisions (DAgger, [`HtpPlanner::with_teacher`](super::HtpPlanner::with_teacher)).

use super::features::{Candidates, EpisodeView};
use super::planner::{Decision, Recorder, record};
use crate::grid::Cell;
use crate::planners::{GlobalPlanner, PlanContext};
use crate::sim::Env;
use crate::topo::TopoMap;

/// The ghost standing for a teacher's `goal`: the candidate nearest to it (0 when none).
pub fn label(candidates: &Candidates, goal: Cell) -> usize {
    nearest_ghost(&candidates.ghosts_m, goal).unwrap_or(0)
}

/// Index of the ghost position nearest to `goal` (straight line); `None` when there is none.
pub fn nearest_ghost(ghosts_m: &[(f64, f64)], goal: Cell) -> Option<usize> {
    let (gx, gy) = goal.centre_m();
    ghosts_m
        .iter()
        .enumerate()
        .min_by(|x, y| (x.1.0 - gx).hypot(x.1.1 - gy).total_cmp(&(y.1.0 - gx).hypot(y.1.1 - gy)))
        .map(|(j, _)| j)
}

/// A teacher planner whose decisions are recorded as HTP observations with labels.
pub struct Imitation {
    teacher: Box<dyn GlobalPlanner>,
    view: EpisodeView,
    record: Recorder,
}

impl Imitation {
    /// Records `teacher`'s full-team decisions into `record`.
    pub fn new(teacher: Box<dyn GlobalPlanner>, record: Recorder) -> Self {
        Self { teacher, view: EpisodeView::default(), record }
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
            let nearest = label(&candidates, goal);
            actions[a] = nearest as u32;
            self.view.commit(ctx, &candidates, a, nearest);
        }
        record(&self.record, Decision { step: self.view.step(), observation, acting: vec![true; n], actions, log_probs: vec![0.0; n] });
        goals
    }

    fn replan_agent(&mut self, ctx: &mut PlanContext<'_>, agent: usize) -> Cell {
        self.teacher.replan_agent(ctx, agent)
    }

    fn topo_map(&self) -> Option<&TopoMap> {
        self.view.topo()
    }
}
