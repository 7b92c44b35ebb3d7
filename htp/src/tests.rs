//! Network tests: masking, shapes, gradients, checkpoints.

use crate::checkpoint;
use crate::observation::SyntheticSizes;
use crate::{HtpBatch, HtpConfig, HtpModel, HtpObservation};
use burn::store::ModuleSnapshot;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};

fn sizes(agents: usize, main: usize, ghosts_per_main: usize, history_steps: usize) -> SyntheticSizes {
    SyntheticSizes { agents, main, ghosts_per_main, history_steps }
}

fn small_config() -> HtpConfig {
    HtpConfig { ghost_layers: 2, ..HtpConfig::default() }
}

fn model(device: &Device, seed: u64) -> HtpModel {
    HtpModel::seeded(&small_config(), device, seed).expect("valid config")
}

fn values(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

/// Every tensor of a module by path, as raw bytes.
fn params<M: ModuleSnapshot>(m: &M) -> Vec<(String, Vec<u8>)> {
    m.collect(None, None, false)
        .into_iter()
        .map(|t| {
            let (name, _, _, _, bytes) = t.into_parts().expect("tensor bytes");
            (name, bytes.to_vec())
        })
        .collect()
}

#[test]
fn padding_ghosts_get_exactly_zero_probability_and_rows_sum_to_one() {
    let device = Device::flex();
    let model = model(&device, 1);
    let small = HtpObservation::synthetic(sizes(2, 3, 2, 1), 1);
    let big = HtpObservation::synthetic(sizes(3, 8, 5, 4), 2);
    let batch = HtpBatch::new(&[&small, &big], &device).expect("valid");
    let out = model.actor.forward(&batch);
    let [b, a, g] = out.log_probs.dims();
    assert_eq!((b, a, g), (2, 3, 40));
    let probs = values(out.log_probs.exp());
    for row in 0..small.n_agents() {
        let p = &probs[row * g..(row + 1) * g];
        assert!(p[small.n_ghosts()..].iter().all(|&x| x == 0.0), "padding has probability: {:?}", &p[small.n_ghosts()..]);
        assert!(p[..small.n_ghosts()].iter().all(|&x| x > 0.0));
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
    for row in 0..big.n_agents() {
        let p = &probs[(a + row) * g..(a + row + 1) * g];
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
}

#[test]
fn padding_does_not_change_a_graphs_distribution() {
    let device = Device::flex();
    let model = model(&device, 2);
    let small = HtpObservation::synthetic(sizes(2, 3, 2, 1), 3);
    let big = HtpObservation::synthetic(sizes(4, 9, 4, 3), 4);
    let alone = values(model.actor.forward(&HtpBatch::new(&[&small], &device).expect("valid")).log_probs.exp());
    let padded = values(model.actor.forward(&HtpBatch::new(&[&small, &big], &device).expect("valid")).log_probs.exp());
    let g = small.n_ghosts();
    let padded_g = big.n_ghosts();
    for agent in 0..small.n_agents() {
        for j in 0..g {
            let (x, y) = (alone[agent * g + j], padded[agent * padded_g + j]);
            assert!((x - y).abs() < 1e-5, "agent {agent} ghost {j}: {x} alone vs {y} padded");
        }
    }
}

#[test]
fn output_shapes_follow_the_largest_graph_in_the_batch() {
    let device = Device::flex();
    let model = model(&device, 3);
    for (agents, main, per) in [(1, 1, 1), (2, 5, 3), (4, 20, 12)] {
        let a = HtpObservation::synthetic(sizes(agents, main, per, 2), 5);
        let b = HtpObservation::synthetic(sizes(1, 1, 1, 0), 6);
        let batch = HtpBatch::new(&[&a, &b], &device).expect("valid");
        let out = model.actor.forward(&batch);
        assert_eq!(out.log_probs.dims(), [2, agents, main * per]);
        assert_eq!(out.main_log_probs.dims(), [2, agents, main]);
        assert_eq!(model.critic.forward(&batch).dims(), [2, agents]);
    }
}

#[test]
fn one_adam_step_changes_every_parameter() {
    let device = Device::flex().autodiff();
    let mut model = model(&device, 4);
    let observations: Vec<HtpObservation> = (0..3).map(|i| HtpObservation::synthetic(sizes(3, 4, 3, 2), 10 + i)).collect();
    let refs: Vec<&HtpObservation> = observations.iter().collect();
    let batch = HtpBatch::new(&refs, &device).expect("valid");
    let before = params(&model);
    let out = model.actor.forward(&batch);
    let actions = Tensor::<3, Int>::from_data(TensorData::new(vec![1i64, 5, 7, 0, 2, 11, 3, 3, 9], [3, 3, 1]), &device);
    let chosen = out.log_probs.gather(2, actions).mean();
    let values = model.critic.forward(&batch);
    let loss = chosen.neg() + values.powi_scalar(2).mean() + out.main_log_probs.exp().powi_scalar(2).mean();
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    let mut optim = AdamConfig::new().init();
    model = optim.step(1e-3, model, grads);
    let after = params(&model);
    assert_eq!(before.len(), after.len());
    for ((name, b), (_, a)) in before.iter().zip(&after) {
        assert_ne!(b, a, "parameter {name} did not change");
    }
}

#[test]
fn checkpoint_round_trips_bit_exactly() {
    let device = Device::flex();
    let model = model(&device, 5);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("htp.safetensors");
    checkpoint::save(&path, &model, &small_config()).expect("save");
    let (loaded, config) = checkpoint::load(&path, &device).expect("load");
    assert_eq!(config, small_config());
    let (p, q) = (params(&model), params(&loaded));
    assert_eq!(p.len(), q.len());
    assert_eq!(p, q, "weights differ after a round trip");
    let obs = HtpObservation::synthetic(sizes(3, 6, 4, 2), 9);
    let batch = HtpBatch::new(&[&obs], &device).expect("valid");
    assert_eq!(values(model.actor.forward(&batch).log_probs), values(loaded.actor.forward(&batch).log_probs));
}

#[test]
fn corrupt_and_mismatched_weight_files_are_refused() {
    let device = Device::flex();
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("bad.safetensors");
    std::fs::write(&path, b"not a safetensors file").expect("write");
    let err = checkpoint::load(&path, &device).expect_err("garbage");
    assert!(err.to_string().contains("not an HTP weight file"), "{err}");
    let model = model(&device, 6);
    let mut bytes = checkpoint::to_bytes(&model, &small_config()).expect("bytes");
    bytes.truncate(bytes.len() / 2);
    assert!(checkpoint::from_bytes(&path, bytes, &device).is_err());
    let wrong = HtpConfig { ghost_layers: 1, ..small_config() };
    let other = HtpModel::new(&wrong, &device).expect("valid");
    let bytes = checkpoint::to_bytes(&other, &small_config()).expect("bytes");
    let err = checkpoint::from_bytes(&path, bytes, &device).expect_err("layers differ");
    assert!(err.to_string().contains("do not match"), "{err}");
    assert!(checkpoint::load(&dir.path().join("absent.safetensors"), &device).is_err());
}

#[test]
fn invalid_observations_name_their_fault() {
    let device = Device::flex();
    let mut obs = HtpObservation::synthetic(sizes(2, 3, 2, 1), 1);
    obs.agent_ghost_distance[3] = f32::NAN;
    let err = HtpBatch::new(&[&obs], &device).expect_err("NaN");
    assert!(err.to_string().contains("agent_ghost_distance"), "{err}");
    let mut obs = HtpObservation::synthetic(sizes(2, 3, 2, 1), 1);
    obs.ghost_parent[0] = 3;
    assert!(HtpBatch::new(&[&obs], &device).expect_err("parent").to_string().contains("parent"));
    let mut obs = HtpObservation::synthetic(sizes(2, 3, 2, 1), 1);
    obs.agent_main_distance.pop();
    assert!(HtpBatch::new(&[&obs], &device).expect_err("length").to_string().contains("agent_main_distance"));
    let mut obs = HtpObservation::synthetic(sizes(2, 3, 2, 1), 1);
    obs.ghosts.clear();
    obs.ghost_parent.clear();
    obs.agent_ghost_distance.clear();
    assert!(HtpBatch::new(&[&obs], &device).is_err());
}

/// Size buckets hold every observation once, keep equal graphs together, split small from
/// large graphs when that saves more padding than a batch costs, and each bucket's batch scores
/// its graphs as the one big batch does.
#[test]
fn size_buckets_cover_everything_split_by_size_and_score_as_one_batch() {
    use crate::batch::{BATCH_COST_NODES, set_sizes, size_buckets};
    let observations: Vec<HtpObservation> = (0..24u64)
        .map(|seed| if seed % 2 == 0 { HtpObservation::synthetic(sizes(3, 20, 6, 20), seed) } else { HtpObservation::synthetic(sizes(2, 2, 1, 0), seed) })
        .collect();
    let refs: Vec<&HtpObservation> = observations.iter().collect();
    let buckets = size_buckets(&refs);
    let mut seen: Vec<usize> = buckets.iter().flatten().copied().collect();
    seen.sort_unstable();
    assert_eq!(seen, (0..refs.len()).collect::<Vec<_>>(), "every observation exactly once");
    assert_eq!(buckets.len(), 2, "small and large graphs apart: {buckets:?}");
    assert!(buckets.iter().all(|b| b.windows(2).all(|w| w[0] < w[1]) && b.iter().all(|&i| i % 2 == b[0] % 2)), "one size per bucket, ascending: {buckets:?}");
    let cost = |bucket: &[usize]| bucket.len() * (0..6).map(|k| bucket.iter().map(|&i| set_sizes(refs[i])[k]).max().unwrap_or(0)).sum::<usize>() + BATCH_COST_NODES;
    let all: Vec<usize> = (0..refs.len()).collect();
    assert!(buckets.iter().map(|b| cost(b)).sum::<usize>() < cost(&all), "the split costs less than one batch");
    let same: Vec<&HtpObservation> = (0..5).map(|_| refs[0]).collect();
    assert_eq!(size_buckets(&same).len(), 1, "equal graphs share one bucket");
    assert!(size_buckets(&[]).is_empty());
    let device = Device::flex();
    let m = model(&device, 3);
    let whole = m.actor.forward(&HtpBatch::new(&refs, &device).expect("batch")).log_probs;
    let [_, a_max, g_max] = whole.dims();
    let whole = values(whole);
    for bucket in &buckets {
        let part: Vec<&HtpObservation> = bucket.iter().map(|&i| refs[i]).collect();
        let out = m.actor.forward(&HtpBatch::new(&part, &device).expect("batch")).log_probs;
        let [_, a_b, g_b] = out.dims();
        let out = values(out);
        for (row, &i) in bucket.iter().enumerate() {
            for agent in 0..refs[i].n_agents() {
                for ghost in 0..refs[i].n_ghosts() {
                    let (x, y) = (out[(row * a_b + agent) * g_b + ghost], whole[(i * a_max + agent) * g_max + ghost]);
                    assert!((x - y).abs() < 1e-4, "graph {i}, agent {agent}, ghost {ghost}: {x} vs {y}");
                }
            }
        }
    }
}
