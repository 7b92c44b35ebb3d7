//! [`TrainConfig`]: every training hyper-parameter in one serde file, defaults from the official
//! MANTM train script (reference §8) unless a doc comment says otherwise.

use mantm_common::planners::Replan;
use mantm_htp::HtpConfig;
use mantm_htp::observation::CriticGlobal;
use mantm_htp::rl::reward::RewardConfig;
use mantm_htp::rl::rollout::{EpisodeRules, Sampling};
use serde::{Deserialize, Serialize};

/// MAPPO settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Actor learning rate (official 5e-4).
    pub actor_lr: f64,
    /// Critic learning rate (official 2.5e-5).
    pub critic_lr: f64,
    /// Adam epsilon (official 1e-5).
    pub adam_eps: f32,
    /// PPO epochs per batch (official 4).
    pub epochs: usize,
    /// Minibatches per epoch (official 5).
    pub minibatches: usize,
    /// Policy and value clip (official 0.2).
    pub clip: f64,
    /// Entropy bonus (official 1e-4).
    pub entropy_coef: f64,
    /// Value-loss weight (official 3).
    pub value_coef: f64,
    /// Huber δ of the value loss (official 10).
    pub huber_delta: f64,
    /// Global gradient-norm clip per optimiser, actor and critic each (official 10; see
    /// [`super::grad_norm`]).
    pub max_grad_norm: f32,
    /// Discount per decision (official 0.99 per global step).
    pub gamma: f64,
    /// GAE λ (official 0.95).
    pub gae_lambda: f64,
    /// Value normaliser decay (official 0.99999).
    pub value_norm_beta: f64,
    /// Updates at the start that train only the critic (official 0). After a behaviour-cloning
    /// warm start the critic knows nothing, so its advantages are noise that walks the actor
    /// away from the cloned policy; a few critic-only updates prevent that.
    pub critic_warmup_updates: u64,
    /// Stop an update's epochs early once the mean approximate KL of an epoch exceeds this
    /// (official: none).
    pub target_kl: Option<f64>,
    /// Shards of each minibatch whose forward and backward run on parallel threads
    /// ([`super::parallel`]; 1 = one thread). Results depend on it only through float rounding;
    /// a fixed number rather than the core count, so a run reproduces on any machine.
    pub grad_shards: usize,
    /// Bootstrap each agent's return at the horizon with the critic's value of the episode's
    /// last state (time-limit truncation) instead of 0 (termination). Off, as in the official
    /// code (`use_proper_time_limits` false): the critic sees the episode's progress, so the
    /// horizon is a true end of this finite-horizon task, and the paired ablation recorded in
    /// `models/README.md` found no gain from bootstrapping.
    pub bootstrap_at_horizon: bool,
    /// What a minibatch is made of ([`MinibatchBy`]; official: samples, here: decisions).
    pub minibatch_by: MinibatchBy,
}

/// The unit an update shuffles and deals into minibatches. The official code deals single
/// samples; we deal whole decisions by default, which is clearly better here: the same
/// estimator in expectation, 2.2–2.6× less work per update, and the same learning (paired
/// comparison in `models/README.md`, "Decision minibatches").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MinibatchBy {
    /// Single agent decisions, as the official code flattens its buffer. The HTP scores every
    /// agent of an observation in one pass, so a minibatch of samples forwards each of its
    /// observations for a share of its rows: with 3 agents and 5 minibatches about half the
    /// observations, so each epoch runs about 2.4 passes per observation.
    Sample,
    /// Whole decisions: every sample of an observation in one minibatch, so each epoch runs one
    /// pass per observation (minibatches whose samples come in teams).
    #[default]
    Decision,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            actor_lr: 5e-4,
            critic_lr: 2.5e-5,
            adam_eps: 1e-5,
            epochs: 4,
            minibatches: 5,
            clip: 0.2,
            entropy_coef: 1e-4,
            value_coef: 3.0,
            huber_delta: 10.0,
            max_grad_norm: 10.0,
            gamma: 0.99,
            gae_lambda: 0.95,
            value_norm_beta: 0.99999,
            critic_warmup_updates: 0,
            target_kl: None,
            grad_shards: 2,
            bootstrap_at_horizon: false,
            minibatch_by: MinibatchBy::Decision,
        }
    }
}

/// Everything a training run is configured by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Network sizes.
    pub network: HtpConfig,
    /// MAPPO settings.
    pub ppo: PpoConfig,
    /// Reward weights.
    pub rewards: RewardConfig,
    /// When the agents of every training, teacher, DAgger and evaluation episode replan
    /// between global steps (default `spent`, the default of `mantm eval`). Every shipped file
    /// predates that rule and was trained under `reached`.
    pub replan: Replan,
    /// How training episodes draw the agents' ghosts (default `independent`, the paper's
    /// MAPPO; `joint` samples the team's choice in distinct regions, whose mode evaluation decodes).
    pub sampling: Sampling,
    /// Under `sampling: joint`, the smallest team that draws jointly; smaller teams draw
    /// independently (default 0: every team).
    pub joint_from_agents: usize,
    /// What the critic's last global holds (default `candidates`, the ghost count the shipped
    /// baselines were trained with; `unseen_area` in the HTP recipe's MAPPO stage).
    pub critic_global: CriticGlobal,
}

impl TrainConfig {
    /// Reads a YAML or JSON config file; `None` gives the defaults.
    pub fn load(path: Option<&std::path::Path>) -> anyhow::Result<Self> {
        use anyhow::Context;
        let Some(path) = path else { return Ok(Self::default()) };
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let config: Self = serde_yaml_ng::from_str(&text).with_context(|| format!("{}: not a training config", path.display()))?;
        config.network.validate().with_context(|| path.display().to_string())?;
        if config.joint_from_agents > 0 && config.sampling != Sampling::Joint {
            anyhow::bail!("{}: `joint_from_agents` needs `sampling: joint`", path.display());
        }
        Ok(config)
    }

    /// [`Self::load`], with the replan rule of `--replan` when one was given.
    pub fn load_with(path: Option<&std::path::Path>, replan: Option<Replan>) -> anyhow::Result<Self> {
        let config = Self::load(path)?;
        Ok(Self { replan: replan.unwrap_or(config.replan), ..config })
    }

    /// How the run's episodes are run and scored.
    pub fn episode_rules(&self) -> EpisodeRules {
        EpisodeRules {
            rewards: self.rewards.clone(),
            replan: self.replan,
            sampling: self.sampling,
            joint_from_agents: self.joint_from_agents,
            critic_global: self.critic_global,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A config file names its replan and sampling rules as the command line does, `--replan`
    /// wins over it, and the rules reach the episode rules and the JSON a run folder keeps.
    #[test]
    fn the_replan_rule_comes_from_the_file_or_the_flag() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("c.yaml");
        std::fs::write(&path, "replan: reached\nsampling: joint\nppo:\n  epochs: 2\n").expect("write");
        let file = TrainConfig::load(Some(&path)).expect("config");
        assert_eq!((file.replan, file.ppo.epochs), (Replan::Reached, 2));
        assert_eq!(TrainConfig::load_with(Some(&path), None).expect("config"), file);
        let flagged = TrainConfig::load_with(Some(&path), Some(Replan::Spent)).expect("config");
        assert_eq!((flagged.replan, flagged.ppo.epochs), (Replan::Spent, 2));
        assert_eq!(TrainConfig::load(None).expect("defaults").episode_rules().replan, Replan::Spent);
        let rules = EpisodeRules { rewards: file.rewards.clone(), replan: Replan::Reached, sampling: Sampling::Joint, joint_from_agents: 0, critic_global: CriticGlobal::Candidates };
        assert_eq!(file.episode_rules(), rules);
        assert_eq!(TrainConfig::load(None).expect("defaults").sampling, Sampling::Independent);
        let json = serde_json::to_value(&file).expect("json");
        assert_eq!((&json["replan"], &json["sampling"]), (&serde_json::json!("reached"), &serde_json::json!("joint")));
        assert_eq!(serde_json::from_value::<TrainConfig>(json).expect("back"), file);
    }

    /// `joint_from_agents` reaches the episode rules under `sampling: joint` and is refused,
    /// naming the file, without it (it would silently do nothing).
    #[test]
    fn joint_draws_from_a_team_size_need_joint_sampling() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("c.yaml");
        std::fs::write(&path, "sampling: joint\njoint_from_agents: 4\n").expect("write");
        let rules = TrainConfig::load(Some(&path)).expect("config").episode_rules();
        assert_eq!((rules.sampling_for(3), rules.sampling_for(4)), (Sampling::Independent, Sampling::Joint));
        std::fs::write(&path, "joint_from_agents: 4\n").expect("write");
        let err = format!("{:#}", TrainConfig::load(Some(&path)).expect_err("independent sampling"));
        assert!(err.contains("c.yaml") && err.contains("joint_from_agents"), "{err}");
    }

    /// The critic's last global is the candidate count unless a file says `unseen_area`, which
    /// reaches the episode rules; the HTP recipe's MAPPO config says it, and a misspelt value
    /// is refused naming the field.
    #[test]
    fn the_critic_global_comes_from_the_file() {
        assert_eq!(TrainConfig::load(None).expect("defaults").episode_rules().critic_global, CriticGlobal::Candidates);
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("c.yaml");
        std::fs::write(&path, "critic_global: unseen_area
").expect("write");
        assert_eq!(TrainConfig::load(Some(&path)).expect("config").episode_rules().critic_global, CriticGlobal::UnseenArea);
        let recipe = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/htp-finetune.yaml");
        assert_eq!(TrainConfig::load(Some(&recipe)).expect("recipe").critic_global, CriticGlobal::UnseenArea);
        std::fs::write(&path, "critic_global: unseen
").expect("write");
        let err = format!("{:#}", TrainConfig::load(Some(&path)).expect_err("unknown value"));
        assert!(err.contains("c.yaml") && err.contains("critic_global"), "{err}");
    }
}
