//! [`Explorer`]: a global planner plus one local planner per agent, as an action policy.

use super::global::{GlobalPlanner, PlanContext};
use crate::fmm::FmmSolver;
use super::local::{GOAL_REACHED_CELLS, LocalPlanner};
use crate::geometry::Pose2;
use crate::grid::Cell;
use crate::policy::ActionPolicy;
use crate::sim::{Action, Env};

/// Env steps between global decisions (the paper's and the official code's 15).
pub const GLOBAL_STEP_ENV_STEPS: u32 = 15;

/// A global planner driving per-agent local planners: goals every [`GLOBAL_STEP_ENV_STEPS`]
/// steps, or sooner once an agent reaches its goal.
pub struct Explorer {
    planner: Box<dyn GlobalPlanner>,
    locals: Vec<LocalPlanner>,
    goals: Vec<Option<Cell>>,
    solver: FmmSolver,
    decisions: u64,
}

impl Explorer {
    /// An explorer around a global planner.
    pub fn new(planner: Box<dyn GlobalPlanner>) -> Self {
        Self {
            planner,
            locals: Vec::new(),
            goals: Vec::new(),
            solver: FmmSolver::new(),
            decisions: 0,
        }
    }

    /// The current goal of each agent.
    pub fn goals(&self) -> &[Option<Cell>] {
        &self.goals
    }

    /// Global decisions made so far.
    pub fn decisions(&self) -> u64 {
        self.decisions
    }

    /// The global planner's topological map, if it keeps one.
    pub fn topo_map(&self) -> Option<&crate::topo::TopoMap> {
        self.planner.topo_map()
    }

    /// The global planner's name.
    pub fn name(&self) -> &'static str {
        self.planner.name()
    }

    /// Lets the global planner see the episode as it is now and plan, without acting on its
    /// goals: a planner that records what it saw (the HTP's rollouts) then holds the state the
    /// episode ended in.
    pub fn plan_now(&mut self, env: &Env) {
        self.planner.observe(env);
        let poses: Vec<Pose2> = env.agents().iter().map(|a| a.estimated_pose).collect();
        let previous = if self.goals.len() == poses.len() { self.goals.clone() } else { vec![None; poses.len()] };
        let mut ctx = PlanContext::new(env.maps(), poses, &previous, &mut self.solver);
        let _ = self.planner.plan(&mut ctx);
    }
}

impl ActionPolicy for Explorer {
    fn act(&mut self, env: &Env) -> Vec<Action> {
        let n = env.agents().len();
        if self.locals.len() != n {
            self.locals = vec![LocalPlanner::new(); n];
            self.goals = vec![None; n];
        }
        self.planner.observe(env);
        let poses: Vec<Pose2> = env.agents().iter().map(|a| a.estimated_pose).collect();
        let step = env.tracker().step();
        // A goal is done when the agent is there: waiting out the 15 steps would idle it.
        let done: Vec<usize> = (0..n)
            .filter(|&i| {
                self.goals[i].is_none_or(|g| {
                    let here = Cell::from_metres(poses[i].x_m, poses[i].y_m);
                    here.distance_cells(self.locals[i].goal().unwrap_or(g)) < f64::from(GOAL_REACHED_CELLS)
                })
            })
            .collect();
        let previous = self.goals.clone();
        let mut ctx = PlanContext::new(env.maps(), poses.clone(), &previous, &mut self.solver);
        if step % GLOBAL_STEP_ENV_STEPS == 0 || done.len() == n {
            let goals = self.planner.plan(&mut ctx);
            self.goals = goals.into_iter().map(Some).collect();
            self.decisions += 1;
        } else {
            for &i in &done {
                self.goals[i] = Some(self.planner.replan_agent(&mut ctx, i));
                self.decisions += 1;
            }
        }
        (0..n)
            .map(|i| match self.goals[i] {
                Some(goal) => self.locals[i].act(env.maps().agent(i), poses[i], goal),
                None => Action::TurnLeft,
            })
            .collect()
    }
}
