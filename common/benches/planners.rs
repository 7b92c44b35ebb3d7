//! `planners`: time of one global decision of each baseline (frontiers, geodesic fields,
//! assignment) for N = 3 at env step 100 of a seeded episode on a bundled plan, and the whole
//! episode loop (sim + mapping + planner + local planner + metrics) for `nearest`.
//! Run: `cargo bench -p mantm-common --bench planners`.

#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mantm_common::fmm::FmmSolver;
use mantm_common::floorplan::{LoadOptions, bundled};
use mantm_common::planners::{Explorer, PLANNER_NAMES, PlanContext, baseline};
use mantm_common::policy::{ActionPolicy, run_to_horizon};
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use std::sync::Arc;

fn planners(c: &mut Criterion) {
    let plan = bundled::by_name("237f8013", &LoadOptions::default()).expect("bundled plan");
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig::default();
    let mut env = Env::new(space.clone(), cfg, 3).expect("env");
    let mut explorer = Explorer::new(baseline("nearest", 3).expect("planner"));
    // Every planner sees the same 100 steps (the topological one builds its graph from them).
    let mut planners: Vec<_> = PLANNER_NAMES.iter().map(|&n| (n, baseline(n, 0).expect("planner"))).collect();
    for _ in 0..100 {
        let a = explorer.act(&env);
        env.step(&a).expect("step");
        for (_, p) in &mut planners {
            p.observe(&env);
        }
    }
    let poses: Vec<_> = env.agents().iter().map(|a| a.estimated_pose).collect();
    let previous = vec![None; 3];
    let mut group = c.benchmark_group("decision");
    for (name, planner) in &mut planners {
        let mut solver = FmmSolver::new();
        group.bench_function(*name, |b| {
            b.iter(|| {
                let mut ctx = PlanContext::new(env.maps(), poses.clone(), &previous, &mut solver);
                planner.plan(&mut ctx)
            })
        });
    }
    group.finish();

    let mut group = c.benchmark_group("episode_loop");
    group.sample_size(10);
    group.throughput(Throughput::Elements(u64::from(cfg.horizon) * cfg.n_agents as u64));
    let mut seed = 0;
    group.bench_function("nearest_n3_237f8013", |b| {
        b.iter(|| {
            seed += 1;
            let mut env = Env::new(space.clone(), cfg, seed).expect("env");
            let mut explorer = Explorer::new(baseline("nearest", seed).expect("planner"));
            run_to_horizon(&mut env, &mut explorer, |_| {}).expect("episode")
        })
    });
    group.finish();
}

criterion_group!(benches, planners);
criterion_main!(benches);
