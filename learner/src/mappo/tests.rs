//! Trainer tests on real (tiny) episodes: resuming from a checkpoint continues exactly, and
//! checkpoints rotate.

use super::config::TrainConfig;
use super::trainer::Trainer;
use burn::store::ModuleSnapshot;
use burn::tensor::Device;
use mantm_common::floorplan::procedural::{ProceduralConfig, generate};
use mantm_common::rl::rollout::{Rollout, rollout};
use mantm_common::sim::{EnvConfig, PlanSpace};
use std::sync::Arc;

fn tiny_space() -> Arc<PlanSpace> {
    let cfg = ProceduralConfig { min_side_m: 6.0, max_side_m: 8.0, ..ProceduralConfig::default() };
    Arc::new(PlanSpace::new(generate(7, &cfg).expect("plan")).expect("space"))
}

fn rollouts(trainer: &Trainer, space: &Arc<PlanSpace>, update: u64, episodes: u64) -> Vec<Rollout> {
    let actor = trainer.inference_model().actor;
    (0..episodes)
        .map(|i| {
            let cfg = EnvConfig { n_agents: 2, horizon: 60, ..EnvConfig::default() };
            rollout(space.clone(), cfg, update * 100 + i, actor.clone(), Device::flex(), &TrainConfig::default().rewards).expect("episode")
        })
        .collect()
}

fn weights(trainer: &Trainer) -> Vec<(String, Vec<u8>)> {
    trainer
        .inference_model()
        .collect(None, None, false)
        .into_iter()
        .map(|t| {
            let (name, _, _, _, bytes) = t.into_parts().expect("bytes");
            (name, bytes.to_vec())
        })
        .collect()
}

fn small_config() -> TrainConfig {
    let mut c = TrainConfig::default();
    c.network.ghost_layers = 1;
    c.ppo.epochs = 2;
    c.ppo.minibatches = 2;
    c
}

#[test]
fn resuming_from_a_checkpoint_gives_the_same_next_update() {
    let space = tiny_space();
    let dir = tempfile::tempdir().expect("tempdir");
    let mut a = Trainer::new(small_config(), 3).expect("trainer");
    let first = rollouts(&a, &space, 0, 2);
    a.update(&first).expect("update 1");
    a.save_checkpoint(dir.path(), 120, 2).expect("save");
    let second = rollouts(&a, &space, 1, 2);
    let stats_a = a.update(&second).expect("update 2");
    let (mut b, env_steps) = Trainer::load_latest(dir.path()).expect("load").expect("a checkpoint");
    assert_eq!((env_steps, b.updates), (120, 1));
    assert_eq!(rollouts(&b, &space, 1, 2)[0].samples, second[0].samples, "same weights, same episodes");
    let stats_b = b.update(&second).expect("update 2 after resume");
    assert_eq!(stats_a, stats_b);
    assert_eq!(weights(&a), weights(&b), "weights after the resumed update");
    assert_eq!(a.value_norm, b.value_norm);
}

#[test]
fn checkpoints_are_pruned_and_latest_points_at_the_newest() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut t = Trainer::new(small_config(), 4).expect("trainer");
    for u in 0..3 {
        t.updates = u;
        t.save_checkpoint(dir.path(), u * 10, 2).expect("save");
    }
    let names: Vec<String> = std::fs::read_dir(dir.path()).expect("dir").filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names.iter().filter(|n| n.starts_with("ckpt-")).count(), 2, "{names:?}");
    assert_eq!(std::fs::read_to_string(dir.path().join("latest")).expect("latest"), "ckpt-00000002");
    let (loaded, steps) = Trainer::load_latest(dir.path()).expect("load").expect("some");
    assert_eq!((loaded.updates, steps), (2, 20));
    assert!(Trainer::load_latest(&dir.path().join("absent")).expect("no error").is_none());
}
