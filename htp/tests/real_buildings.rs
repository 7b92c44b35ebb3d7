//! The bundled real buildings (`data/buildings`: ROS map_server maps from SLAM runs, cluttered
//! and far larger than the HouseExpo plans trained on) load, and the shipped HTP explores each
//! better than random goals do.

use mantm_common::floorplan::{LoadOptions, load_path};
use mantm_common::grid::CELL_SIZE_M;
use mantm_common::planners::Explorer;
use mantm_htp::registry::{SHIPPED_HTP, planner_by_name as by_name};
use mantm_common::policy::run_to_horizon;
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use std::path::Path;
use std::sync::Arc;

/// Steps per episode: long enough for an agent that first clears the rooms around its start
/// (on the Stata basement one HTP agent was 3.0 m from its start at step 150 and 12.7 m at 300).
const STEPS: u32 = 300;

/// Area the team saw in [`STEPS`] steps (m²) and how far each agent got from its start at any
/// step (m): an agent that explores a wing and comes back is not stuck.
fn explore(space: &Arc<PlanSpace>, planner: &str) -> (f64, Vec<f64>) {
    let mut env = Env::new(space.clone(), EnvConfig { n_agents: 4, horizon: STEPS, ..EnvConfig::default() }, 0).expect("env");
    let start: Vec<(f64, f64)> = env.agents().iter().map(|a| (a.true_pose.x_m, a.true_pose.y_m)).collect();
    let mut explorer = Explorer::new(by_name(planner, 0).expect("planner"));
    let mut farthest = vec![0.0f64; start.len()];
    let metrics = run_to_horizon(&mut env, &mut explorer, |env| {
        for ((far, a), s) in farthest.iter_mut().zip(env.agents()).zip(&start) {
            *far = far.max((a.true_pose.x_m - s.0).hypot(a.true_pose.y_m - s.1));
        }
    })
    .expect("episode");
    let seen_m2 = metrics.coverage * env.tracker().explorable_count() as f64 * CELL_SIZE_M * CELL_SIZE_M;
    (seen_m2, farthest)
}

#[test]
fn the_shipped_htp_explores_every_bundled_real_building_better_than_random_goals() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/buildings");
    let plans = load_path(&dir, &LoadOptions::default()).expect("the bundled buildings load");
    let mut names: Vec<String> = plans.iter().map(|p| p.name().to_string()).collect();
    names.sort();
    assert_eq!(names, ["building_31", "stata_basement", "willow-2010-02-18-0.10"]);
    for plan in plans {
        let name = plan.name().to_string();
        let space = Arc::new(PlanSpace::new(plan).expect("space"));
        let (htp_m2, travelled) = explore(&space, SHIPPED_HTP);
        let (random_m2, _) = explore(&space, "random");
        assert!(htp_m2 > 1.15 * random_m2, "{name}: htp saw {htp_m2:.0} m², random goals {random_m2:.0} m² in {STEPS} steps");
        assert!(travelled.iter().all(|&d| d > 3.0), "{name}: agents got at most {travelled:.1?} m from their starts");
    }
}
