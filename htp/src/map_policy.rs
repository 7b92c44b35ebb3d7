//! [`MapPolicy`]: the ANS-Merge baseline's actor, Active Neural SLAM's global policy (Chaplot
//! et al., ICLR 2020; Neural-SLAM `model.py`, `Global_Policy`) over each agent's map image of
//! the team's merged map, scoring the regions of a goal grid.
//!
//! Neural-SLAM's network: five 3 × 3 convolutions (32-64-128-64-32 channels) with four 2 × 2
//! max-pools over 8 × 240 × 240 maps, two 256-wide linear layers and a Gaussian over a goal in
//! [0, 1]². Ours keeps the shape at the size our 2-core budget trains in the HTP's env steps:
//! four convolutions ([`CONV_CHANNELS`]) with two max-pools over 8 × [`MAP_SIDE`]² images
//! (3.6 M multiply-adds per agent and decision against Neural-SLAM's 190 M), the same two
//! 256-wide layers, and a categorical over the [`GOAL_CELLS`] regions of the global map in place
//! of the Gaussian, so that the trainer, its losses and the planner treat it as they treat the
//! graph networks. As ANS samples its Gaussian in evaluation too, the planner samples this
//! categorical ([`crate::planner`]). Neural-SLAM's orientation embedding is left out: our
//! agents' goals are reached by an FMM planner, for which the heading does not matter.

use crate::observation::{GOAL_CELLS, MAP_CHANNELS, MAP_SIDE};
use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

/// Output channels of the four 3 × 3 convolutions (Neural-SLAM: 32-64-128-64-32).
pub const CONV_CHANNELS: [usize; 4] = [16, 32, 32, 16];
/// Width of the two hidden linear layers (Neural-SLAM's 256).
pub const HEAD_HIDDEN: usize = 256;
/// Convolutions followed by a 2 × 2 max-pool (the first two): 32² → 8² pixels.
const POOLED_CONVS: usize = 2;
/// Side of the last feature map.
const FEATURE_SIDE: usize = MAP_SIDE >> POOLED_CONVS;

/// 3 × 3 same-size convolutions from the [`MAP_CHANNELS`] image channels through `channels`.
pub fn map_convs(channels: &[usize], device: &Device) -> Vec<Conv2d> {
    let inputs = std::iter::once(MAP_CHANNELS).chain(channels.iter().copied());
    inputs.zip(channels).map(|(i, &o)| Conv2dConfig::new([i, o], [3, 3]).with_padding(PaddingConfig2d::Same).init(device)).collect()
}

/// ANS's global policy: convolutions over the map image, then an MLP to one logit per region.
#[derive(Module, Debug)]
pub struct MapPolicy {
    convs: Vec<Conv2d>,
    pool: MaxPool2d,
    hidden: Vec<Linear>,
    out: Linear,
}

impl MapPolicy {
    /// A freshly initialised policy.
    pub fn new(device: &Device) -> Self {
        let flat = CONV_CHANNELS[CONV_CHANNELS.len() - 1] * FEATURE_SIDE * FEATURE_SIDE;
        Self {
            convs: map_convs(&CONV_CHANNELS, device),
            pool: MaxPool2dConfig::new([2, 2]).init(),
            hidden: vec![LinearConfig::new(flat, HEAD_HIDDEN).init(device), LinearConfig::new(HEAD_HIDDEN, HEAD_HIDDEN).init(device)],
            out: LinearConfig::new(HEAD_HIDDEN, GOAL_CELLS).init(device),
        }
    }

    /// Region scores `[b, a, GOAL_CELLS]` from map images `[b, a, MAP_VALUES]`
    /// ([`crate::observation::MAP_VALUES`]).
    pub fn forward(&self, maps: Tensor<3>) -> Tensor<3> {
        let [b, a, _] = maps.dims();
        let mut x = maps.reshape([b * a, MAP_CHANNELS, MAP_SIDE, MAP_SIDE]);
        for (i, conv) in self.convs.iter().enumerate() {
            x = relu(conv.forward(x));
            if i < POOLED_CONVS {
                x = self.pool.forward(x);
            }
        }
        let mut h: Tensor<2> = x.flatten(1, 3);
        for layer in &self.hidden {
            h = relu(layer.forward(h));
        }
        self.out.forward(h).reshape([b, a, GOAL_CELLS])
    }
}
