//! Simulator behaviour: sliding collisions, ANS noise statistics, determinism and rayon
//! parallelism, and the paper's metrics on hand-built plans whose answers are known.

use mantm_common::floorplan::{FloorPlan, LoadOptions, bundled};
use mantm_common::geometry::{Pose2, RelativeMotion};
use mantm_common::grid::{CELL_SIZE_M, Grid};
use mantm_common::metrics::CoverageTracker;
use mantm_common::policy::{ActionPolicy, BounceWalker, run_to_horizon};
use mantm_common::sim::motion::{Action, commanded_motion, execute};
use mantm_common::sim::noise::actuation_models;
use mantm_common::sim::{Env, EnvConfig, PlanSpace, SimError};
use rand::SeedableRng;
use rayon::prelude::*;
use std::sync::Arc;

fn plan_from_ascii(rows: &[&str], k: usize) -> FloorPlan {
    FloorPlan::from_ascii("ascii", rows, k).expect("a valid picture with free cells")
}

#[test]
fn blocked_diagonal_move_slides_along_the_wall() {
    // Open area above a wall at rows ≥ 60.
    let nav = Grid::from_vec(100, 100, (0..10_000).map(|i| i / 100 < 60).collect()).expect("shape");
    let start = Pose2::new(2.0, 59.0 * CELL_SIZE_M, std::f64::consts::FRAC_PI_4);
    let (end, collided) = execute(&nav, start, RelativeMotion { forward_m: 0.25, ..Default::default() });
    assert!(collided);
    assert!(end.y_m < 60.0 * CELL_SIZE_M, "never enters the wall: {end:?}");
    // It keeps (almost) the whole x component of the move: 0.25·cos 45° ≈ 0.177 m.
    assert!(end.x_m - start.x_m > 0.17, "slid {:.3} m", end.x_m - start.x_m);
    // Head-on into the wall: no sliding, stops at the wall.
    let head_on = Pose2::new(2.0, 59.0 * CELL_SIZE_M, std::f64::consts::FRAC_PI_2);
    let (end, collided) = execute(&nav, head_on, RelativeMotion { forward_m: 0.25, ..Default::default() });
    assert!(collided);
    assert!((end.x_m - 2.0).abs() < 1e-9);
}

#[test]
fn noisy_forward_moves_match_the_ans_model() {
    let models = actuation_models();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let nav = Grid::filled(400, 400, true);
    let n = 10_000;
    let mut forward = Vec::with_capacity(n);
    let mut left = Vec::with_capacity(n);
    let mut turn_deg = Vec::with_capacity(n);
    for _ in 0..n {
        let start = Pose2::new(10.0, 10.0, 0.0);
        let motion = commanded_motion(Action::Forward, Some(&models), &mut rng);
        let (end, collided) = execute(&nav, start, motion);
        assert!(!collided);
        let m = start.motion_to(end);
        forward.push(m.forward_m);
        left.push(m.left_m);
        turn_deg.push(m.turn_rad.to_degrees());
    }
    let stats = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
        (mean, var.sqrt())
    };
    let mean = models.forward.mean();
    let cov = models.forward.covariance();
    // (sample, model mean, model std): forward = dx, left = −dy, turn = −dθ.
    let checks = [
        (stats(&forward), mean[0], cov[(0, 0)].sqrt(), "forward"),
        (stats(&left), -mean[1], cov[(1, 1)].sqrt(), "left"),
        (stats(&turn_deg), -mean[2], cov[(2, 2)].sqrt(), "turn"),
    ];
    for ((m, s), model_mean, model_std, name) in checks {
        let se = model_std / (n as f64).sqrt();
        assert!((m - model_mean).abs() < 4.0 * se, "{name}: mean {m} vs {model_mean} (se {se})");
        assert!((s / model_std - 1.0).abs() < 0.05, "{name}: std {s} vs {model_std}");
    }
    assert!((stats(&forward).0 - 0.2456).abs() < 1e-3);
}

fn bundled_space(i: usize) -> Arc<PlanSpace> {
    let plan = bundled::BUNDLED[i].load(&LoadOptions::default()).expect("plan");
    Arc::new(PlanSpace::new(plan).expect("space"))
}

fn episode_fingerprint(space: &Arc<PlanSpace>, seed: u64, steps: u32) -> (u64, f64) {
    let cfg = EnvConfig { horizon: steps, ..EnvConfig::default() };
    let mut env = Env::new(space.clone(), cfg, seed).expect("env");
    let mut walker = BounceWalker::new(seed);
    let metrics = run_to_horizon(&mut env, &mut walker, |_| {}).expect("runs");
    (env.fingerprint(), metrics.coverage)
}

#[test]
fn same_seed_same_episode_and_parallel_equals_sequential() {
    let space = bundled_space(0);
    let a = episode_fingerprint(&space, 5, 120);
    let b = episode_fingerprint(&space, 5, 120);
    assert_eq!(a, b);
    let c = episode_fingerprint(&space, 6, 120);
    assert_ne!(a.0, c.0);
    let seeds: Vec<u64> = (0..6).collect();
    let sequential: Vec<_> = seeds.iter().map(|&s| episode_fingerprint(&space, s, 60)).collect();
    let parallel: Vec<_> = seeds.par_iter().map(|&s| episode_fingerprint(&space, s, 60)).collect();
    assert_eq!(sequential, parallel);
}

#[test]
fn walker_explores_a_real_plan_and_spawns_close_together() {
    let space = bundled_space(1);
    for seed in 0..5 {
        let env = Env::new(space.clone(), EnvConfig::default(), seed).expect("env");
        let poses: Vec<Pose2> = env.agents().iter().map(|a| a.true_pose).collect();
        for a in &poses {
            for b in &poses {
                // Geodesic ≤ 2 m implies Euclidean ≤ 2 m (plus the in-cell jitter).
                assert!(a.distance_m(*b) <= 2.0 + 2.0 * CELL_SIZE_M);
            }
        }
    }
    let (_, coverage) = episode_fingerprint(&space, 1, 300);
    assert!(coverage > 0.2, "a bouncing walker should see a fifth of a home in 300 steps: {coverage}");
}

/// Each step's shared-cell growth is what the tracker's shared counts gained over the step
/// (the first scans, at reset, are no step's), and teammates share cells as they explore.
#[test]
fn step_reports_add_up_to_the_trackers_shared_cells() {
    let space = bundled_space(1);
    let cfg = EnvConfig { n_agents: 3, horizon: 40, ..EnvConfig::default() };
    let mut env = Env::new(space, cfg, 3).expect("env");
    let mut walker = BounceWalker::new(3);
    let at_reset: Vec<u64> = (0..3).map(|a| env.tracker().shared_count(a) as u64).collect();
    let mut total = [0u64; 3];
    while !env.is_done() {
        let actions = walker.act(&env);
        let report = env.step(&actions).expect("step");
        assert_eq!(report.new_shared_cells.len(), 3);
        for (t, &n) in total.iter_mut().zip(&report.new_shared_cells) {
            *t += u64::from(n);
        }
    }
    for (a, &t) in total.iter().enumerate() {
        assert_eq!(at_reset[a] + t, env.tracker().shared_count(a) as u64, "agent {a}");
        assert!(t > 0, "agent {a} shares cells with its teammates");
    }
}

#[test]
fn corridor_explorable_area_is_known_by_hand() {
    // A 0.6 m × 8 m corridor (12 × 160 cells) inside a 1-character wall ring of 4 cells.
    let row = format!("#{}#", ".".repeat(40));
    let wall = "#".repeat(42);
    let rows: Vec<&str> = vec![&wall, &row, &row, &row, &wall];
    let plan = plan_from_ascii(&rows, 4);
    // The picture scales by 4: 3 free rows × 4 = 12 cells, 40 × 4 = 160 cells.
    assert_eq!(plan.free().count_true(), 12 * 160);
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 1, horizon: 40, ..EnvConfig::default() };
    let env = Env::new(space, cfg, 0).expect("env");
    // The robot body (r = 2 cells) touches every free cell but the 4 corner cells.
    assert_eq!(env.tracker().explorable_count(), 12 * 160 - 4);
}

#[test]
fn unreachable_room_is_not_explorable() {
    // Two rooms; the right one is sealed. Characters are 4×4 cells.
    let rows = [
        "###########",
        "#....#....#",
        "#....#....#",
        "#....#....#",
        "###########",
    ];
    let plan = plan_from_ascii(&rows, 4);
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 2, horizon: 20, ..EnvConfig::default() };
    let mut env = Env::new(space, cfg, 3).expect("env");
    let spawn_col = env.agents()[0].true_pose.x_m / CELL_SIZE_M;
    assert!(spawn_col < 24.0, "spawns in the left room (the two are equal; the first is chosen)");
    // Left room: 16 × 12 cells, minus its 4 corners.
    assert_eq!(env.tracker().explorable_count(), 16 * 12 - 4);
    while !env.is_done() {
        env.step(&[Action::TurnLeft, Action::TurnRight]).expect("step");
    }
    // Turning in place in a small room sees all of it: full coverage, Steps ≤ 20.
    let m = env.metrics();
    assert!(m.coverage > 0.99, "{m:?}");
    assert!(m.reached_target && m.steps <= 20);
}

#[test]
fn two_rooms_through_a_door() {
    // The door is 4 cells wide and 8 tall (0.4 m: a 0.2 m robot passes), flush with the bottom.
    let rows = [
        "###########",
        "#....#....#",
        "#.........#",
        "#.........#",
        "###########",
    ];
    let plan = plan_from_ascii(&rows, 4);
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 1, horizon: 5, ..EnvConfig::default() };
    let env = Env::new(space, cfg, 9).expect("env");
    // Both rooms (2 × 16 × 12) plus the door (4 × 8), minus the 6 convex corner cells the body
    // cannot touch (3 per room; the corners beside the door are not corners any more).
    assert_eq!(env.tracker().explorable_count(), 2 * 16 * 12 + 32 - 6);
}

#[test]
fn tracker_metrics_by_hand() {
    // 10 explorable cells; agent 0 sees 0..6, agent 1 sees 4..10 over two steps.
    let explorable = Grid::filled(10, 1, true);
    let mut t = CoverageTracker::new(explorable, 2).expect("tracker");
    for i in 0..6 {
        t.mark(0, i);
    }
    t.end_step();
    assert!((t.coverage() - 0.6).abs() < 1e-12);
    for i in 4..10 {
        t.mark(1, i);
    }
    t.end_step();
    let m = t.summary(300);
    assert_eq!(m.steps, 2);
    assert!((m.coverage - 1.0).abs() < 1e-12);
    // Both saw cells 4 and 5: 2 of the 10 explored cells.
    assert!((m.mutual_overlap - 0.2).abs() < 1e-12);
    assert_eq!((t.shared_count(0), t.shared_count(1)), (2, 2));
    // Never reaching 90 %: Steps is the horizon, overlap taken at the end.
    let mut t = CoverageTracker::new(Grid::filled(10, 1, true), 2).expect("tracker");
    t.mark(0, 0);
    t.end_step();
    assert_eq!(t.summary(300).steps, 300);
    assert!(!t.summary(300).reached_target);
}

#[test]
fn bad_env_inputs_are_errors() {
    let space = bundled_space(0);
    let bad = EnvConfig { n_agents: 9, ..EnvConfig::default() };
    assert!(matches!(Env::new(space.clone(), bad, 0), Err(SimError::Config(_))));
    let mut env = Env::new(space, EnvConfig { horizon: 1, ..EnvConfig::default() }, 0).expect("env");
    assert_eq!(
        env.step(&[Action::Forward]),
        Err(SimError::WrongActionCount { expected: 3, got: 1 })
    );
    env.step(&[Action::Forward; 3]).expect("step");
    assert!(matches!(env.step(&[Action::Forward; 3]), Err(SimError::EpisodeOver { .. })));
    let mut walker = BounceWalker::new(0);
    assert_eq!(walker.act(&env).len(), 3);
}
