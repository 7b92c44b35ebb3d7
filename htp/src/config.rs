//! [`HtpConfig`]: the sizes of the HTP network, serde-loadable, with the paper's and the official
//! code's values as defaults (reference §7.2).

use serde::{Deserialize, Serialize};

/// Sizes of the Hierarchical Topological Planner and its critic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HtpConfig {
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
    /// [Individual, Relation] layer pairs in the Ghost Node Selector (official 3).
    pub ghost_layers: usize,
    /// Hidden width of the critic's value head.
    pub critic_hidden: usize,
}

impl Default for HtpConfig {
    fn default() -> Self {
        Self {
            hidden: 32,
            heads: 4,
            encoder_widths: vec![32, 64, 128, 256],
            relation_hidden: 32,
            main_layers: 1,
            ghost_layers: 3,
            critic_hidden: 64,
        }
    }
}

/// A configuration that cannot build a network.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ConfigError {
    /// A width or count is zero.
    #[error("HTP config: `{0}` must be at least 1")]
    Zero(&'static str),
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
        if self.hidden % self.heads != 0 {
            return Err(ConfigError::Heads { hidden: self.hidden, heads: self.heads });
        }
        Ok(())
    }
}
