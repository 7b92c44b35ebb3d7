//! [`HtpBatch`]: observations padded to common sizes and turned into tensors, with masks, so
//! the network handles many graphs of different sizes in one call.
//!
//! Masks are float tensors (1 valid, 0 padding) because they enter arithmetic: biases
//! (`(mask − 1) · 10⁹`, which give padding exactly zero probability), masked pooling, and the
//! fused attention, which skips padding keys. Empty history graphs hold a
//! [`START_TOKEN`], so no set is ever all padding.

use crate::observation::{GLOBAL_FEATURES, HtpObservation, NODE_FEATURES, NodeFeatures, ObservationError};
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
}

/// The node an empty history graph holds: a history-labelled node at the team centroid, so
/// every set has a valid member and no attention row is all padding.
pub const START_TOKEN: NodeFeatures = [0.0, 0.0, 1.0, 0.0, 0.0];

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
        Self {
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
