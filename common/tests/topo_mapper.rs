//! The topological mapper on hand-built plans: ghost pruning against the merged map, ghost
//! conversion, cross-agent merging, node spacing and geodesic edges.

use mantm_common::fmm::FmmSolver;
use mantm_common::floorplan::FloorPlan;
use mantm_common::geometry::Pose2;
use mantm_common::grid::{CELL_SIZE_M, Cell};
use mantm_common::mapping::OccupancyMap;
use mantm_common::sim::noise::{NoiseConfig, OdometryNoise};
use mantm_common::sim::{Action, Env, EnvConfig, PlanSpace};
use mantm_common::frontier::{clusters, is_frontier};
use mantm_common::topo::graph::{FRONTIER_GHOST_SPACING_M, GHOST_NEAR_MAIN_M, GHOSTS_PER_NODE};
use mantm_common::topo::{GhostKind, TopoMap};
use std::sync::Arc;

fn two_rooms() -> FloorPlan {
    // 0.5 m per character: room A (left, 2.5 × 2.5 m) and room B (right), a 1 m door between.
    FloorPlan::from_ascii(
        "two-rooms",
        &[
            "###############",
            "#.....#.......#",
            "#.....#.......#",
            "#.............#",
            "#.............#",
            "#.....#.......#",
            "###############",
        ],
        10,
    )
    .expect("plan")
}

fn sealed_rooms() -> FloorPlan {
    // Room A is the larger here, so the spawn (always in the largest component) is in it.
    FloorPlan::from_ascii(
        "sealed",
        &[
            "###########",
            "#.....#...#",
            "#.....#...#",
            "#.....#...#",
            "#.....#...#",
            "#.....#...#",
            "###########",
        ],
        10,
    )
    .expect("plan")
}

fn exact() -> NoiseConfig {
    NoiseConfig { actuation: false, odometry: OdometryNoise::Off, odometry_level: 0.0 }
}

/// A one-agent episode that spun once in place in room A, and the topo map seeded there.
fn spun_in_room_a(plan: FloorPlan) -> (Env, TopoMap) {
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 1, horizon: 100, noise: exact(), ..EnvConfig::default() };
    let mut env = (0..200)
        .map(|seed| Env::new(space.clone(), cfg, seed).expect("env"))
        .find(|env| env.agents()[0].true_pose.x_m < 2.5)
        .expect("a spawn in room A within 200 seeds");
    for _ in 0..36 {
        env.step(&[Action::TurnLeft]).expect("step");
    }
    let mut topo = TopoMap::new(1);
    let a = env.agents()[0];
    topo.observe(0, a.estimated_pose, a.true_pose, env.space().plan().free());
    (env, topo)
}

fn ghost_ok(map: &OccupancyMap, from: (f64, f64), g: (f64, f64)) -> bool {
    let cell = Cell::from_metres(g.0, g.1);
    let steps = (((g.0 - from.0).hypot(g.1 - from.1)) / (CELL_SIZE_M / 2.0)) as usize;
    let crosses_wall = (0..=steps).any(|k| {
        let t = k as f64 / steps.max(1) as f64;
        map.obstacle().is_set(Cell::from_metres(from.0 + t * (g.0 - from.0), from.1 + t * (g.1 - from.1)))
    });
    !map.obstacle().is_set(cell) && !crosses_wall
}

#[test]
fn pruning_keeps_only_ghosts_in_unexplored_reachable_directions() {
    let (env, mut topo) = spun_in_room_a(two_rooms());
    assert_eq!(topo.main_nodes().count(), 1);
    assert_eq!(topo.ghosts().count(), GHOSTS_PER_NODE);
    let removed = topo.prune_ghosts(env.maps().merged(), &clusters(env.maps().merged()));
    assert!(removed >= GHOSTS_PER_NODE / 2, "room A is small: most ghosts fall in it or outside the house ({removed})");
    assert!(topo.ghosts().count() >= 1, "the door leads on: a ghost in room B stays");
    let (_, main) = topo.main_nodes().next().expect("main");
    let merged = env.maps().merged();
    for (_, g) in topo.ghosts() {
        let c = Cell::from_metres(g.pos_m.0, g.pos_m.1);
        assert!(!merged.obstacle().is_set(c), "ghost {:?} on a wall", g.pos_m);
        // Behind room A's wall only if it is in room B, which the door reaches.
        if !ghost_ok(merged, main.pos_m, g.pos_m) {
            assert!(g.pos_m.0 > 3.5, "ghost {:?} behind a wall with no way round", g.pos_m);
        }
        // None sits deep inside explored space.
        let deep = (-10..=10).all(|dr| (-10..=10).all(|dc| merged.is_free_explored(c.offset(dr, dc))));
        assert!(!deep, "ghost {:?} deep in explored space", g.pos_m);
    }
    // With room A sealed, nothing behind its walls survives.
    let (env, mut topo) = spun_in_room_a(sealed_rooms());
    topo.prune_ghosts(env.maps().merged(), &clusters(env.maps().merged()));
    let (_, main) = topo.main_nodes().next().expect("main");
    for (_, g) in topo.ghosts() {
        assert!(ghost_ok(env.maps().merged(), main.pos_m, g.pos_m), "ghost {:?} behind a sealed wall", g.pos_m);
    }
}

/// A 30 m square hall: one agent spins where it spawned (the topo map's only main node), walks
/// 2 m and spins again, so the seen area reaches well past the node's ring of ghosts.
fn spun_twice_in_a_hall() -> (Env, TopoMap) {
    let row = format!("#{}#", ".".repeat(58));
    let wall = "#".repeat(60);
    let mut rows = vec![wall.as_str()];
    rows.extend(std::iter::repeat_n(row.as_str(), 58));
    rows.push(wall.as_str());
    let plan = FloorPlan::from_ascii("hall", &rows, 10).expect("plan");
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 1, horizon: 200, noise: exact(), ..EnvConfig::default() };
    let mut env = (0..200)
        .map(|seed| Env::new(space.clone(), cfg, seed).expect("env"))
        .find(|env| {
            let p = env.agents()[0].true_pose;
            (8.0..22.0).contains(&p.x_m) && (8.0..22.0).contains(&p.y_m)
        })
        .expect("a spawn away from the walls within 200 seeds");
    let spin = |env: &mut Env| {
        for _ in 0..36 {
            env.step(&[Action::TurnLeft]).expect("step");
        }
    };
    spin(&mut env);
    let mut topo = TopoMap::new(1);
    let a = env.agents()[0];
    topo.observe(0, a.estimated_pose, a.true_pose, env.space().plan().free());
    for _ in 0..8 {
        env.step(&[Action::Forward]).expect("step");
    }
    spin(&mut env);
    (env, topo)
}

#[test]
fn frontier_ghosts_are_spaced_frontier_cells_rederived_at_each_pruning() {
    let (env, mut topo) = spun_twice_in_a_hall();
    let merged = env.maps().merged();
    topo.prune_ghosts(merged, &clusters(merged));
    let mut frontier: Vec<(f64, f64)> = topo.ghosts().filter(|(_, g)| g.kind == GhostKind::Frontier).map(|(_, g)| g.pos_m).collect();
    assert!(frontier.len() >= 3, "the second disc's far edge lies beyond the ring: {} frontier ghosts", frontier.len());
    let (main, _) = topo.main_nodes().next().expect("main");
    for (i, (_, g)) in topo.ghosts().enumerate() {
        if g.kind == GhostKind::Frontier {
            assert!(is_frontier(merged, Cell::from_metres(g.pos_m.0, g.pos_m.1)), "{:?} is not a frontier cell", g.pos_m);
            assert_eq!(g.parent, main, "the only main node is every ghost's parent");
        }
        for (_, o) in topo.ghosts().skip(i + 1) {
            let d = (g.pos_m.0 - o.pos_m.0).hypot(g.pos_m.1 - o.pos_m.1);
            if g.kind == GhostKind::Frontier || o.kind == GhostKind::Frontier {
                assert!(d >= FRONTIER_GHOST_SPACING_M, "{:?} and {:?} are {d} m apart", g.pos_m, o.pos_m);
            }
        }
    }
    // The same map prunes to the same frontier ghosts: they are replaced, not piled up.
    topo.prune_ghosts(merged, &clusters(merged));
    let mut again: Vec<(f64, f64)> = topo.ghosts().filter(|(_, g)| g.kind == GhostKind::Frontier).map(|(_, g)| g.pos_m).collect();
    for v in [&mut frontier, &mut again] {
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    }
    assert_eq!(again, frontier);
}

#[test]
fn ghost_reached_becomes_a_main_node_linked_to_the_last() {
    let plan = two_rooms();
    let mut topo = TopoMap::new(1);
    let start = Pose2::new(1.0, 1.5, 0.0);
    topo.observe(0, start, start, plan.free());
    let first = topo.localised(0).expect("localised");
    let ghosts_before = topo.ghosts().count();
    let g = topo.ghosts().next().map(|(_, g)| *g).expect("ghost");
    let at = Pose2::new(g.pos_m.0, g.pos_m.1, 0.0);
    topo.observe(0, at, at, plan.free());
    assert!(topo.ghosts().all(|(_, o)| o.pos_m != g.pos_m), "the ghost was converted");
    assert!(topo.ghosts().count() > ghosts_before - 1, "the new node opened ghosts of its own");
    let second = topo.localised(0).expect("localised");
    assert_ne!(first, second);
    assert_eq!(topo.main_nodes().count(), 2);
    assert_eq!(topo.main_edges().len(), 1);
    // No open ghost slot of the new node lies next to the first node.
    for (_, g) in topo.ghosts().filter(|(_, g)| g.parent == second) {
        let (m, _) = topo.main_nodes().find(|(i, _)| *i == first).expect("first");
        let p = match &topo.graph()[m] {
            mantm_common::topo::TopoNode::Main(n) => n.pos_m,
            mantm_common::topo::TopoNode::Ghost(_) => unreachable!(),
        };
        assert!((p.0 - g.pos_m.0).hypot(p.1 - g.pos_m.1) >= GHOST_NEAR_MAIN_M);
    }
}

#[test]
fn agents_merge_into_nearby_nodes_and_nodes_keep_their_spacing() {
    let plan = two_rooms();
    let mut topo = TopoMap::new(2);
    let a = Pose2::new(1.0, 1.5, 0.0);
    topo.observe(0, a, a, plan.free());
    // Agent 1 two metres away: localises at agent 0's node instead of adding one.
    let b = Pose2::new(3.0, 1.5, 0.0);
    topo.observe(1, b, b, plan.free());
    assert_eq!(topo.main_nodes().count(), 1);
    assert_eq!(topo.localised(1), topo.localised(0));
    // Half a metre from a node: nothing new.
    let c = Pose2::new(1.4, 1.6, 1.0);
    topo.observe(0, c, c, plan.free());
    assert_eq!(topo.main_nodes().count(), 1);
}

/// Room A's node at (1.0, 2.0), then agent 0 walks to the ghost 3 m east, in room B.
fn link_a_to_b(plan: FloorPlan) -> (Env, TopoMap) {
    let (env, _) = spun_in_room_a(plan);
    let mut topo = TopoMap::new(1);
    let a = Pose2::new(1.0, 2.0, 0.0);
    topo.observe(0, a, a, env.space().plan().free());
    let b = Pose2::new(4.0, 2.0, 0.0);
    topo.observe(0, b, b, env.space().plan().free());
    assert_eq!(topo.main_nodes().count(), 2, "the east ghost became a node");
    assert_eq!(topo.main_edges().len(), 1);
    (env, topo)
}

#[test]
fn edges_take_geodesic_lengths_and_walls_cut_links() {
    let mut solver = FmmSolver::new();
    // Through the door: the link stays, weighted by the geodesic (about the 3 m straight line).
    let (env, mut topo) = link_a_to_b(two_rooms());
    assert_eq!(topo.refresh_edges(env.maps().merged(), &mut solver), 0);
    let (_, _, w) = topo.main_edges()[0];
    assert!((2.9..3.6).contains(&w), "geodesic {w} m");
    // Room A sealed (its walls seen while spinning): no path, the link is cut.
    let (env, mut topo) = link_a_to_b(sealed_rooms());
    assert_eq!(topo.refresh_edges(env.maps().merged(), &mut solver), 1);
    assert!(topo.main_edges().is_empty());
}
