//! The HTP's building blocks (paper, Hierarchical Topological Planner): the shared node-encoder
//! [`Mlp`], the [`IndividualEncoder`] (self-attention within a graph), [`CrossAttention`]
//! (Memory Fusion of a graph with its history) and the [`RelationEncoder`] (agent ↔ node
//! matching from `f_dis` over projected features and FMM distances).
//!
//! Every block works on a whole padded batch at once (`[batch, nodes, width]`); attention skips
//! padding keys ([`crate::attention`]) and the Relation Encoder's softmaxes remove them by
//! additive biases of −10⁹ (see [`crate::batch`]); no block loops over nodes or graphs.

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::{relu, softmax};
use crate::attention::{cross_attention, self_attention};
use crate::linear::linear;
use burn::tensor::{Device, Tensor};

/// Layers with ReLU between them (not after the last): the paper's "MLP layer".
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    /// An MLP through the given widths (`widths[0]` in, last out).
    pub fn new(widths: &[usize], device: &Device) -> Self {
        Self {
            layers: widths.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect(),
        }
    }

    /// Width of the last dimension the MLP reads (0 for an empty one).
    pub fn input_width(&self) -> usize {
        self.layers.first().map_or(0, |l| l.weight.dims()[0])
    }

    /// Applies the MLP to the last dimension.
    pub fn forward<const D: usize>(&self, mut x: Tensor<D>) -> Tensor<D> {
        let last = self.layers.len().saturating_sub(1);
        for (i, layer) in self.layers.iter().enumerate() {
            x = linear(layer, x, i < last);
        }
        x
    }
}

/// Individual Encoder: `X ← X + f_in([X, W_V X · softmax(W_Q X · W_K X)ᵀ])`, multi-head, over
/// one graph's nodes.
#[derive(Module, Debug)]
pub struct IndividualEncoder {
    qkv: Linear,
    merge: Linear,
    update: Mlp,
    #[module(skip)]
    heads: usize,
}

impl IndividualEncoder {
    /// A block of width `d` with `heads` heads.
    pub fn new(d: usize, heads: usize, device: &Device) -> Self {
        Self {
            qkv: LinearConfig::new(d, 3 * d).init(device),
            merge: LinearConfig::new(d, d).init(device),
            update: Mlp::new(&[2 * d, 2 * d, d], device),
            heads,
        }
    }

    /// Updates `x` `[b, n, d]` given its validity mask `[b, n]`.
    pub fn forward(&self, x: Tensor<3>, valid: Tensor<2>) -> Tensor<3> {
        let message = linear(&self.merge, self_attention(linear(&self.qkv, x.clone(), false), valid, self.heads), false);
        x.clone() + self.update.forward(Tensor::cat(vec![x, message], 2))
    }
}

/// Memory Fusion's cross-attention: a current graph attends over its history graph,
/// `X ← X + f([X, attention(X, H)])` (an empty history holds the batch's start token).
#[derive(Module, Debug)]
pub struct CrossAttention {
    q: Linear,
    kv: Linear,
    merge: Linear,
    update: Mlp,
    #[module(skip)]
    heads: usize,
}

impl CrossAttention {
    /// A block of width `d` with `heads` heads.
    pub fn new(d: usize, heads: usize, device: &Device) -> Self {
        Self {
            q: LinearConfig::new(d, d).init(device),
            kv: LinearConfig::new(d, 2 * d).init(device),
            merge: LinearConfig::new(d, d).init(device),
            update: Mlp::new(&[2 * d, 2 * d, d], device),
            heads,
        }
    }

    /// Updates `x` `[b, n, d]` from `history` `[b, h, d]` with its validity mask `[b, h]`.
    pub fn forward(&self, x: Tensor<3>, history: Tensor<3>, history_valid: Tensor<2>) -> Tensor<3> {
        let kv = linear(&self.kv, history, false);
        let message = linear(&self.merge, cross_attention(linear(&self.q, x.clone(), false), kv, history_valid, self.heads), false);
        x.clone() + self.update.forward(Tensor::cat(vec![x, message], 2))
    }
}

/// Relation Encoder: matching scores `s(y, z) = f_dis([W_Q y, W_K z, d_fmm(y, z)])` between
/// agents `Y` and nodes `Z`, then `Y ← Y + f_re([Y, W_V Z · softmax_z(s)ᵀ])` and the same in the
/// other direction with `softmax_y`. A selector's last layer only scores (its updated features
/// would feed nothing), so it is built without the update half.
///
/// `f_dis`'s first layer applied to the concatenation equals `A·W_Q y + B·W_K z + c·d + b`; we
/// hold the products `A·W_Q` and `B·W_K` as one projection per side, so the pairwise work is one
/// broadcast add and one `relation_hidden → 1` projection per pair, not a concatenation of
/// `2·hidden + 1` numbers per pair. The function class is the paper's. `f_dis`'s output layer
/// has no bias: scores only enter softmaxes, which a constant shift does not change.
#[derive(Module, Debug)]
pub struct RelationEncoder {
    query: Linear,
    key: Linear,
    distance: Param<Tensor<1>>,
    score: Linear,
    update: Option<RelationUpdate>,
}

/// The update half of a Relation Encoder: messages both ways and residual MLPs.
#[derive(Module, Debug)]
pub struct RelationUpdate {
    value_nodes: Linear,
    value_agents: Linear,
    update_agents: Mlp,
    update_nodes: Mlp,
}

/// A Relation Encoder's outputs.
#[derive(Debug, Clone)]
pub struct Relation {
    /// Updated agents `[b, a, d]` (the inputs for a score-only layer).
    pub agents: Tensor<3>,
    /// Updated nodes `[b, n, d]` (the inputs for a score-only layer).
    pub nodes: Tensor<3>,
    /// Raw matching scores `[b, a, n]`, before any softmax or mask.
    pub scores: Tensor<3>,
}

impl RelationEncoder {
    /// A block of width `d` whose `f_dis` has `hidden` units; `update` false for a score-only
    /// last layer.
    pub fn new(d: usize, hidden: usize, update: bool, device: &Device) -> Self {
        Self {
            query: LinearConfig::new(d, hidden).init(device),
            key: LinearConfig::new(d, hidden).with_bias(false).init(device),
            distance: Param::from_tensor(Tensor::random([hidden], burn::tensor::Distribution::Uniform(-1.0, 1.0), device)),
            score: LinearConfig::new(hidden, 1).with_bias(false).init(device),
            update: update.then(|| RelationUpdate {
                value_nodes: LinearConfig::new(d, d).init(device),
                value_agents: LinearConfig::new(d, d).init(device),
                update_agents: Mlp::new(&[2 * d, 2 * d, d], device),
                update_nodes: Mlp::new(&[2 * d, 2 * d, d], device),
            }),
        }
    }

    /// Matches `agents` `[b, a, d]` with `nodes` `[b, n, d]` given `distance` `[b, a, n]` and
    /// the two key biases (`[b, 1, a]`, `[b, 1, n]`).
    pub fn forward(&self, agents: Tensor<3>, nodes: Tensor<3>, distance: Tensor<3>, agent_bias: Tensor<3>, node_bias: Tensor<3>) -> Relation {
        let hidden = self.distance.val().dims()[0];
        let u = linear(&self.query, agents.clone(), false).unsqueeze_dim::<4>(2);
        let v = linear(&self.key, nodes.clone(), false).unsqueeze_dim::<4>(1);
        let d = distance.unsqueeze_dim::<4>(3) * self.distance.val().reshape([1, 1, 1, hidden]);
        let scores: Tensor<3> = linear(&self.score, relu(u + v + d), false).squeeze_dim(3);
        let Some(up) = &self.update else {
            return Relation { agents, nodes, scores };
        };
        let to_nodes = softmax(scores.clone() + node_bias, 2);
        let agent_message = to_nodes.matmul(linear(&up.value_nodes, nodes.clone(), false));
        let to_agents = softmax(scores.clone().swap_dims(1, 2) + agent_bias, 2);
        let node_message = to_agents.matmul(linear(&up.value_agents, agents.clone(), false));
        Relation {
            agents: agents.clone() + up.update_agents.forward(Tensor::cat(vec![agents, agent_message], 2)),
            nodes: nodes.clone() + up.update_nodes.forward(Tensor::cat(vec![nodes, node_message], 2)),
            scores,
        }
    }
}
