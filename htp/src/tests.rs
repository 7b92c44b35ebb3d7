//! Network tests: masking, shapes, gradients, checkpoints.

use crate::checkpoint;
use crate::config::Architecture;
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
        assert_eq!(out.main_log_probs.expect("the HTP scores main nodes").dims(), [2, agents, main]);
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
    let loss = chosen.neg() + values.powi_scalar(2).mean() + out.main_log_probs.expect("the HTP scores main nodes").exp().powi_scalar(2).mean();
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
fn the_same_weights_always_make_the_same_bytes() {
    let device = Device::flex();
    let model = model(&device, 5);
    let first = checkpoint::to_bytes(&model, &small_config()).expect("bytes");
    for _ in 0..3 {
        assert!(checkpoint::to_bytes(&model, &small_config()).expect("bytes") == first, "two saves of one model differ");
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("htp.safetensors");
    let (loaded, _) = checkpoint::from_bytes(&path, first.clone(), &device).expect("load");
    assert!(checkpoint::to_bytes(&loaded, &small_config()).expect("bytes") == first, "a reloaded model saves differently");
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

/// Checks an autodiff gradient against one-sided finite differences of the same loss, `at(δ)`
/// being the loss with the input moved by δ. ReLUs (and max-pools) make the loss piecewise
/// smooth: where a kink lies within h, the gradient is one side's slope, so it must lie between
/// the one-sided differences (with slack).
fn assert_between_one_sided(analytic: f64, at: impl Fn(f32) -> f64, what: String) {
    let (h, centre) = (1e-2, at(0.0));
    let (forward, backward) = ((at(h as f32) - centre) / h, (centre - at(-h as f32)) / h);
    let slack = 2e-3 + 2e-2 * analytic.abs();
    assert!(
        analytic >= forward.min(backward) - slack && analytic <= forward.max(backward) + slack,
        "{what}: one-sided differences {backward} and {forward}, autodiff {analytic}"
    );
}

/// Saves `model` with `config` and loads it back: the config and every tensor survive.
/// Returns the file (and the folder that holds it while alive).
fn round_trip(model: &HtpModel, config: &HtpConfig) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("model.safetensors");
    checkpoint::save(&path, model, config).expect("save");
    let (loaded, back) = checkpoint::load(&path, &Device::flex()).expect("load");
    assert_eq!(&back, config);
    assert_eq!(loaded.actor.architecture(), config.architecture);
    assert_eq!(params(model), params(&loaded));
    (dir, path)
}

fn ncm_config() -> HtpConfig {
    HtpConfig { architecture: Architecture::Ncm, ..small_config() }
}

/// NCM's observation of a synthetic graph: its ghosts as frontiers, each its own main node,
/// no history (what `features::observe_frontiers` builds).
fn frontier_observation(agents: usize, frontiers: usize, seed: u64) -> HtpObservation {
    let mut o = HtpObservation::synthetic(sizes(agents, frontiers, 1, 0), seed);
    o.main = o.ghosts.clone();
    o.agent_main_distance = o.agent_ghost_distance.clone();
    o
}

#[test]
fn ncm_scores_every_frontier_with_padding_at_zero_and_ignores_what_it_has_no_use_for() {
    let device = Device::flex();
    let model = HtpModel::seeded(&ncm_config(), &device, 11).expect("valid config");
    assert_eq!(model.actor.architecture(), Architecture::Ncm);
    let (small, big) = (frontier_observation(2, 3, 1), frontier_observation(4, 9, 2));
    let alone = values(model.actor.forward(&HtpBatch::new(&[&small], &device).expect("valid")).log_probs.exp());
    let out = model.actor.forward(&HtpBatch::new(&[&small, &big], &device).expect("valid"));
    assert!(out.main_log_probs.is_none(), "NCM has no main-node selector");
    assert_eq!(out.log_probs.dims(), [2, 4, 9]);
    let padded = values(out.log_probs.exp());
    for agent in 0..small.n_agents() {
        let row = &padded[agent * 9..(agent + 1) * 9];
        assert!(row[3..].iter().all(|&p| p == 0.0), "padding frontiers have probability: {row:?}");
        assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        for j in 0..3 {
            assert!((row[j] - alone[agent * 3 + j]).abs() < 1e-5, "padding changed agent {agent}'s frontier {j}");
        }
    }
    // No memory: a history in the observation changes nothing.
    let mut remembering = small.clone();
    remembering.agent_history = vec![[0.3, -0.2, 1.0, 0.0, 0.0, 0.0]; 4];
    remembering.ghost_history = vec![[0.1, 0.4, 1.0, 0.0, 0.0, 0.0]; 4];
    let with_history = values(model.actor.forward(&HtpBatch::new(&[&remembering], &device).expect("valid")).log_probs.exp());
    assert_eq!(alone, with_history);
    // Distances do: they are NCM's edge features.
    let mut farther = small.clone();
    farther.agent_ghost_distance[0] += 1.0;
    let moved = values(model.actor.forward(&HtpBatch::new(&[&farther], &device).expect("valid")).log_probs.exp());
    assert_ne!(alone[..3], moved[..3]);
}

/// The NCM actor's autodiff gradient with respect to its frontier features and distances
/// agrees with central finite differences of the same loss.
#[test]
fn ncm_gradients_match_finite_differences() {
    let device = Device::flex().autodiff();
    let model = HtpModel::seeded(&ncm_config(), &device, 12).expect("valid config");
    let obs = [frontier_observation(3, 5, 3), frontier_observation(2, 4, 4)];
    let batch = HtpBatch::new(&[&obs[0], &obs[1]], &device).expect("valid");
    let actions = Tensor::<3, Int>::from_data(TensorData::new(vec![1i64, 4, 0, 2, 3, 0], [2, 3, 1]), &device);
    let loss_of = |features: Tensor<3>, distance: Tensor<3>| {
        let mut b = batch.clone();
        b.ghosts.features = features;
        b.agent_ghost_distance = distance;
        model.actor.forward(&b).log_probs.gather(2, actions.clone()).sum()
    };
    let (features, distance) = (batch.ghosts.features.clone().require_grad(), batch.agent_ghost_distance.clone().require_grad());
    let grads = loss_of(features.clone(), distance.clone()).backward();
    let flat = |t: Tensor<3>| t.into_data().try_to_vec::<f32>().expect("f32");
    for (leaf, which) in [(features, 0), (distance, 1)] {
        let grad = flat(leaf.grad(&grads).expect("gradient"));
        let base = flat(leaf.clone().detach());
        let dims = leaf.dims();
        for k in (0..base.len()).step_by(3) {
            let at = |delta: f32| {
                let mut v = base.clone();
                v[k] += delta;
                let t = Tensor::<3>::from_data(TensorData::new(v, dims), &device);
                let (f, d) = if which == 0 { (t, batch.agent_ghost_distance.clone()) } else { (batch.ghosts.features.clone(), t) };
                f64::from(loss_of(f, d).into_data().try_to_vec::<f32>().expect("f32")[0])
            };
            assert_between_one_sided(f64::from(grad[k]), at, format!("input {which} entry {k}"));
        }
    }
}

#[test]
fn ncm_checkpoints_keep_their_architecture_and_htp_files_do_not_name_one() {
    let device = Device::flex();
    let model = HtpModel::seeded(&ncm_config(), &device, 13).expect("valid config");
    let (_dir, path) = round_trip(&model, &ncm_config());
    let htp_json = serde_json::to_string(&small_config()).expect("json");
    assert!(!htp_json.contains("architecture"), "{htp_json}");
    let old: HtpConfig = serde_json::from_str(&htp_json).expect("an HTP file's config");
    assert_eq!(old.architecture, Architecture::Htp);
    // An NCM file's tensors do not fit an HTP network.
    let bytes = checkpoint::to_bytes(&model, &small_config()).expect("bytes");
    assert!(checkpoint::from_bytes(&path, bytes, &device).is_err());
}

/// A weight file's config without `node_features` (every file from before the wide unexplored
/// fraction) builds a network that reads the first five node features, whatever the sixth
/// holds; a config file without it, and a new file's config, read the sixth too; a width the
/// observations do not carry is refused.
#[test]
fn legacy_files_read_five_node_features_and_new_configs_all_six() {
    use crate::observation::{LEGACY_NODE_FEATURES, NODE_FEATURES};
    let mut json = serde_json::to_value(small_config()).expect("json");
    json.as_object_mut().expect("an object").remove("node_features").expect("new configs name it");
    let legacy = HtpConfig::from_file_json(&json.to_string()).expect("a legacy file's config");
    let config_file: HtpConfig = serde_json::from_value(json).expect("a config file without the field");
    let new_file = HtpConfig::from_file_json(&serde_json::to_string(&small_config()).expect("json")).expect("a new file's config");
    assert_eq!((legacy.node_features, config_file.node_features, new_file), (LEGACY_NODE_FEATURES, NODE_FEATURES, small_config()));
    for bad in [0, NODE_FEATURES + 1] {
        assert!(HtpConfig { node_features: bad, ..small_config() }.validate().is_err(), "{bad} node features");
    }
    let device = Device::flex();
    let obs = HtpObservation::synthetic(sizes(3, 4, 2, 2), 21);
    let mut wide = obs.clone();
    for node in wide.agents.iter_mut().chain(&mut wide.main).chain(&mut wide.ghosts) {
        node[NODE_FEATURES - 1] = 1.0 - node[NODE_FEATURES - 1];
    }
    let probs = |config: &HtpConfig, o: &HtpObservation| {
        let model = HtpModel::seeded(config, &device, 22).expect("valid config");
        values(model.actor.forward(&HtpBatch::new(&[o], &device).expect("valid")).log_probs.exp())
    };
    assert_eq!(probs(&legacy, &obs), probs(&legacy, &wide));
    assert_ne!(probs(&small_config(), &obs), probs(&small_config(), &wide));
}

fn ans_merge_config() -> HtpConfig {
    HtpConfig { architecture: Architecture::AnsMerge, ..HtpConfig::default() }
}

/// ANS-Merge's observation of a synthetic graph: one node per goal region (each its own main
/// node) and a seeded map image per agent (what `features::observe_map` builds).
fn map_observation(agents: usize, seed: u64) -> HtpObservation {
    use crate::observation::{GOAL_CELLS, MAP_VALUES};
    let mut o = HtpObservation::synthetic(sizes(agents, GOAL_CELLS, 1, 0), seed);
    o.main = o.ghosts.clone();
    o.agent_main_distance = o.agent_ghost_distance.clone();
    o.maps = (0..agents * MAP_VALUES).map(|i| ((i as u64 * 2_654_435_761 + seed * 97) >> 7) as u8).collect();
    o
}

/// A map network's region probabilities for each agent of `obs`, padded to the largest.
fn map_probs(model: &HtpModel, obs: &[&HtpObservation], device: &Device) -> Vec<f32> {
    values(model.actor.forward(&HtpBatch::new(obs, device).expect("valid")).log_probs.exp())
}

/// A fresh map network of `config` from `seed`, a 2-agent map observation, and its region
/// probabilities alone, after checking that padded beside a 4-agent observation its rows still
/// sum to one and do not change, and that the network has no main-node selector.
fn map_network_and_its_rows(config: &HtpConfig, seed: u64, device: &Device) -> (HtpModel, HtpObservation, Vec<f32>) {
    use crate::observation::GOAL_CELLS;
    let model = HtpModel::seeded(config, device, seed).expect("valid config");
    assert_eq!(model.actor.architecture(), config.architecture);
    let small = map_observation(2, 1);
    let big = map_observation(4, 2);
    let alone = map_probs(&model, &[&small], device);
    let out = model.actor.forward(&HtpBatch::new(&[&small, &big], device).expect("valid"));
    assert!(out.main_log_probs.is_none(), "the map networks have no main-node selector");
    assert_eq!(out.log_probs.dims(), [2, 4, GOAL_CELLS]);
    let padded = values(out.log_probs.exp());
    for agent in 0..small.n_agents() {
        let row = &padded[agent * GOAL_CELLS..(agent + 1) * GOAL_CELLS];
        assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        for (j, p) in row.iter().enumerate() {
            assert!((p - alone[agent * GOAL_CELLS + j]).abs() < 1e-5, "padding agents changed agent {agent}'s region {j}");
        }
    }
    (model, small, alone)
}

/// `o` with the start of its second agent's image inverted.
fn invert_second_image(o: &HtpObservation) -> HtpObservation {
    use crate::observation::MAP_VALUES;
    let mut changed = o.clone();
    for v in &mut changed.maps[MAP_VALUES..MAP_VALUES + 500] {
        *v = 255 - *v;
    }
    changed
}

#[test]
fn ans_merge_scores_each_agents_regions_from_its_own_map_image_alone() {
    use crate::observation::GOAL_CELLS;
    let device = Device::flex();
    let (model, small, alone) = map_network_and_its_rows(&ans_merge_config(), 21, &device);
    let probs = |o: &[&HtpObservation]| map_probs(&model, o, &device);
    // An agent's row reads its own image only; node features and distances are not its input.
    let mut other_image = invert_second_image(&small);
    other_image.ghosts[0][0] += 1.0;
    other_image.agent_ghost_distance[3] += 1.0;
    let changed = probs(&[&other_image]);
    assert_eq!(alone[..GOAL_CELLS], changed[..GOAL_CELLS], "agent 0's image is unchanged");
    assert_ne!(alone[GOAL_CELLS..], changed[GOAL_CELLS..], "agent 1's image changed");
    // Foreign candidate lists and missing images change the shapes, never panic.
    let mut short = small.clone();
    (short.ghosts, short.main, short.ghost_parent) = (short.ghosts[..5].to_vec(), short.main[..5].to_vec(), (0..5).collect());
    (short.agent_ghost_distance, short.agent_main_distance) = (vec![0.5; 10], vec![0.5; 10]);
    short.maps.clear();
    let out = model.actor.forward(&HtpBatch::new(&[&short], &device).expect("valid")).log_probs;
    assert_eq!(out.dims(), [1, 2, 5]);
    assert!(values(out.exp()).chunks(5).all(|row| (row.iter().sum::<f32>() - 1.0).abs() < 1e-5));
}

/// The map networks' autodiff gradient with respect to their map images lies between
/// one-sided finite differences of the same loss (ReLUs and max-pools are piecewise linear).
fn image_gradients_match_finite_differences(config: &HtpConfig, seed: u64) {
    let device = Device::flex().autodiff();
    let model = HtpModel::seeded(config, &device, seed).expect("valid config");
    let obs = [map_observation(3, 3), map_observation(2, 4)];
    let batch = HtpBatch::new(&[&obs[0], &obs[1]], &device).expect("valid");
    let actions = Tensor::<3, Int>::from_data(TensorData::new(vec![1i64, 40, 63, 2, 17, 0], [2, 3, 1]), &device);
    let loss_of = |maps: Tensor<3>| {
        let mut b = batch.clone();
        b.maps = Some(maps);
        model.actor.forward(&b).log_probs.gather(2, actions.clone()).sum()
    };
    let maps = batch.maps.clone().expect("images").require_grad();
    let grads = loss_of(maps.clone()).backward();
    let flat = |t: Tensor<3>| t.into_data().try_to_vec::<f32>().expect("f32");
    let grad = flat(maps.grad(&grads).expect("gradient"));
    let base = flat(maps.clone().detach());
    let dims = maps.dims();
    let mut nonzero = 0;
    for k in (0..base.len()).step_by(613) {
        let at = |delta: f32| {
            let mut v = base.clone();
            v[k] += delta;
            f64::from(loss_of(Tensor::<3>::from_data(TensorData::new(v, dims), &device)).into_data().try_to_vec::<f32>().expect("f32")[0])
        };
        nonzero += usize::from(grad[k] != 0.0);
        assert_between_one_sided(f64::from(grad[k]), at, format!("image entry {k}"));
    }
    assert!(nonzero > 5, "the images reach the loss ({nonzero} nonzero gradients sampled)");
}

#[test]
fn ans_merge_gradients_match_finite_differences() {
    image_gradients_match_finite_differences(&ans_merge_config(), 22);
}

/// A map network's checkpoint round-trips with its architecture, holds only its own actor
/// (under `actor_prefix`) and the critic, and a planner for `other` refuses it.
fn map_checkpoints_keep_their_architecture(config: &HtpConfig, actor_prefix: &str, other: Architecture) {
    let device = Device::flex();
    let model = HtpModel::seeded(config, &device, 23).expect("valid config");
    let (_dir, path) = round_trip(&model, config);
    assert!(params(&model).iter().all(|(name, _)| name.starts_with("critic.") || name.starts_with(actor_prefix)), "no graph layers in the actor");
    let refused = crate::HtpPlanner::from_file(other, &path, &device).map(|_| ());
    let expected = (other.name(), config.architecture.name());
    assert!(matches!(refused, Err(checkpoint::CheckpointError::Architecture { expected: e, found: f, .. }) if (e, f) == expected), "{refused:?}");
}

#[test]
fn ans_merge_checkpoints_keep_their_architecture() {
    map_checkpoints_keep_their_architecture(&ans_merge_config(), "actor.map_policy.", Architecture::Htp);
}

#[test]
fn observations_fit_only_the_network_whose_planner_builds_them() {
    use crate::features::fits;
    let graph = HtpObservation::synthetic(sizes(2, 4, 3, 1), 1);
    let map = map_observation(2, 2);
    assert!(fits(Architecture::Htp, &graph).is_ok() && fits(Architecture::Ncm, &graph).is_ok());
    assert!(fits(Architecture::AnsMerge, &map).is_ok() && fits(Architecture::Maans, &map).is_ok());
    assert_eq!(fits(Architecture::AnsMerge, &graph).map_err(|e| e.what), Err("without map images"));
    assert_eq!(fits(Architecture::Maans, &graph).map_err(|e| e.what), Err("without map images"));
    assert!(fits(Architecture::Htp, &map).is_err() && fits(Architecture::Ncm, &map).is_err());
    let mut few = map.clone();
    few.ghosts.truncate(5);
    let e = fits(Architecture::AnsMerge, &few).expect_err("not the goal grid");
    assert_eq!(e.to_string(), "an observation whose candidates are not the goal grid's regions does not fit the ans-merge network");
}

fn maans_config() -> HtpConfig {
    HtpConfig { architecture: Architecture::Maans, ..HtpConfig::default() }
}

#[test]
fn maans_scores_each_agents_regions_hearing_its_teammates_and_ignoring_padding() {
    use crate::observation::{GOAL_CELLS, MAP_VALUES};
    let device = Device::flex();
    let (model, small, alone) = map_network_and_its_rows(&maans_config(), 24, &device);
    let probs = |o: &[&HtpObservation]| map_probs(&model, o, &device);
    // Team attention: agent 0's row hears agent 1's image (ANS-Merge's would not).
    let other_image = invert_second_image(&small);
    let changed = probs(&[&other_image]);
    assert_ne!(alone[..GOAL_CELLS], changed[..GOAL_CELLS], "agent 0 hears its teammate");
    // The agents are a set: swapping their images swaps their rows.
    let mut swapped = small.clone();
    let (first, second) = small.maps.split_at(MAP_VALUES);
    swapped.maps = [second, first].concat();
    let swapped = probs(&[&swapped]);
    for (a, b) in swapped[..GOAL_CELLS].iter().zip(&alone[GOAL_CELLS..]).chain(swapped[GOAL_CELLS..].iter().zip(&alone[..GOAL_CELLS])) {
        assert!((a - b).abs() < 1e-5, "rows follow their images: {a} against {b}");
    }
    // A lone agent has no teammate to attend to and still gets a distribution.
    let lone = map_observation(1, 5);
    let row = probs(&[&lone]);
    assert!(row.iter().all(|p| p.is_finite() && *p > 0.0) && (row.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{row:?}");
}

#[test]
fn maans_gradients_match_finite_differences() {
    image_gradients_match_finite_differences(&maans_config(), 25);
}

#[test]
fn maans_checkpoints_keep_their_architecture() {
    map_checkpoints_keep_their_architecture(&maans_config(), "actor.team_former.", Architecture::AnsMerge);
}
