//! [`TeamFormer`]: the MAANS baseline's actor, the Spatial-TeamFormer of MAANS (Yu et al.,
//! "Learning Efficient Multi-Agent Cooperative Visual Exploration", IROS 2023; zoeyuchao/maans
//! `onpolicy/algorithms/utils/invariant.py`, `AlterEncoder`) over each agent's map image of the
//! team's merged map, scoring the regions of a goal grid.
//!
//! MAANS turns each agent's map into a grid of [`GOAL_CELLS`] feature tokens with a CNN, adds a
//! learned embedding per grid cell, then alternates, `depth` = 2 times, spatial attention
//! (among one agent's tokens) and team attention (among the agents' tokens of one grid cell),
//! and ends with a cross-attention from the acting agent's tokens to the other agents' tokens of
//! the same cell; a head scores every cell. Ours keeps that data flow with the HTP's widths
//! (`hidden` 32, `heads` 4, where MAANS has 128 and 4) to train in the HTP's budget on 2 cores,
//! and its CNN's 8 × 8 output grid is the goal grid itself, so token `k` scores region `k`.
//!
//! One deviation: MAANS runs the whole encoder once per acting agent, with a separate input
//! layer and an index embedding for "self" and for each other agent (so an agent's view of the
//! team depends on the order the others come in). Ours runs it once per team, every agent's
//! tokens through the same layers, which costs `1 / N` of MAANS's and treats the agents as a
//! set: an agent's identity is in its own image (its position and trail channels) and in the
//! final cross-attention, where its tokens are the queries and the others' the keys.

use crate::attention::cross_attention;
use crate::layers::{IndividualEncoder, Mlp};
use crate::linear::linear;
use crate::map_policy::map_convs;
use crate::observation::{GOAL_CELLS, GOAL_GRID_SIDE, MAP_CHANNELS, MAP_SIDE};
use burn::module::{Module, Param};
use burn::nn::conv::Conv2d;
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Distribution, Tensor};

/// Output channels of the CNN's 3 × 3 convolutions; the first two are followed by a 2 × 2
/// max-pool, which takes [`MAP_SIDE`]² pixels to the [`GOAL_GRID_SIDE`]² goal grid.
pub const TOKEN_CONV_CHANNELS: [usize; 3] = [16, 32, 32];
/// Alternations of spatial and team attention (MAANS's `depth`).
pub const FORMER_DEPTH: usize = 2;
/// Convolutions followed by a max-pool.
const POOLED_CONVS: usize = 2;
const _: () = assert!(MAP_SIDE >> POOLED_CONVS == GOAL_GRID_SIDE, "the CNN's grid is the goal grid");

/// The Spatial-TeamFormer: a CNN to one token per goal region, spatial and team attention,
/// the acting agent's cross-attention to its teammates, one score per region.
#[derive(Module, Debug)]
pub struct TeamFormer {
    convs: Vec<Conv2d>,
    pool: MaxPool2d,
    embed: Linear,
    region_embedding: Param<Tensor<2>>,
    spatial: Vec<IndividualEncoder>,
    team: Vec<IndividualEncoder>,
    to_query: Linear,
    to_key_value: Linear,
    merge: Linear,
    update: Mlp,
    head: Mlp,
    #[module(skip)]
    heads: usize,
}

impl TeamFormer {
    /// A freshly initialised network of token width `d` with `heads` attention heads.
    pub fn new(d: usize, heads: usize, device: &Device) -> Self {
        let conv_out = TOKEN_CONV_CHANNELS[TOKEN_CONV_CHANNELS.len() - 1];
        Self {
            convs: map_convs(&TOKEN_CONV_CHANNELS, device),
            pool: MaxPool2dConfig::new([2, 2]).init(),
            embed: LinearConfig::new(conv_out, d).init(device),
            // MAANS draws its position embedding from N(0, 1); ours is N(0, 0.1), near the
            // scale of the fresh tokens it is added to, so it does not drown them at the start.
            region_embedding: Param::from_tensor(Tensor::random([GOAL_CELLS, d], Distribution::Normal(0.0, 0.1), device)),
            spatial: (0..FORMER_DEPTH).map(|_| IndividualEncoder::new(d, heads, device)).collect(),
            team: (0..FORMER_DEPTH).map(|_| IndividualEncoder::new(d, heads, device)).collect(),
            to_query: LinearConfig::new(d, d).init(device),
            to_key_value: LinearConfig::new(d, 2 * d).init(device),
            merge: LinearConfig::new(d, d).init(device),
            update: Mlp::new(&[2 * d, 2 * d, d], device),
            head: Mlp::new(&[d, d, 1], device),
            heads,
        }
    }

    /// Region scores `[b, a, GOAL_CELLS]` from map images `[b, a, MAP_VALUES]`
    /// ([`crate::observation::MAP_VALUES`]) and the agent mask `[b, a]` (1 for real agents;
    /// padding agents are never attended to, and their rows are garbage).
    pub fn forward(&self, maps: Tensor<3>, agents: Tensor<2>) -> Tensor<3> {
        let [b, a, _] = maps.dims();
        let (g, device) = (GOAL_CELLS, maps.device());
        let mut x = maps.reshape([b * a, MAP_CHANNELS, MAP_SIDE, MAP_SIDE]);
        for (i, conv) in self.convs.iter().enumerate() {
            x = relu(conv.forward(x));
            if i < POOLED_CONVS {
                x = self.pool.forward(x);
            }
        }
        let channels = x.dims()[1];
        let features: Tensor<3> = x.reshape([b * a, channels, g]).swap_dims(1, 2);
        let d = self.region_embedding.val().dims()[1];
        let mut tokens = linear(&self.embed, features, false) + self.region_embedding.val().unsqueeze_dim::<3>(0);
        let all_regions = Tensor::ones([b * a, g], &device);
        // Team attention runs over the agents of one (graph, region): `[b·g, a, d]`.
        let team_valid = agents.clone().unsqueeze_dim::<3>(1).repeat_dim(1, g).reshape([b * g, a]);
        let by_region = |t: Tensor<3>| t.reshape([b, a, g, d]).swap_dims(1, 2).reshape([b * g, a, d]);
        let by_agent = |t: Tensor<3>| t.reshape([b, g, a, d]).swap_dims(1, 2).reshape([b * a, g, d]);
        for (spatial, team) in self.spatial.iter().zip(&self.team) {
            tokens = spatial.forward(tokens, all_regions.clone());
            tokens = by_agent(team.forward(by_region(tokens), team_valid.clone()));
        }
        let tokens = self.attend_to_teammates(by_region(tokens), agents);
        let scores: Tensor<3> = self.head.forward(tokens).reshape([b, g, a]);
        scores.swap_dims(1, 2)
    }

    /// MAANS's last cross-attention: every agent's token of a region attends to the other real
    /// agents' tokens of that region. `tokens` `[b·g, a, d]`, `agents` the mask `[b, a]`;
    /// returns `[b·g, a, d]`. A lone agent's message is zero, as MAANS skips the layer then.
    fn attend_to_teammates(&self, tokens: Tensor<3>, agents: Tensor<2>) -> Tensor<3> {
        let [bg, a, d] = tokens.dims();
        let b = agents.dims()[0];
        let g = bg / b;
        let device = tokens.device();
        let others: Tensor<2> = Tensor::ones([a, a], &device) - Tensor::eye(a, &device);
        // Per (graph, acting agent), which keys are teammates: `[b, a, a]`.
        let teammates = agents.clone().unsqueeze_dim::<3>(1) * others.unsqueeze_dim::<3>(0);
        let has_teammates: Tensor<3> = teammates.clone().sum_dim(2).clamp_max(1.0);
        // A lone agent attends to itself, so that no row is empty; its message is then zeroed.
        let alone = (has_teammates.clone().neg() + 1.0) * Tensor::<2>::eye(a, &device).unsqueeze_dim::<3>(0);
        let keys_valid = (teammates + alone).unsqueeze_dim::<4>(1).repeat_dim(1, g).reshape([bg * a, a]);
        let queries = linear(&self.to_query, tokens.clone(), false).reshape([bg * a, 1, d]);
        let key_values = linear(&self.to_key_value, tokens.clone(), false).unsqueeze_dim::<4>(1).repeat_dim(1, a).reshape([bg * a, a, 2 * d]);
        let message = cross_attention(queries, key_values, keys_valid, self.heads).reshape([bg, a, d]);
        let message = linear(&self.merge, message, false) * has_teammates.unsqueeze_dim::<4>(1).repeat_dim(1, g).reshape([bg, a, 1]);
        tokens.clone() + self.update.forward(Tensor::cat(vec![tokens, message], 2))
    }
}
