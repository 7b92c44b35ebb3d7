//! [`HtpBatch`]: observations padded to common sizes and turned into tensors, with masks, so
//! the network handles many graphs of different sizes in one call.
//!
//! Masks are float tensors (1 valid, 0 padding) because they enter arithmetic: biases
//! (`(mask − 1) · 10⁹`, which give padding exactly zero probability), masked pooling, and the
//! fused attention, which skips padding keys. Empty history graphs hold a
//! [`START_TOKEN`], so no set is ever all padding.

use crate::observation::{GLOBAL_FEATURES, HtpObservation, MAP_VALUES, NODE_FEATURES, NodeFeatures, ObservationError};
use burn::tensor::{Device, Int, Tensor, TensorData};

/// Additive attention bias for padding; `exp(-1e9)` is exactly zero in f32.
pub const MASK_BIAS: f32 = -1.0e9;

/// A padded set of nodes with its validity mask.
#[derive(Debug, Clone)]
pub struct NodeSet {
    /// Features `[batch, nodes, NODE_FEATURES]`.
    pub features: Tensor<3>,
    /// Validity `[batch, nodes]`, 1 valid and 0 padding.
    pub mask: Tensor<2>,
}

impl NodeSet {
    /// Attention bias over this set as keys, `[batch, 1, nodes]`.
    pub fn key_bias(&self) -> Tensor<3> {
        (self.mask.clone() - 1.0).mul_scalar(-MASK_BIAS).unsqueeze_dim(1)
    }

    /// Nodes per graph including padding.
    pub fn len(&self) -> usize {
        self.mask.dims()[1]
    }

    /// True when the padded size is zero (never for a built batch).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Observations as padded tensors.
#[derive(Debug, Clone)]
pub struct HtpBatch {
    /// Agents.
    pub agents: NodeSet,
    /// Main nodes.
    pub main: NodeSet,
    /// Ghost nodes.
    pub ghosts: NodeSet,
    /// Parent main node of each ghost `[batch, ghosts]` (0 for padding).
    pub ghost_parent: Tensor<2, Int>,
    /// Agent history.
    pub agent_history: NodeSet,
    /// Past main-node goals.
    pub main_history: NodeSet,
    /// Past ghost goals.
    pub ghost_history: NodeSet,
    /// Agent → main node distances `[batch, agents, main]`.
    pub agent_main_distance: Tensor<3>,
    /// Agent → ghost distances `[batch, agents, ghosts]`.
    pub agent_ghost_distance: Tensor<3>,
    /// Critic globals `[batch, GLOBAL_FEATURES]`.
    pub globals: Tensor<2>,
    /// ANS-Merge's and MAANS's map images `[batch, agents, MAP_VALUES]` in 0..1 when any observation has
    /// them (zeros for padding agents and for observations without), else `None`.
    pub maps: Option<Tensor<3>>,
}

/// The node an empty history graph holds: a history-labelled node at the team centroid, so
/// every set has a valid member and no attention row is all padding.
pub const START_TOKEN: NodeFeatures = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];

fn node_set(sets: &[&[NodeFeatures]], device: &Device) -> NodeSet {
    let n = sets.iter().map(|s| s.len()).max().unwrap_or(0).max(1);
    let b = sets.len();
    let mut features = vec![0.0f32; b * n * NODE_FEATURES];
    let mut mask = vec![0.0f32; b * n];
    for (i, set) in sets.iter().enumerate() {
        let start = [START_TOKEN];
        let set: &[NodeFeatures] = if set.is_empty() { &start } else { set };
        for (j, node) in set.iter().enumerate() {
            let at = (i * n + j) * NODE_FEATURES;
            features[at..at + NODE_FEATURES].copy_from_slice(node);
            mask[i * n + j] = 1.0;
        }
    }
    NodeSet {
        features: Tensor::from_data(TensorData::new(features, [b, n, NODE_FEATURES]), device),
        mask: Tensor::from_data(TensorData::new(mask, [b, n]), device),
    }
}

/// Pads row-major `rows × cols` matrices into `[batch, max_rows, max_cols]`.
fn matrices(mats: &[(&[f32], usize, usize)], rows: usize, cols: usize, device: &Device) -> Tensor<3> {
    let b = mats.len();
    let mut out = vec![0.0f32; b * rows * cols];
    for (i, &(m, r, c)) in mats.iter().enumerate() {
        for row in 0..r {
            let dst = (i * rows + row) * cols;
            out[dst..dst + c].copy_from_slice(&m[row * c..(row + 1) * c]);
        }
    }
    Tensor::from_data(TensorData::new(out, [b, rows, cols]), device)
}

impl HtpBatch {
    /// Validates and pads observations into one batch on `device`.
    pub fn new(observations: &[&HtpObservation], device: &Device) -> Result<Self, ObservationError> {
        for o in observations {
            o.validate()?;
        }
        Ok(Self::from_valid(observations, device))
    }

    /// Pads observations already validated.
    fn from_valid(obs: &[&HtpObservation], device: &Device) -> Self {
        let set = |f: fn(&HtpObservation) -> &[NodeFeatures]| node_set(&obs.iter().map(|o| f(o)).collect::<Vec<_>>(), device);
        let agents = set(|o| &o.agents);
        let main = set(|o| &o.main);
        let ghosts = set(|o| &o.ghosts);
        let (a, m, g) = (agents.len(), main.len(), ghosts.len());
        let b = obs.len();
        let mut parent = vec![0i64; b * g];
        for (i, o) in obs.iter().enumerate() {
            for (j, &p) in o.ghost_parent.iter().enumerate() {
                parent[i * g + j] = i64::from(p);
            }
        }
        let am: Vec<_> = obs.iter().map(|o| (o.agent_main_distance.as_slice(), o.n_agents(), o.main.len())).collect();
        let ag: Vec<_> = obs.iter().map(|o| (o.agent_ghost_distance.as_slice(), o.n_agents(), o.n_ghosts())).collect();
        let globals: Vec<f32> = obs.iter().flat_map(|o| o.globals).collect();
        let maps = obs.iter().any(|o| !o.maps.is_empty()).then(|| {
            let mut values = vec![0.0f32; b * a * MAP_VALUES];
            for (i, o) in obs.iter().enumerate() {
                let dst = &mut values[i * a * MAP_VALUES..][..o.maps.len()];
                for (v, &q) in dst.iter_mut().zip(&o.maps) {
                    *v = f32::from(q) / 255.0;
                }
            }
            Tensor::from_data(TensorData::new(values, [b, a, MAP_VALUES]), device)
        });
        Self {
            maps,
            agent_history: set(|o| &o.agent_history),
            main_history: set(|o| &o.main_history),
            ghost_history: set(|o| &o.ghost_history),
            ghost_parent: Tensor::from_data(TensorData::new(parent, [b, g]), device),
            agent_main_distance: matrices(&am, a, m, device),
            agent_ghost_distance: matrices(&ag, a, g, device),
            globals: Tensor::from_data(TensorData::new(globals, [b, GLOBAL_FEATURES]), device),
            agents,
            main,
            ghosts,
        }
    }

    /// Graphs in the batch.
    pub fn size(&self) -> usize {
        self.agents.mask.dims()[0]
    }
}

/// The fixed cost of one more padded batch in a training step, in padded nodes: its few
/// hundred tensor ops and their autodiff steps cost about as much as this many nodes of
/// work, so [`size_buckets`] only splits where that saves more padding than it costs.
/// Measured on `mantm bench update --real` (2 cores): 400 → 14.4 s, 1500 → 13.9 s, 5000 →
/// 15.8 s; one bucket per set of graphs (no split) 19.0 s, a split at every 25 % of padding
/// (about 45 batches of 1–3 graphs per shard) 21.4 s.
pub const BATCH_COST_NODES: usize = 1500;

/// Node counts of an observation's six sets (an empty history counts its start token).
pub fn set_sizes(o: &HtpObservation) -> [usize; 6] {
    [o.agents.len(), o.main.len(), o.ghosts.len(), o.agent_history.len(), o.main_history.len(), o.ghost_history.len()].map(|n| n.max(1))
}

/// Groups `observations` (indices into the slice) into buckets of similar size, so that one
/// [`HtpBatch`] per bucket pads less than one batch of them all: graphs grow over an episode
/// (a few ghosts and no history at the start, dozens of each later), and a batch pads every set
/// to its largest member. Observations are ordered by node count and cut into consecutive runs
/// that minimise padded nodes plus [`BATCH_COST_NODES`] per batch (exactly, by dynamic
/// programming over the cut points). Each bucket's indices are ascending. The batches compute
/// what the single batch would, up to float rounding.
pub fn size_buckets(observations: &[&HtpObservation]) -> Vec<Vec<usize>> {
    let sizes: Vec<[usize; 6]> = observations.iter().map(|o| set_sizes(o)).collect();
    let mut order: Vec<usize> = (0..observations.len()).collect();
    order.sort_by_key(|&i| (sizes[i].iter().sum::<usize>(), sizes[i][2], i));
    let n = order.len();
    // best[j]: the least cost of the first j observations; cut[j]: where its last run starts.
    let (mut best, mut cut) = (vec![0usize; n + 1], vec![0usize; n + 1]);
    for j in 1..=n {
        let mut max = [0usize; 6];
        best[j] = usize::MAX;
        for i in (0..j).rev() {
            for (m, s) in max.iter_mut().zip(sizes[order[i]]) {
                *m = (*m).max(s);
            }
            let cost = best[i] + (j - i) * max.iter().sum::<usize>() + BATCH_COST_NODES;
            if cost < best[j] {
                (best[j], cut[j]) = (cost, i);
            }
        }
    }
    let mut buckets = Vec::new();
    let mut j = n;
    while j > 0 {
        let mut bucket = order[cut[j]..j].to_vec();
        bucket.sort_unstable();
        buckets.push(bucket);
        j = cut[j];
    }
    buckets.reverse();
    buckets
}
