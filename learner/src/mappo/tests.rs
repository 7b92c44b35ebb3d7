//! Trainer tests on real (small) episodes: resuming from a checkpoint continues exactly,
//! checkpoints rotate, and a short run raises the mean reward.

use super::checkpoint::{kept_versions, load_version};
use super::config::TrainConfig;
use super::trainer::Trainer;
use burn::store::ModuleSnapshot;
use burn::tensor::Device;
use mantm_common::floorplan::procedural::{ProceduralConfig, generate};
use mantm_htp::config::Architecture;
use mantm_htp::rl::rollout::{Rollout, rollout};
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
            rollout(space.clone(), cfg, update * 100 + i, actor.clone(), Device::flex(), &TrainConfig::default().episode_rules()).expect("episode")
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
    let mut a = Trainer::new(small_config(), 3, &Device::flex()).expect("trainer");
    let first = rollouts(&a, &space, 0, 2);
    a.update(&first).expect("update 1");
    a.save_checkpoint(dir.path(), 120, 2).expect("save");
    let second = rollouts(&a, &space, 1, 2);
    let stats_a = a.update(&second).expect("update 2");
    let (mut b, env_steps) = Trainer::load_latest(dir.path(), &Device::flex()).expect("load").expect("a checkpoint");
    assert_eq!((env_steps, b.updates), (120, 1));
    assert_eq!(rollouts(&b, &space, 1, 2)[0].samples(), second[0].samples(), "same weights, same episodes");
    let stats_b = b.update(&second).expect("update 2 after resume");
    assert_eq!(stats_a, stats_b);
    assert_eq!(weights(&a), weights(&b), "weights after the resumed update");
    assert_eq!(a.value_norm, b.value_norm);
}

#[test]
fn checkpoints_are_pruned_and_latest_points_at_the_newest() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut t = Trainer::new(small_config(), 4, &Device::flex()).expect("trainer");
    for u in 0..3 {
        t.updates = u;
        t.save_checkpoint(dir.path(), u * 10, 2).expect("save");
    }
    let names: Vec<String> = std::fs::read_dir(dir.path()).expect("dir").filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names.iter().filter(|n| n.starts_with("ckpt-")).count(), 2, "{names:?}");
    assert_eq!(std::fs::read_to_string(dir.path().join("latest")).expect("latest"), format!("ckpt-00000002-r{:x}", t.run));
    let (loaded, steps) = Trainer::load_latest(dir.path(), &Device::flex()).expect("load").expect("some");
    assert_eq!((loaded.updates, steps, loaded.run), (2, 20, t.run), "a resumed trainer keeps its run");
    assert!(Trainer::load_latest(&dir.path().join("absent"), &Device::flex()).expect("no error").is_none());
}

#[test]
fn a_restarted_run_beside_an_older_ones_checkpoints_keeps_its_own() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut old = Trainer::new(small_config(), 4, &Device::flex()).expect("trainer");
    for u in [10, 15, 20] {
        old.updates = u;
        old.save_checkpoint(dir.path(), u * 10, 3).expect("save");
    }
    // `--restart`: a new run writes version 5, below the old run's numbers.
    let mut new = Trainer::new(small_config(), 5, &Device::flex()).expect("trainer");
    new.run = old.run + 1;
    new.updates = 5;
    new.save_checkpoint(dir.path(), 50, 3).expect("save");
    let (loaded, _) = Trainer::load_latest(dir.path(), &Device::flex()).expect("load").expect("the new run's checkpoint is still there");
    assert_eq!((loaded.updates, loaded.run), (5, new.run));
    assert_eq!(kept_versions(dir.path(), new.run), vec![5]);
    assert_eq!(kept_versions(dir.path(), old.run), vec![15, 20], "the other run's oldest went first");
    assert!(load_version(dir.path(), new.run, 20, &Device::flex()).expect("read").is_none(), "the old run's version 20 is not this run's");
    // The new run at version 20: its own checkpoint, beside the old run's folder of that number.
    new.updates = 20;
    new.save_checkpoint(dir.path(), 200, 3).expect("save");
    assert_eq!(kept_versions(dir.path(), new.run), vec![5, 20]);
    assert_eq!(kept_versions(dir.path(), old.run), vec![20]);
    // A folder of the same name (a crash after writing it, before `latest`) is replaced whole.
    new.save_checkpoint(dir.path(), 201, 3).expect("save again");
    let (loaded, steps) = Trainer::load_latest(dir.path(), &Device::flex()).expect("load").expect("some");
    assert_eq!((loaded.updates, steps), (20, 201));
    let stray: Vec<_> = std::fs::read_dir(dir.path()).expect("dir").filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().starts_with('.')).collect();
    assert!(stray.is_empty(), "no temporary folders left: {stray:?}");
}

/// The learning signal end to end: on one small procedural plan (12–16 m), one agent, the same
/// 16 seeded episodes every update (so only the policy changes between updates), 24 MAPPO
/// updates raise the mean episode reward of the sampled policy. The critic trains alone for
/// the first 3 updates (a random critic's advantages are mostly noise), so the first updates'
/// reward is the untrained policy's. Seen on three plan/seed pairs: +10 %, +12 %, +21 %.
#[test]
fn a_short_run_on_a_small_plan_improves_mean_reward() {
    use rayon::prelude::*;
    const EPISODES: u64 = 16;
    const UPDATES: usize = 24;
    const WARMUP_UPDATES: usize = 3;
    let plan = ProceduralConfig { min_side_m: 12.0, max_side_m: 16.0, ..ProceduralConfig::default() };
    let space = Arc::new(PlanSpace::new(generate(13, &plan).expect("plan")).expect("space"));
    let mut config = small_config();
    config.ppo.actor_lr = 2e-3;
    config.ppo.critic_lr = 1e-3;
    config.ppo.epochs = 4;
    config.ppo.critic_warmup_updates = WARMUP_UPDATES as u64;
    config.ppo.target_kl = None;
    let mut trainer = Trainer::new(config, 7, &Device::flex()).expect("trainer");
    let mut rewards = Vec::with_capacity(UPDATES);
    for _ in 0..UPDATES {
        let actor = trainer.inference_model().actor;
        let batch: Vec<Rollout> = (0..EPISODES)
            .into_par_iter()
            .map(|seed| {
                let cfg = EnvConfig { n_agents: 1, horizon: 90, ..EnvConfig::default() };
                rollout(space.clone(), cfg, seed, actor.clone(), Device::flex(), &TrainConfig::default().episode_rules()).expect("episode")
            })
            .collect();
        rewards.push(batch.iter().flat_map(|r| r.samples()).map(|s| s.terms.total()).sum::<f64>() / EPISODES as f64);
        trainer.update(&batch).expect("update");
    }
    let untrained = rewards[..WARMUP_UPDATES].iter().sum::<f64>() / WARMUP_UPDATES as f64;
    let last = rewards[UPDATES - 4..].iter().sum::<f64>() / 4.0;
    assert!(last > 1.05 * untrained, "mean reward per episode {untrained:.4} untrained, {last:.4} over the last 4 updates: {rewards:.3?}");
}

/// Behaviour cloning (sharded over two threads) fits a teacher's labels: its loss falls and
/// its accuracy rises with more passes. Not to zero: on 24-ghost rings plus frontier ghosts
/// neighbouring candidates lie 0.8–1.5 m apart, so labels between them are barely separable by
/// position; 30 passes because after 12 the online accuracy was still below the first pass's,
/// and 8 teacher episodes (37 decisions: 2.65 → 0.74 nats, accuracy 54 → 66 %) because on 4
/// the accuracy moved by a decision either way. At 1e-3: with the sixth (wide unexplored)
/// feature, 3e-3 overfits these 39 decisions and then diverges (1.0 nats after 50 passes, 5.5
/// after 60, 380 after 70), where 1e-3 fits them steadily (0.65 after 60, 0.30 after 120).
#[test]
fn imitation_fits_the_teachers_labels() {
    let space = tiny_space();
    let decisions: Vec<_> = (0..8)
        .flat_map(|seed| {
            let cfg = EnvConfig { n_agents: 2, horizon: 60, ..EnvConfig::default() };
            let teacher = mantm_htp::registry::planner_by_name("nearest", seed).expect("planner");
            mantm_htp::rl::rollout::teacher_episode(space.clone(), cfg, seed, Default::default(), teacher, Architecture::Htp).expect("episode").0
        })
        .collect();
    assert!(decisions.len() >= 8, "{} decisions", decisions.len());
    let mut config = small_config();
    config.ppo.actor_lr = 1e-3;
    let mut trainer = Trainer::new(config, 9, &Device::flex()).expect("trainer");
    let (first_loss, first_accuracy) = trainer.imitate(&decisions, 1, 4).expect("one pass");
    // 60 passes: the spent-goal replans' labels fit more slowly (after 30 the loss had halved,
    // the training accuracy not yet risen).
    let (loss, accuracy) = trainer.imitate(&decisions, 60, 4).expect("more passes");
    assert!(loss < 0.85 * first_loss, "loss {first_loss:.3} → {loss:.3} on {} decisions", decisions.len());
    assert!(accuracy > first_accuracy, "accuracy {first_accuracy:.3} → {accuracy:.3}, loss {first_loss:.3} → {loss:.3}");
}

#[test]
fn bootstrapping_at_the_horizon_changes_returns_only_where_a_tail_is_known() {
    let sizes = mantm_htp::observation::SyntheticSizes { agents: 2, main: 5, ghosts_per_main: 2, history_steps: 3 };
    let with_tail = Rollout::synthetic(sizes, 4, 7).expect("synthetic");
    assert!(with_tail.tail().is_some());
    let without = Rollout::try_new(with_tail.decisions().to_vec(), with_tail.samples().to_vec(), with_tail.metrics(), with_tail.env_steps()).expect("same rollout");
    let trainer = |bootstrap: bool| {
        let mut c = small_config();
        c.ppo.bootstrap_at_horizon = bootstrap;
        Trainer::new(c, 11, &Device::flex()).expect("trainer")
    };
    let mean_return = |bootstrap: bool, r: &Rollout| trainer(bootstrap).update(std::slice::from_ref(r)).expect("update").mean_return;
    assert_ne!(mean_return(false, &with_tail), mean_return(true, &with_tail), "the tail's value enters the returns");
    assert_eq!(mean_return(false, &without), mean_return(true, &without), "no tail: every end is a termination");
    assert_eq!(mean_return(false, &with_tail), mean_return(false, &without), "without bootstrapping the tail is unused");
}

/// An update's result does not depend on how its minibatches are sharded over threads, nor on
/// the size buckets each shard runs as (real episodes, whose graphs grow, so buckets split),
/// beyond float rounding, with minibatches of samples or of whole decisions; the two kinds train
/// on the same samples in other steps.
#[test]
fn an_update_is_the_same_however_its_minibatches_are_sharded_and_bucketed() {
    use super::config::MinibatchBy;
    let space = tiny_space();
    let probe = Trainer::new(small_config(), 13, &Device::flex()).expect("trainer");
    let batch = rollouts(&probe, &space, 0, 3);
    let graphs: Vec<usize> = batch.iter().flat_map(|r| r.decisions().iter().map(|d| mantm_htp::batch::set_sizes(&d.observation).iter().sum::<usize>())).collect();
    assert!(graphs.iter().max() > graphs.iter().min(), "graphs of several sizes: {graphs:?}");
    let run = |shards: usize, by: MinibatchBy| {
        let mut c = small_config();
        c.ppo.grad_shards = shards;
        c.ppo.minibatch_by = by;
        let mut t = Trainer::new(c, 13, &Device::flex()).expect("trainer");
        let stats = t.update(&batch).expect("update");
        (stats, weights(&t))
    };
    let mut whole = Vec::new();
    for by in [MinibatchBy::Sample, MinibatchBy::Decision] {
        let (one, w1) = run(1, by);
        for shards in [2, 3] {
            let (many, wn) = run(shards, by);
            assert_eq!(one.samples, many.samples);
            for (what, a, b) in [("policy loss", one.policy_loss, many.policy_loss), ("value loss", one.value_loss, many.value_loss), ("entropy", one.entropy, many.entropy)] {
                assert!((a - b).abs() <= 1e-4 * a.abs().max(1e-2), "{by:?}, {shards} shards: {what} {b} vs {a}");
            }
            let worst = w1.iter().zip(&wn).flat_map(|((_, a), (_, b))| a.chunks_exact(4).zip(b.chunks_exact(4))).map(|(a, b)| {
                let f = |x: &[u8]| f32::from_le_bytes([x[0], x[1], x[2], x[3]]);
                (f(a) - f(b)).abs()
            });
            let worst = worst.fold(0.0f32, f32::max);
            // Adam turns rounding in near-zero gradients into at most a step of lr per update.
            assert!(worst < 2e-3, "{by:?}, {shards} shards: weights differ by {worst}");
        }
        whole.push((one, w1));
    }
    let [(samples, ws), (decisions, wd)] = <[_; 2]>::try_from(whole).unwrap_or_else(|_| unreachable!("two modes"));
    assert_eq!(decisions.samples, samples.samples, "the same samples");
    assert!(decisions.policy_loss.is_finite() && decisions.value_loss.is_finite() && decisions.entropy > 0.0);
    assert_ne!(wd, ws, "other minibatches, other steps");
}

/// The GPU path, checked on any machine (cargo feature `wgpu`; here through Mesa's software
/// Vulkan, lavapipe): the real HTP's weights go to wgpu through the safetensors file format,
/// one MAPPO update there matches the same update on flex (losses, gradient norms, the updated
/// weights), and the wgpu trainer's checkpoint resumes on flex with its weights.
#[cfg(feature = "wgpu")]
#[test]
fn an_update_on_wgpu_matches_the_same_update_on_flex_and_checkpoints_cross_devices() {
    let space = tiny_space();
    let mut config = TrainConfig::default();
    // One step, so float differences are compared before Adam can amplify them.
    (config.ppo.epochs, config.ppo.minibatches, config.ppo.grad_shards) = (1, 1, 1);
    let (flex, gpu) = (Device::flex(), mantm_htp::device::Backend::Wgpu.device());
    let mut on_flex = Trainer::new(config.clone(), 21, &flex).expect("trainer");
    let batch = rollouts(&on_flex, &space, 0, 2);
    let bytes = mantm_htp::checkpoint::to_bytes(&on_flex.inference_model(), &config.network).expect("weights");
    let (model, _) = mantm_htp::checkpoint::from_bytes(std::path::Path::new("<flex weights>"), bytes, &gpu.clone().autodiff()).expect("weights on wgpu");
    let mut on_gpu = Trainer::with_model(model, config.clone(), 21, &gpu);
    assert_eq!(weights(&on_gpu), weights(&on_flex), "the same weights on both devices");
    let (a, b) = (on_flex.update(&batch).expect("flex update"), on_gpu.update(&batch).expect("wgpu update"));
    let close = |what: &str, x: f64, y: f64| assert!((x - y).abs() <= 1e-3 * x.abs().max(1e-3), "{what}: flex {x} vs wgpu {y}");
    close("policy loss", a.policy_loss, b.policy_loss);
    close("value loss", a.value_loss, b.value_loss);
    close("entropy", a.entropy, b.entropy);
    close("actor gradient norm", a.actor_grad_norm, b.actor_grad_norm);
    close("critic gradient norm", a.critic_grad_norm, b.critic_grad_norm);
    assert!(a.actor_grad_norm > 0.0 && a.critic_grad_norm > 0.0);
    let f32s = |bytes: &[u8]| bytes.chunks_exact(4).map(|x| f32::from_le_bytes([x[0], x[1], x[2], x[3]])).collect::<Vec<_>>();
    let (wa, wb) = (weights(&on_flex), weights(&on_gpu));
    let mut worst = 0.0f32;
    for ((name, x), (other, y)) in wa.iter().zip(&wb) {
        assert_eq!(name, other);
        worst = f32s(x).iter().zip(f32s(y)).fold(worst, |m, (p, q)| m.max((p - q).abs()));
    }
    // One Adam step moves a weight by at most the learning rate (5e-4).
    assert!(worst < 1e-5, "updated weights differ by {worst}");
    let dir = tempfile::tempdir().expect("tempdir");
    on_gpu.save_checkpoint(dir.path(), 0, 1).expect("checkpoint written from wgpu");
    let (resumed, _) = Trainer::load_latest(dir.path(), &flex).expect("load").expect("a checkpoint");
    assert_eq!(weights(&resumed), wb, "a wgpu checkpoint resumes on flex with its weights");
}

/// The learner scores a team draw by the joint log-probability it was drawn with: on a single
/// full-batch step, still at the acting weights, every ratio is 1 (no KL, nothing clipped), for
/// rollouts sampled jointly as for independent ones. Scored by each agent's own
/// log-probability instead, the joint draws' ratios would be far from 1.
#[test]
fn team_draws_are_scored_by_their_joint_log_probability() {
    use mantm_htp::rl::rollout::Sampling;
    let space = Arc::new(PlanSpace::new(generate(23, &ProceduralConfig::default()).expect("plan")).expect("space"));
    let mut config = small_config();
    config.ppo.epochs = 1;
    config.ppo.minibatches = 1;
    config.ppo.critic_warmup_updates = 0;
    for sampling in [Sampling::Independent, Sampling::Joint] {
        let mut trainer = Trainer::new(config.clone(), 3, &Device::flex()).expect("trainer");
        let rules = mantm_htp::rl::rollout::EpisodeRules { sampling, ..config.episode_rules() };
        let actor = trainer.inference_model().actor;
        let cfg = EnvConfig { n_agents: 3, horizon: 90, ..EnvConfig::default() };
        let batch: Vec<Rollout> = (0..2).map(|seed| rollout(space.clone(), cfg, seed, actor.clone(), Device::flex(), &rules).expect("episode")).collect();
        let restricted = batch.iter().flat_map(|r| r.decisions()).filter(|d| !d.regions.is_empty()).count();
        assert_eq!(restricted > 0, sampling == Sampling::Joint, "{sampling}: {restricted} team draws in regions");
        let stats = trainer.update(&batch).expect("update");
        assert!(stats.approx_kl.abs() < 1e-6 && stats.clip_fraction == 0.0, "{sampling}: KL {} clipped {}", stats.approx_kl, stats.clip_fraction);
    }
}
