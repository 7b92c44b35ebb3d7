//! Planners on real and hand-built plans: the local planner reaches goals around walls and falls
//! back from unreachable ones; every baseline completes episodes and covers most of a home;
//! spent goals are replanned at once.

use mantm_common::floorplan::{FloorPlan, LoadOptions, bundled};
use mantm_common::grid::{CELL_SIZE_M, Cell, disc_offsets};
use mantm_common::planners::local::LocalPlanner;
use mantm_common::planners::on_ghosts::OnGhosts;
use mantm_common::planners::{Explorer, GLOBAL_STEP_ENV_STEPS, GOAL_SPENT_RADIUS_M, PLANNER_NAMES, Replan, baseline};

use mantm_common::policy::run_to_horizon;
use mantm_common::sim::noise::{NoiseConfig, OdometryNoise};
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use std::sync::Arc;

fn plan_from_ascii(rows: &[&str], k: usize) -> FloorPlan {
    FloorPlan::from_ascii("ascii", rows, k).expect("a valid picture with free cells")
}

/// Drives agent 0 with the local planner towards `goal`; returns the steps taken to get within
/// 4 cells, if it does within `limit`.
fn drive(env: &mut Env, goal: Cell, limit: u32) -> Option<u32> {
    let mut planner = LocalPlanner::new();
    for step in 0..limit {
        let pose = env.agents()[0].true_pose;
        if Cell::from_metres(pose.x_m, pose.y_m).distance_cells(goal) < 4.0 {
            return Some(step);
        }
        let action = planner.act(env.maps().agent(0), env.agents()[0].estimated_pose, goal);
        env.step(&[action]).ok()?;
    }
    None
}

#[test]
fn local_planner_goes_through_the_door_to_the_other_room() {
    // Characters are 10 × 10 cells (0.5 m); the door is 1 m wide.
    let rows = [
        "#############",
        "#.....#.....#",
        "#.....#.....#",
        "#...........#",
        "#...........#",
        "#.....#.....#",
        "#.....#.....#",
        "#############",
    ];
    let plan = plan_from_ascii(&rows, 10);
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 1, horizon: 400, ..EnvConfig::default() };
    for seed in 0..4 {
        let mut env = Env::new(space.clone(), cfg, seed).expect("env");
        let start = env.agents()[0].true_pose;
        // Goal: the middle of the room the agent did not spawn in.
        let goal = if start.x_m < 6.5 * 10.0 * CELL_SIZE_M { Cell::new(20, 95) } else { Cell::new(20, 35) };
        let steps = drive(&mut env, goal, 400);
        assert!(steps.is_some_and(|s| s < 200), "seed {seed}: goal not reached ({steps:?})");
    }
}

#[test]
fn unreachable_goal_falls_back_to_the_nearest_reachable_cell() {
    let rows = [
        "#########",
        "#...#...#",
        "#...#...#",
        "#...#...#",
        "#########",
    ];
    let plan = plan_from_ascii(&rows, 10);
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig {
        n_agents: 1,
        horizon: 300,
        noise: NoiseConfig { actuation: false, odometry: OdometryNoise::Off, odometry_level: 0.0 },
        ..EnvConfig::default()
    };
    let mut env = Env::new(space, cfg, 1).expect("env");
    // The sealed right room's centre; spawn is in the left room.
    let goal = Cell::new(25, 65);
    let mut planner = LocalPlanner::new();
    for _ in 0..250 {
        let action = planner.act(env.maps().agent(0), env.agents()[0].estimated_pose, goal);
        env.step(&[action]).expect("step");
    }
    let fallback = planner.goal().expect("a goal");
    assert_ne!(fallback, goal);
    assert!(fallback.col < 40, "fallback {fallback:?} must lie in the left room");
    let pose = env.agents()[0].true_pose;
    let here = Cell::from_metres(pose.x_m, pose.y_m);
    assert!(here.distance_cells(fallback) < 8.0, "agent at {here:?}, fallback {fallback:?}");
}

#[test]
fn every_planner_explores_a_small_home() {
    let plan = bundled::by_name("61b1d655", &LoadOptions::default()).expect("plan");
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 2, horizon: 300, ..EnvConfig::default() };
    for &name in PLANNER_NAMES {
        let mut coverage = Vec::new();
        for seed in 0..2 {
            let mut env = Env::new(space.clone(), cfg, seed).expect("env");
            let mut explorer = Explorer::new(baseline(name, seed).expect("planner"));
            let m = run_to_horizon(&mut env, &mut explorer, |_| {}).expect("episode");
            assert!(explorer.decisions() >= 20, "{name}: {} decisions", explorer.decisions());
            coverage.push(m.coverage);
        }
        let mean = coverage.iter().sum::<f64>() / coverage.len() as f64;
        let floor = if name == "random" { 0.5 } else { 0.85 };
        assert!(mean >= floor, "{name}: mean coverage {mean:.3} below {floor}");
    }
}

#[test]
fn the_oracle_sends_agents_to_unseen_area_and_explores_a_home() {
    let plan = bundled::by_name("61b1d655", &LoadOptions::default()).expect("plan");
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 2, horizon: 300, ..EnvConfig::default() };
    for seed in 0..2 {
        let mut env = Env::new(space.clone(), cfg, seed).expect("env");
        let mut explorer = Explorer::new(baseline("oracle", seed).expect("planner"));
        let mut checked = 0;
        while !env.is_done() {
            let decisions = explorer.decisions();
            let actions = mantm_common::policy::ActionPolicy::act(&mut explorer, &env);
            let tracker = env.tracker();
            let global = tracker.step() % mantm_common::planners::GLOBAL_STEP_ENV_STEPS == 0;
            if global && explorer.decisions() > decisions && tracker.coverage() < 0.8 {
                // Goals of a fresh full-team decision are explorable cells nobody has seen.
                for goal in explorer.goals().iter().flatten() {
                    let i = tracker.explorable().index(*goal).expect("goal on the grid");
                    assert!(tracker.explorable().as_slice()[i] && tracker.seen_by()[i] == 0, "seed {seed}: goal {goal:?} already seen");
                    checked += 1;
                }
            }
            env.step(&actions).expect("step");
        }
        assert!(checked >= 4, "seed {seed}: only {checked} goals checked");
        assert!(env.metrics().coverage >= 0.9, "seed {seed}: coverage {:.3}", env.metrics().coverage);
    }
}

#[test]
fn the_tour_teacher_sends_agents_to_distinct_navigable_viewpoints_and_explores_sooner_than_the_oracle() {
    let plan = bundled::by_name("61b1d655", &LoadOptions::default()).expect("plan");
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 3, horizon: 300, ..EnvConfig::default() };
    let steps = |name: &str, seed: u64, check: bool| {
        let mut env = Env::new(space.clone(), cfg, seed).expect("env");
        let mut explorer = Explorer::new(baseline(name, seed).expect("planner"));
        let mut checked = 0;
        while !env.is_done() {
            let decisions = explorer.decisions();
            let actions = mantm_common::policy::ActionPolicy::act(&mut explorer, &env);
            let global = env.tracker().step() % mantm_common::planners::GLOBAL_STEP_ENV_STEPS == 0;
            if check && global && explorer.decisions() > decisions && env.tracker().coverage() < 0.6 {
                let goals: Vec<Cell> = explorer.goals().iter().flatten().copied().collect();
                for goal in &goals {
                    assert_eq!(space.navigable().get(*goal), Some(&true), "seed {seed}: goal {goal:?} is not navigable");
                }
                let distinct = goals.iter().enumerate().all(|(i, g)| goals[..i].iter().all(|h| h.distance_cells(*g) > 1.0));
                assert!(distinct, "seed {seed}: agents share a goal: {goals:?}");
                checked += 1;
            }
            env.step(&actions).expect("step");
        }
        assert!(!check || checked >= 2, "seed {seed}: only {checked} decisions checked");
        let m = env.metrics();
        assert!(m.coverage >= 0.9, "{name} seed {seed}: coverage {:.3}", m.coverage);
        f64::from(m.steps)
    };
    let (mut tour, mut oracle) = (0.0, 0.0);
    for seed in 0..4 {
        tour += steps("tour", seed, true);
        oracle += steps("oracle", seed, false);
    }
    assert!(tour < oracle, "tour {:.1} Steps against the oracle's {:.1} (mean of 4)", tour / 4.0, oracle / 4.0);
}

#[test]
fn a_planner_on_ghosts_only_sends_agents_to_ghost_nodes() {
    let plan = bundled::by_name("61b1d655", &LoadOptions::default()).expect("plan");
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 2, horizon: 300, ..EnvConfig::default() };
    let mut env = Env::new(space, cfg, 3).expect("env");
    let mut explorer = Explorer::new(Box::new(OnGhosts::new(baseline("coscan", 3).expect("planner"))));
    let mut checked = 0;
    while !env.is_done() {
        let before = explorer.goals().to_vec();
        let actions = mantm_common::policy::ActionPolicy::act(&mut explorer, &env);
        let topo = explorer.topo_map().expect("the wrapper keeps a topological map");
        let ghosts: Vec<Cell> = topo.ghosts().map(|(_, g)| Cell::from_metres(g.pos_m.0, g.pos_m.1)).collect();
        // Goals set at this step (a lone replan keeps the others' older goals) are ghost nodes.
        for (goal, old) in explorer.goals().iter().zip(before.iter().chain(std::iter::repeat(&None))) {
            if let Some(goal) = goal
                && Some(*goal) != *old
                && !ghosts.is_empty()
            {
                assert!(ghosts.contains(goal), "goal {goal:?} is no ghost node");
                checked += 1;
            }
        }
        env.step(&actions).expect("step");
    }
    assert!(checked >= 20, "{checked} goals checked");
    assert!(env.metrics().coverage >= 0.85, "coverage {:.3}", env.metrics().coverage);
}

#[test]
fn spent_goals_are_replanned_before_the_global_step_and_reached_ones_only_with_the_old_rule() {
    let plan = bundled::by_name("61b1d655", &LoadOptions::default()).expect("plan");
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 3, horizon: 200, ..EnvConfig::default() };
    let disc = disc_offsets(GOAL_SPENT_RADIUS_M / CELL_SIZE_M);
    // Decisions made, and lone replans of agents still more than 1 m from their old goal.
    let run = |replan: Replan, seed: u64| {
        let mut env = Env::new(space.clone(), cfg, seed).expect("env");
        let mut explorer = Explorer::with_replan(baseline("nearest", seed).expect("planner"), replan);
        let mut far_replans = 0;
        while !env.is_done() {
            let before = explorer.goals().to_vec();
            let actions = mantm_common::policy::ActionPolicy::act(&mut explorer, &env);
            if env.tracker().step() % GLOBAL_STEP_ENV_STEPS != 0 {
                for (i, (old, new)) in before.iter().zip(explorer.goals()).enumerate() {
                    let pose = env.agents()[i].estimated_pose;
                    if let (Some(old), Some(new)) = (old, new)
                        && old != new
                        && Cell::from_metres(pose.x_m, pose.y_m).distance_cells(*old) > 1.0 / CELL_SIZE_M
                    {
                        assert!(env.maps().merged().nothing_to_see(*old, &disc), "{replan:?} seed {seed}: agent {i} left {old:?} with something to see");
                        far_replans += 1;
                    }
                }
            }
            env.step(&actions).expect("step");
        }
        (explorer.decisions(), far_replans)
    };
    let (mut spent, mut reached) = ((0, 0), (0, 0));
    for seed in 0..2 {
        let (s, r) = (run(Replan::Spent, seed), run(Replan::Reached, seed));
        spent = (spent.0 + s.0, spent.1 + s.1);
        reached = (reached.0 + r.0, reached.1 + r.1);
    }
    assert!(spent.1 >= 2, "only {} replans of spent goals", spent.1);
    assert!(spent.0 > reached.0, "{} decisions with spent goals replanned, {} without", spent.0, reached.0);
    assert_eq!(Replan::default(), Replan::Spent);
    assert_eq!(Replan::NAMES.map(|n| n.parse::<Replan>()), [Ok(Replan::Reached), Ok(Replan::Spent)]);
    assert!("soon".parse::<Replan>().is_err_and(|e| e.contains("reached, spent")));
}
