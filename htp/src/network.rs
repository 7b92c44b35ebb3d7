//! The Hierarchical Topological Planner ([`Htp`], the actor) and its graph [`Critic`], as burn
//! modules over an [`HtpBatch`].
//!
//! Actor data flow (paper, HTP; reference §7.2): one shared [`Mlp`] encodes every node of every
//! set in a single call; Memory Fusion updates each current graph (agents, main nodes, ghosts)
//! with its history graph through an [`IndividualEncoder`] on both and a [`CrossAttention`];
//! the Main Node Selector ([Individual, Relation] × `main_layers`, with FMM distances) gives
//! agent → main-node scores `S_m`; the Ghost Node Selector (× `ghost_layers`) gives agent →
//! ghost scores `S_g`; each ghost's probability is `softmax(S_g) × softmax(S_m)[parent]`,
//! renormalised over the valid ghosts (the paper's Eq. for Ŝ_g), computed in log space. One call
//! scores every agent of a graph: agent k's row is its categorical Action Generator.
//!
//! The official code instead multiplies the main score into every ghost cross layer and runs
//! Sinkhorn (reference §10); we follow the paper.
//!
//! The same struct is the NCM baseline ([`Architecture::Ncm`]): NeuralCoMapping's multiplex
//! graph network over agents and frontier nodes (its observation puts the frontiers where the
//! ghosts are). The shared encoder, then `ghost_layers` × [Individual Encoder within agents and
//! within frontiers (the intra-graph layers), Relation Encoder between them with FMM distances
//! (the inter-graph layer)]; the last relation's agent → frontier scores are the negated neural
//! distances, `softmax` over an agent's row its policy. No memory, no main nodes: NCM has
//! neither. Its code is in none of the repositories we have (reference §9, §12), so it takes
//! the HTP's widths and layer count, which makes the two differ only in what the paper says
//! they differ in.
//!
//! It is also the ANS-Merge baseline's ([`Architecture::AnsMerge`]): a [`MapPolicy`] (a CNN over
//! each agent's map image) scores the regions of a goal grid, which its observation puts where
//! the ghosts are; none of the graph layers exist in it. The MAANS baseline
//! ([`Architecture::Maans`]) scores the same regions with a [`TeamFormer`] over the same images.

use crate::batch::{HtpBatch, MASK_BIAS, NodeSet};
use crate::config::{Architecture, ConfigError, HtpConfig};
use crate::layers::{CrossAttention, IndividualEncoder, Mlp, RelationEncoder};
use crate::map_policy::MapPolicy;
use crate::team_former::TeamFormer;
use crate::observation::{GLOBAL_FEATURES, GOAL_CELLS, MAP_VALUES};
use burn::module::Module;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Tensor};

/// The HTP actor (or the NCM, ANS-Merge or MAANS baseline's, by [`Htp::architecture`]).
#[derive(Module, Debug)]
pub struct Htp {
    #[module(skip)]
    architecture: Architecture,
    encoder: Mlp,
    fusion_self: Vec<IndividualEncoder>,
    fusion_cross: Vec<CrossAttention>,
    main_individual: Vec<IndividualEncoder>,
    main_relation: Vec<RelationEncoder>,
    ghost_individual: Vec<IndividualEncoder>,
    ghost_relation: Vec<RelationEncoder>,
    map_policy: Option<MapPolicy>,
    team_former: Option<TeamFormer>,
}

/// The actor's outputs for a batch.
#[derive(Debug, Clone)]
pub struct PolicyOutput {
    /// Log-probability of each ghost for each agent `[b, a, g]`; padding ghosts are ≈ −10⁹
    /// (probability exactly 0).
    pub log_probs: Tensor<3>,
    /// Log-probability of each main node for each agent `[b, a, m]` (the Main Node Selector;
    /// `None` for NCM, ANS-Merge and MAANS, which have none).
    pub main_log_probs: Option<Tensor<3>>,
}

fn encoder_widths(config: &HtpConfig) -> Vec<usize> {
    let mut w = vec![config.node_features];
    w.extend(&config.encoder_widths);
    w.push(config.hidden);
    w
}

/// Encodes several node sets with one MLP call and splits the result back; the encoder reads
/// the first of each node's features (as many as its config's `node_features`).
fn encode_sets(encoder: &Mlp, sets: &[&NodeSet]) -> Vec<Tensor<3>> {
    let features = Tensor::cat(sets.iter().map(|s| s.features.clone()).collect(), 1);
    let read = encoder.input_width().min(features.dims()[2]);
    let encoded = encoder.forward(features.narrow(2, 0, read));
    let mut start = 0;
    sets.iter()
        .map(|s| {
            let part = encoded.clone().narrow(1, start, s.len());
            start += s.len();
            part
        })
        .collect()
}

impl Htp {
    /// A freshly initialised actor.
    pub fn new(config: &HtpConfig, device: &Device) -> Result<Self, ConfigError> {
        config.validate()?;
        let (d, h, r) = (config.hidden, config.heads, config.relation_hidden);
        // NCM has no memory fusion and no main-node selector; ANS-Merge and MAANS no graph
        // layer at all.
        let (fusion, main, ghost) = match config.architecture {
            Architecture::Htp => (3, config.main_layers, config.ghost_layers),
            Architecture::Ncm => (0, 0, config.ghost_layers),
            Architecture::AnsMerge | Architecture::Maans => (0, 0, 0),
        };
        let map = config.architecture.reads_maps();
        Ok(Self {
            architecture: config.architecture,
            encoder: Mlp::new(&if map { Vec::new() } else { encoder_widths(config) }, device),
            fusion_self: (0..fusion).map(|_| IndividualEncoder::new(d, h, device)).collect(),
            fusion_cross: (0..fusion).map(|_| CrossAttention::new(d, h, device)).collect(),
            main_individual: (0..main).map(|_| IndividualEncoder::new(d, h, device)).collect(),
            main_relation: (0..main).map(|i| RelationEncoder::new(d, r, i + 1 < main, device)).collect(),
            ghost_individual: (0..ghost).map(|_| IndividualEncoder::new(d, h, device)).collect(),
            ghost_relation: (0..ghost).map(|i| RelationEncoder::new(d, r, i + 1 < ghost, device)).collect(),
            map_policy: (config.architecture == Architecture::AnsMerge).then(|| MapPolicy::new(device)),
            team_former: (config.architecture == Architecture::Maans).then(|| TeamFormer::new(d, h, device)),
        })
    }

    /// Which network this is (its observation and decoding follow from it).
    pub fn architecture(&self) -> Architecture {
        self.architecture
    }

    /// Scores every agent's candidate ghosts (NCM: frontiers; ANS-Merge, MAANS: goal regions).
    pub fn forward(&self, batch: &HtpBatch) -> PolicyOutput {
        if let Some(policy) = &self.map_policy {
            return forward_map(batch, |maps| policy.forward(maps));
        }
        if let Some(former) = &self.team_former {
            return forward_map(batch, |maps| former.forward(maps, batch.agents.mask.clone()));
        }
        if self.architecture == Architecture::Ncm {
            return self.forward_ncm(batch);
        }
        let current = [&batch.agents, &batch.main, &batch.ghosts];
        let history = [&batch.agent_history, &batch.main_history, &batch.ghost_history];
        let encoded = encode_sets(&self.encoder, &[current[0], current[1], current[2], history[0], history[1], history[2]]);
        let fused: Vec<Tensor<3>> = (0..3)
            .map(|i| {
                let own = self.fusion_self[i].forward(encoded[i].clone(), current[i].mask.clone());
                let past = self.fusion_self[i].forward(encoded[3 + i].clone(), history[i].mask.clone());
                self.fusion_cross[i].forward(own, past, history[i].mask.clone())
            })
            .collect();
        let main_scores = select(&self.main_individual, &self.main_relation, fused[0].clone(), fused[1].clone(), &batch.agents, &batch.main, batch.agent_main_distance.clone());
        let ghost_scores = select(&self.ghost_individual, &self.ghost_relation, fused[0].clone(), fused[2].clone(), &batch.agents, &batch.ghosts, batch.agent_ghost_distance.clone());
        let main_log_probs = log_softmax(main_scores + batch.main.key_bias(), 2);
        let a = batch.agents.len();
        let parent = batch.ghost_parent.clone().unsqueeze_dim::<3>(1).repeat_dim(1, a);
        let parent_log_probs = main_log_probs.clone().gather(2, parent);
        let log_probs = log_softmax(ghost_scores + parent_log_probs + batch.ghosts.key_bias(), 2);
        PolicyOutput { log_probs, main_log_probs: Some(main_log_probs) }
    }

    /// NCM: the multiplex layers over agents and frontiers; history and main nodes unused.
    fn forward_ncm(&self, batch: &HtpBatch) -> PolicyOutput {
        let encoded = encode_sets(&self.encoder, &[&batch.agents, &batch.ghosts]);
        let [agents, frontiers] = [encoded[0].clone(), encoded[1].clone()];
        let scores = select(&self.ghost_individual, &self.ghost_relation, agents, frontiers, &batch.agents, &batch.ghosts, batch.agent_ghost_distance.clone());
        PolicyOutput { log_probs: log_softmax(scores + batch.ghosts.key_bias(), 2), main_log_probs: None }
    }
}

/// ANS-Merge and MAANS: the region scores `score` gives from the map images, fitted to the
/// batch's ghost list (always [`GOAL_CELLS`] long from our observations; a foreign batch's
/// extra candidates score 0 and missing ones are dropped, so no input makes the shapes
/// disagree), with padding removed. A batch without map images scores blank ones.
fn forward_map(batch: &HtpBatch, score: impl FnOnce(Tensor<3>) -> Tensor<3>) -> PolicyOutput {
    let [b, a] = batch.agents.mask.dims();
    let g = batch.ghosts.len();
    let device = batch.globals.device();
    let maps = batch.maps.clone().unwrap_or_else(|| Tensor::zeros([b, a, MAP_VALUES], &device));
    let scores = score(maps);
    let scores = match g.cmp(&GOAL_CELLS) {
        std::cmp::Ordering::Less => scores.narrow(2, 0, g),
        std::cmp::Ordering::Equal => scores,
        std::cmp::Ordering::Greater => Tensor::cat(vec![scores, Tensor::zeros([b, a, g - GOAL_CELLS], &device)], 2),
    };
    PolicyOutput { log_probs: log_softmax(scores + batch.ghosts.key_bias(), 2), main_log_probs: None }
}

/// One selector: [Individual, Relation] layers over agents and nodes; returns the last scores.
fn select(
    individual: &[IndividualEncoder],
    relation: &[RelationEncoder],
    mut agents: Tensor<3>,
    mut nodes: Tensor<3>,
    agent_set: &NodeSet,
    node_set: &NodeSet,
    distance: Tensor<3>,
) -> Tensor<3> {
    let (agent_bias, node_bias) = (agent_set.key_bias(), node_set.key_bias());
    let (agent_valid, node_valid) = (agent_set.mask.clone(), node_set.mask.clone());
    let mut scores = None;
    for (ind, rel) in individual.iter().zip(relation) {
        agents = ind.forward(agents, agent_valid.clone());
        nodes = ind.forward(nodes, node_valid.clone());
        let out = rel.forward(agents, nodes, distance.clone(), agent_bias.clone(), node_bias.clone());
        (agents, nodes, scores) = (out.agents, out.nodes, Some(out.scores));
    }
    scores.unwrap_or_else(|| unreachable!("configs have at least one layer"))
}

/// The centralised critic: a value per agent from the team graph.
///
/// The official critic is a CNN over 8 × 240 × 240 team maps (reference §7.3). We use a graph
/// critic instead: it reads the same graph as the actor (so it needs no map rendering and no
/// map-size assumption, and generalises to any plan), costs a fraction of a millisecond per
/// graph on a CPU where the CNN would dominate our 2-core budget, and still sees the privileged
/// team state MAPPO's centralised value wants through its global features (merged coverage,
/// episode progress, team size, ghost count). Layers: an encoder, an Individual Encoder over
/// the agents, a Relation Encoder between agents and main nodes (with FMM distances), masked
/// mean/max pooling of the ghosts, and an MLP head per agent.
#[derive(Module, Debug)]
pub struct Critic {
    encoder: Mlp,
    agents: IndividualEncoder,
    relation: RelationEncoder,
    head: Mlp,
}

/// Masked mean over dim 1 of `[b, n, d]` → `[b, d]`.
fn masked_mean(x: Tensor<3>, mask: &Tensor<2>) -> Tensor<2> {
    let m = mask.clone().unsqueeze_dim::<3>(2);
    let total = (x * m.clone()).sum_dim(1).squeeze_dim(1);
    total / m.sum_dim(1).squeeze_dim::<2>(1).clamp_min(1.0)
}

/// Masked max over dim 1 of `[b, n, d]` → `[b, d]`.
fn masked_max(x: Tensor<3>, mask: &Tensor<2>) -> Tensor<2> {
    let bias = (mask.clone() - 1.0).mul_scalar(-MASK_BIAS).unsqueeze_dim::<3>(2);
    (x + bias).max_dim(1).squeeze_dim(1)
}

impl Critic {
    /// A freshly initialised critic.
    pub fn new(config: &HtpConfig, device: &Device) -> Result<Self, ConfigError> {
        config.validate()?;
        let d = config.hidden;
        let c = config.critic_hidden;
        Ok(Self {
            encoder: Mlp::new(&[config.node_features, 2 * d, d], device),
            agents: IndividualEncoder::new(d, config.heads, device),
            relation: RelationEncoder::new(d, config.relation_hidden, true, device),
            head: Mlp::new(&[5 * d + GLOBAL_FEATURES + 1, c, c, 1], device),
        })
    }

    /// Values `[b, a]` (padding agents hold garbage; mask them).
    pub fn forward(&self, batch: &HtpBatch) -> Tensor<2> {
        let encoded = encode_sets(&self.encoder, &[&batch.agents, &batch.main, &batch.ghosts]);
        let agent_bias = batch.agents.key_bias();
        let agents = self.agents.forward(encoded[0].clone(), batch.agents.mask.clone());
        let related = self
            .relation
            .forward(agents, encoded[1].clone(), batch.agent_main_distance.clone(), agent_bias, batch.main.key_bias());
        let [b, a, _] = related.agents.dims();
        let pooled = Tensor::cat(
            vec![
                masked_mean(related.agents.clone(), &batch.agents.mask),
                masked_mean(related.nodes, &batch.main.mask),
                masked_mean(encoded[2].clone(), &batch.ghosts.mask),
                masked_max(encoded[2].clone(), &batch.ghosts.mask),
                batch.globals.clone(),
            ],
            1,
        );
        let pooled = pooled.unsqueeze_dim::<3>(1).repeat_dim(1, a);
        let unreachable_ghosts = (batch.ghosts.mask.clone() - 1.0).mul_scalar(-1.0e3).unsqueeze_dim::<3>(1);
        let nearest_ghost = (batch.agent_ghost_distance.clone() + unreachable_ghosts).min_dim(2);
        let input = Tensor::cat(vec![related.agents, pooled, nearest_ghost], 2);
        self.head.forward(input).reshape([b, a])
    }
}

/// Actor and critic together: the unit that is checkpointed and shipped.
#[derive(Module, Debug)]
pub struct HtpModel {
    /// The policy.
    pub actor: Htp,
    /// The value function.
    pub critic: Critic,
}

/// Touches every parameter, so burn's lazy initialisers run now, in module order, from the
/// RNG state the caller seeded (otherwise they run at first use, in whatever order and thread
/// that happens, and a seed would not fix the weights).
struct Materialise;

impl burn::module::ModuleVisitor for Materialise {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        drop(param.val());
    }
}

impl HtpModel {
    /// Fresh weights for `config` on `device`, drawn now from the device's current seed.
    pub fn new(config: &HtpConfig, device: &Device) -> Result<Self, ConfigError> {
        let model = Self {
            actor: Htp::new(config, device)?,
            critic: Critic::new(config, device)?,
        };
        model.visit(&mut Materialise);
        Ok(model)
    }

    /// Fresh weights drawn from `seed`: seeding and drawing hold one process-wide lock, since
    /// burn's generator is global and two models built at once in different threads (tests,
    /// several trainers) would otherwise interleave their draws and not get their seeds' weights.
    pub fn seeded(config: &HtpConfig, device: &Device, seed: u64) -> Result<Self, ConfigError> {
        static SEEDING: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _guard = SEEDING.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        device.seed(seed);
        Self::new(config, device)
    }
}
