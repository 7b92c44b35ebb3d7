//! `sim_step`: one env step of N = 3 agents on a real HouseExpo plan (actuation + odometry noise,
//! collision, depth casting, per-agent and merged mapping, coverage and overlap metrics).
//! Run: `cargo bench -p mantm-common --bench sim_step`. Agent-steps/s = 3 / (time per step).

#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mantm_common::floorplan::{LoadOptions, bundled};
use mantm_common::policy::{ActionPolicy, BounceWalker};
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use std::sync::Arc;

fn sim_step(c: &mut Criterion) {
    let plan = bundled::by_name("237f8013", &LoadOptions::default()).expect("bundled plan");
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig {
        n_agents: 3,
        horizon: 300,
        ..EnvConfig::default()
    };
    let mut group = c.benchmark_group("sim_step");
    group.throughput(Throughput::Elements(cfg.n_agents as u64));
    let mut seed = 0;
    let mut env = Env::new(space.clone(), cfg, seed).expect("env");
    let mut walker = BounceWalker::new(seed);
    group.bench_function("n3_237f8013", |b| {
        b.iter(|| {
            if env.is_done() {
                seed += 1;
                env = Env::new(space.clone(), cfg, seed).expect("env");
                walker = BounceWalker::new(seed);
            }
            let actions = walker.act(&env);
            env.step(&actions).expect("step")
        })
    });
    group.finish();
}

criterion_group!(benches, sim_step);
criterion_main!(benches);
