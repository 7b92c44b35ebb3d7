//! [`Explorer`]: a global planner plus one local planner per agent, as an action policy.

use super::global::{GlobalPlanner, PlanContext};
use crate::fmm::FmmSolver;
use super::local::{GOAL_REACHED_CELLS, LocalPlanner};
use crate::geometry::Pose2;
use crate::grid::{CELL_SIZE_M, Cell, disc_offsets};
use crate::policy::ActionPolicy;
use crate::sim::{Action, Env};

/// Env steps between global decisions (the paper's and the official code's 15).
pub const GLOBAL_STEP_ENV_STEPS: u32 = 15;

/// A goal is spent once the merged map leaves nothing to see within this radius of it.
/// Chosen on the paired training set (2026-12-21) among 0.5 m (the radius by which the
/// topological map prunes a ghost; agents then turn away from frontiers they are about to see
/// past, and the HTP needs 8 more Steps), 1.5, 2 and 3 m.
pub const GOAL_SPENT_RADIUS_M: f64 = 1.5;

/// When an agent takes a new goal before the next global step. The paper decides for all
/// agents every 15 steps and names these synchronous decisions as a limitation; deciding when
/// a goal is spent is this crate's answer, applied to every planner alike. Config files name
/// it as the command line does (`replan: reached`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Replan {
    /// Only when the agent reaches its goal (the schedule up to 2026-12-21).
    Reached,
    /// Also when its goal is spent: it had something to see within [`GOAL_SPENT_RADIUS_M`]
    /// when given, and the team has now seen all of it.
    #[default]
    Spent,
}

crate::cli_names!(Replan, "replan rule", [Reached => "reached", Spent => "spent"]);

/// The offsets within [`GOAL_SPENT_RADIUS_M`], nearest first: an open goal (a ghost in unknown
/// space, a frontier cell beside it) then shows something to see at its first few cells, so the
/// per-step test stops there.
fn spent_disc() -> Vec<(i32, i32)> {
    let mut disc = disc_offsets(GOAL_SPENT_RADIUS_M / CELL_SIZE_M);
    disc.sort_by_key(|&(dr, dc)| dr * dr + dc * dc);
    disc
}

/// A global planner driving per-agent local planners: goals every [`GLOBAL_STEP_ENV_STEPS`]
/// steps, or sooner once an agent's goal is reached or (with [`Replan::Spent`]) spent.
pub struct Explorer {
    planner: Box<dyn GlobalPlanner>,
    locals: Vec<LocalPlanner>,
    goals: Vec<Option<Cell>>,
    /// Per agent: its goal had something to see when given, so it can become spent.
    open: Vec<bool>,
    /// The cells around a goal that must all be seen for it to be spent; `None` with
    /// [`Replan::Reached`].
    spent_disc: Option<Vec<(i32, i32)>>,
    solver: FmmSolver,
    decisions: u64,
}

impl Explorer {
    /// An explorer around a global planner, with the default [`Replan`] rule.
    pub fn new(planner: Box<dyn GlobalPlanner>) -> Self {
        Self::with_replan(planner, Replan::default())
    }

    /// An explorer around a global planner that replans between global steps by `replan`.
    pub fn with_replan(planner: Box<dyn GlobalPlanner>, replan: Replan) -> Self {
        Self {
            planner,
            locals: Vec::new(),
            goals: Vec::new(),
            open: Vec::new(),
            spent_disc: (replan == Replan::Spent).then(spent_disc),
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
            self.open = vec![false; n];
        }
        self.planner.observe(env);
        let poses: Vec<Pose2> = env.agents().iter().map(|a| a.estimated_pose).collect();
        let step = env.tracker().step();
        let merged = env.maps().merged();
        let spent_disc = self.spent_disc.as_deref();
        let left_to_see = |goal: Cell| spent_disc.is_some_and(|d| !merged.nothing_to_see(goal, d));
        // A goal is done when the agent is there (waiting out the 15 steps would idle it), or
        // when it is spent: it had something to see and the team has now seen it.
        let done: Vec<usize> = (0..n)
            .filter(|&i| {
                self.goals[i].is_none_or(|g| {
                    let here = Cell::from_metres(poses[i].x_m, poses[i].y_m);
                    here.distance_cells(self.locals[i].goal().unwrap_or(g)) < f64::from(GOAL_REACHED_CELLS)
                        || (self.open[i] && !left_to_see(g))
                })
            })
            .collect();
        let previous = self.goals.clone();
        let mut ctx = PlanContext::new(env.maps(), poses.clone(), &previous, &mut self.solver);
        let decided: Vec<usize> = if step % GLOBAL_STEP_ENV_STEPS == 0 || done.len() == n {
            let goals = self.planner.plan(&mut ctx);
            self.goals = goals.into_iter().map(Some).collect();
            self.decisions += 1;
            (0..n).collect()
        } else {
            for &i in &done {
                self.goals[i] = Some(self.planner.replan_agent(&mut ctx, i));
                self.decisions += 1;
            }
            done
        };
        for i in decided {
            self.open[i] = self.goals[i].is_some_and(left_to_see);
        }
        (0..n)
            .map(|i| match self.goals[i] {
                Some(goal) => self.locals[i].act(env.maps().agent(i), poses[i], goal),
                None => Action::TurnLeft,
            })
            .collect()
    }
}
