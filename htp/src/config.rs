//! [`HtpConfig`]: the sizes of the HTP network, serde-loadable, with the paper's and the official
//! code's values as defaults (reference §7.2).

use serde::{Deserialize, Serialize};

/// Which policy network the sizes build: all read the same observation type (ANS-Merge and MAANS add
/// their map channels) and share the critic, the trainer, the wire format and the planner around them.
/// Its name is the planner name with the shipped weights (`NAME:PATH` and `NAME:fresh` name it with
/// other weights); `ALL` is in discriminant order, the index of its shipped and fresh weights.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Architecture {
    /// The paper's Hierarchical Topological Planner over main and ghost nodes.
    #[default]
    Htp,
    /// NeuralCoMapping's (Ye et al., CVPR 2022) multiplex graph network over agents and
    /// frontier nodes, decoded by bipartite matching: the paper's NCM baseline.
    Ncm,
    /// Active Neural SLAM's global policy (Chaplot et al., ICLR 2020) on the team's merged map:
    /// a CNN over metric-map channels choosing a goal region, the paper's ANS-Merge baseline.
    #[serde(rename = "ans-merge")]
    AnsMerge,
    /// MAANS's Spatial-TeamFormer (Yu et al., IROS 2023) over the same metric-map channels:
    /// spatial attention within each agent's map tokens and team attention across agents,
    /// choosing a goal region; the paper's MAANS baseline.
    Maans,
}

mantm_common::cli_names!(Architecture, "network", [Htp => "htp", Ncm => "ncm", AnsMerge => "ans-merge", Maans => "maans"]);

impl Architecture {
    /// Whether the network reads map images and chooses among the goal grid's regions
    /// (ANS-Merge, MAANS) rather than among graph nodes.
    pub const fn reads_maps(self) -> bool {
        matches!(self, Self::AnsMerge | Self::Maans)
    }

    fn is_htp(&self) -> bool {
        *self == Self::Htp
    }
}

/// Sizes of the Hierarchical Topological Planner (or the NCM baseline) and its critic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HtpConfig {
    /// The policy network (absent in HTP files, which stay as they were).
    #[serde(skip_serializing_if = "Architecture::is_htp")]
    pub architecture: Architecture,
    /// Node feature width after the shared encoder (official 32).
    pub hidden: usize,
    /// Attention heads (official 4, head width 8).
    pub heads: usize,
    /// Hidden widths of the shared node encoder MLP (official 32-64-128-256).
    pub encoder_widths: Vec<usize>,
    /// Hidden width of the Relation Encoder's pairwise MLP `f_dis` (official 32).
    pub relation_hidden: usize,
    /// [Individual, Relation] layer pairs in the Main Node Selector (official 1).
    pub main_layers: usize,
    /// [Individual, Relation] layer pairs in the Ghost Node Selector (official 3); in NCM the
    /// multiplex layers (intra-graph attention, then agent–frontier message passing).
    pub ghost_layers: usize,
    /// Hidden width of the critic's value head.
    pub critic_hidden: usize,
    /// Node features the encoders read, the first of each node's
    /// [`NODE_FEATURES`](crate::observation::NODE_FEATURES): all of them by default; weight files
    /// whose config lacks the field (the baselines', older HTP files) read the
    /// [`LEGACY_NODE_FEATURES`](crate::observation::LEGACY_NODE_FEATURES) they were trained on
    /// ([`HtpConfig::from_file_json`]).
    pub node_features: usize,
}

impl Default for HtpConfig {
    fn default() -> Self {
        Self {
            architecture: Architecture::Htp,
            hidden: 32,
            heads: 4,
            encoder_widths: vec![32, 64, 128, 256],
            relation_hidden: 32,
            main_layers: 1,
            ghost_layers: 3,
            critic_hidden: 64,
            node_features: crate::observation::NODE_FEATURES,
        }
    }
}

/// A configuration that cannot build a network.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ConfigError {
    /// A width or count is zero.
    #[error("HTP config: `{0}` must be at least 1")]
    Zero(&'static str),
    /// More node features read than observations carry, or none.
    #[error("HTP config: `node_features` is {0}, must be 1..={max}", max = crate::observation::NODE_FEATURES)]
    NodeFeatures(usize),
    /// Heads do not divide the hidden width.
    #[error("HTP config: hidden width {hidden} is not a multiple of {heads} heads")]
    Heads {
        /// Hidden width.
        hidden: usize,
        /// Heads.
        heads: usize,
    },
}

impl HtpConfig {
    /// The config stored in a weight file: as a config file reads it, except that a file
    /// written before `node_features` existed reads the five features it was trained on.
    pub fn from_file_json(json: &str) -> Result<Self, serde_json::Error> {
        let mut value: serde_json::Value = serde_json::from_str(json)?;
        if let Some(fields) = value.as_object_mut() {
            fields.entry("node_features").or_insert(crate::observation::LEGACY_NODE_FEATURES.into());
        }
        serde_json::from_value(value)
    }

    /// Checks that the sizes build a network.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (name, v) in [
            ("hidden", self.hidden),
            ("heads", self.heads),
            ("relation_hidden", self.relation_hidden),
            ("main_layers", self.main_layers),
            ("ghost_layers", self.ghost_layers),
            ("critic_hidden", self.critic_hidden),
        ] {
            if v == 0 {
                return Err(ConfigError::Zero(name));
            }
        }
        if self.encoder_widths.contains(&0) {
            return Err(ConfigError::Zero("encoder_widths"));
        }
        if !(1..=crate::observation::NODE_FEATURES).contains(&self.node_features) {
            return Err(ConfigError::NodeFeatures(self.node_features));
        }
        if self.hidden % self.heads != 0 {
            return Err(ConfigError::Heads { hidden: self.hidden, heads: self.heads });
        }
        Ok(())
    }
}
