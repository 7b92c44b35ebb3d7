//! [`Trainer`]: MAPPO updates of the HTP from rollouts. Advantages come from GAE on each agent's
//! own sequence of decisions (agents replan at different times when they reach a goal early);
//! the critic learns value-normalised returns; actor and critic have their own Adam.

use super::config::{MinibatchBy, TrainConfig};
use super::loss::{approx_kl, policy_loss, value_loss};
use super::grad_norm::clip_global_norm;
use super::parallel;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, OptimizerRecord};
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use mantm_htp::batch::size_buckets;
use mantm_common::distinct::DistinctRegions;
use mantm_htp::planner::region_masses;
use mantm_htp::{Decision, HtpBatch, HtpModel, HtpObservation};
use mantm_htp::rl::advantage::{ValueNorm, gae};
use mantm_htp::rl::rollout::Rollout;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Observations per critic call when computing old values.
const VALUE_CHUNK: usize = 64;

/// Least region mass whose logarithm a team draw's gradient takes (regions the agent gives
/// no mass, and padding, stay finite).
const MIN_REGION_MASS: f64 = 1.0e-30;

/// Figures of one update.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Samples (agent decisions) used.
    pub samples: usize,
    /// Mean policy loss over minibatches.
    pub policy_loss: f64,
    /// Mean value loss.
    pub value_loss: f64,
    /// Mean policy entropy (nats).
    pub entropy: f64,
    /// Mean approximate KL between old and new policy (the non-negative k3 estimator).
    pub approx_kl: f64,
    /// Fraction of samples whose ratio left the clip range.
    pub clip_fraction: f64,
    /// Mean return (reward units).
    pub mean_return: f64,
    /// Mean global L2 norm of the actor's gradient before clipping (0 while it does not train).
    pub actor_grad_norm: f64,
    /// Mean global L2 norm of the critic's gradient before clipping.
    pub critic_grad_norm: f64,
}

impl UpdateStats {
    /// Adds `other`'s losses, entropy, KL, clip fraction and gradient norms to these (the
    /// parts of a minibatch, or the minibatches of an update, before [`UpdateStats::mean_over`]).
    fn add(&mut self, other: &UpdateStats) {
        self.policy_loss += other.policy_loss;
        self.value_loss += other.value_loss;
        self.entropy += other.entropy;
        self.approx_kl += other.approx_kl;
        self.clip_fraction += other.clip_fraction;
        self.actor_grad_norm += other.actor_grad_norm;
        self.critic_grad_norm += other.critic_grad_norm;
    }

    /// Divides the figures [`UpdateStats::add`] sums by `steps`.
    fn mean_over(&mut self, steps: usize) {
        let k = steps.max(1) as f64;
        self.policy_loss /= k;
        self.value_loss /= k;
        self.entropy /= k;
        self.approx_kl /= k;
        self.clip_fraction /= k;
        self.actor_grad_norm /= k;
        self.critic_grad_norm /= k;
    }
}

/// One sample ready for minibatches.
#[derive(Debug, Clone, Copy)]
struct Prepared<'a> {
    observation: usize,
    agent: usize,
    action: u32,
    old_log_prob: f32,
    /// The decision, when it was a team draw in distinct regions (`Decision::regions`): the
    /// sample is then scored by the joint choice's log-probability.
    team: Option<&'a Decision>,
    old_value: f32,
    advantage: f32,
    target: f32,
}

/// MAPPO state: model, optimisers, value normaliser, counters and the minibatch RNG.
pub struct Trainer {
    /// Actor and critic (on an autodiff device); `None` only while an optimiser step holds them.
    model: Option<HtpModel>,
    actor_optim: ModuleOptimizer,
    critic_optim: ModuleOptimizer,
    /// Return normaliser.
    pub value_norm: ValueNorm,
    /// Settings.
    pub config: TrainConfig,
    /// Updates done.
    pub updates: u64,
    /// The training run: set when a trainer is made from weights, kept across resumes, so a
    /// checkpoint of another run (`--restart`) never passes for one of this run's versions.
    pub run: u64,
    /// The device the model trains on (autodiff over `inference_device`).
    device: Device,
    /// The same backend without autodiff, for value passes that need no gradients.
    inference_device: Device,
    seed: u64,
}

fn adam(config: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(config.ppo.adam_eps).init()
}

/// One optimiser step of `module` at `lr` with its gradients clipped to the global norm
/// `max_norm` ([`clip_global_norm`]); returns the stepped module and the norm before clipping.
fn clipped_step<M: Module>(optim: &mut ModuleOptimizer, lr: f64, module: M, grads: GradientsParams, max_norm: f32) -> (M, f64) {
    let (grads, norm) = clip_global_norm(&module, grads, f64::from(max_norm));
    (optim.step(lr, module, grads), norm)
}

impl Trainer {
    /// A trainer with fresh weights from `seed` on `device` (any backend; the trainer adds
    /// autodiff).
    pub fn new(config: TrainConfig, seed: u64, device: &Device) -> anyhow::Result<Self> {
        let model = HtpModel::seeded(&config.network, &device.clone().autodiff(), seed)?;
        Ok(Self::with_model(model, config, seed, device))
    }

    /// A trainer around existing weights, which must live on `device.autodiff()` (load them
    /// there: checkpoints load on any device).
    pub fn with_model(model: HtpModel, config: TrainConfig, seed: u64, device: &Device) -> Self {
        Self {
            actor_optim: adam(&config),
            critic_optim: adam(&config),
            value_norm: ValueNorm::new(config.ppo.value_norm_beta),
            model: Some(model),
            config,
            updates: 0,
            run: crate::clock::unix_micros().max(1),
            device: device.clone().autodiff(),
            inference_device: device.clone(),
            seed,
        }
    }

    /// The trainer's seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Adam states of the actor and the critic.
    pub fn optimizer_records(&self) -> (OptimizerRecord, OptimizerRecord) {
        (self.actor_optim.to_record(), self.critic_optim.to_record())
    }

    /// Restores Adam states saved by [`Trainer::optimizer_records`].
    pub fn load_optimizer_records(&mut self, actor: OptimizerRecord, critic: OptimizerRecord) {
        self.actor_optim = adam(&self.config).load_record(actor);
        self.critic_optim = adam(&self.config).load_record(critic);
    }

    /// Actor and critic being trained.
    pub fn model(&self) -> &HtpModel {
        self.model.as_ref().unwrap_or_else(|| unreachable!("the model is back after every step"))
    }

    /// The model without autodiff on the CPU (flex), where rollouts, evaluations and weight
    /// files use it, whatever device trains.
    pub fn inference_model(&self) -> HtpModel {
        let cpu = Device::flex();
        let model = self.model().valid();
        if self.inference_device == cpu { model } else { model.to_device(&cpu) }
    }

    /// Raw (normalised-unit) critic values of every agent of every observation.
    fn old_values(&self, observations: &[&HtpObservation]) -> anyhow::Result<Vec<Vec<f32>>> {
        let critic = self.model().critic.valid();
        let device = &self.inference_device;
        let mut out = vec![Vec::new(); observations.len()];
        // Batches of similar sizes ([`size_buckets`]), so small graphs are not padded to large ones.
        for chunk in size_buckets(observations).iter().flat_map(|bucket| bucket.chunks(VALUE_CHUNK)) {
            let obs: Vec<&HtpObservation> = chunk.iter().map(|&i| observations[i]).collect();
            let batch = HtpBatch::new(&obs, device)?;
            let a = batch.agents.len();
            let v = critic.forward(&batch).into_data().try_to_vec::<f32>().map_err(|e| anyhow::anyhow!("{e:?}"))?;
            for (&i, values) in chunk.iter().zip(v.chunks(a)) {
                out[i] = values.to_vec();
            }
        }
        Ok(out)
    }

    /// Turns rollouts into samples with advantages and value targets.
    fn prepare<'a>(&mut self, rollouts: &'a [Rollout]) -> anyhow::Result<(Vec<&'a HtpObservation>, Vec<Prepared<'a>>, f64)> {
        let mut observations = Vec::new();
        let mut offsets = Vec::new();
        for r in rollouts {
            offsets.push(observations.len());
            observations.extend(r.decisions().iter().map(|d| &d.observation));
        }
        // The tails go after every decision, valued in the same pass but never trained on.
        let bootstrap = self.config.ppo.bootstrap_at_horizon;
        let tails: Vec<Option<usize>> = rollouts
            .iter()
            .map(|r| {
                let tail = r.tail().filter(|_| bootstrap)?;
                observations.push(tail);
                Some(observations.len() - 1)
            })
            .collect();
        let values = self.old_values(&observations)?;
        let ppo = &self.config.ppo;
        let mut prepared = Vec::new();
        let mut returns_all = Vec::new();
        for ((r, &offset), &tail) in rollouts.iter().zip(&offsets).zip(&tails) {
            let n = r.agents();
            for agent in 0..n {
                let seq: Vec<_> = r.samples().iter().filter(|s| s.agent == agent).collect();
                let rewards: Vec<f64> = seq.iter().map(|s| s.terms.total()).collect();
                let raw: Vec<f32> = seq.iter().map(|s| values[offset + s.decision][s.agent]).collect();
                let denorm: Vec<f64> = raw.iter().map(|&v| self.value_norm.denormalise(f64::from(v))).collect();
                // An agent's return ends with the episode: at 0 (a termination), or at the
                // critic's value of the last state (a truncation) with `bootstrap_at_horizon`.
                let tail_value = match (tail, seq.last()) {
                    (Some(t), Some(last)) if last.done => self.value_norm.denormalise(f64::from(values[t][agent])),
                    _ => 0.0,
                };
                let (adv, ret) = gae(&rewards, &denorm, tail_value, ppo.gamma, ppo.gae_lambda);
                for (k, s) in seq.iter().enumerate() {
                    let d = &r.decisions()[s.decision];
                    prepared.push(Prepared {
                        observation: offset + s.decision,
                        agent,
                        action: s.action,
                        old_log_prob: s.log_prob,
                        team: (!d.regions.is_empty()).then_some(d),
                        old_value: raw[k],
                        advantage: adv[k] as f32,
                        target: ret[k] as f32,
                    });
                }
                returns_all.extend(ret);
            }
        }
        self.value_norm.update(&returns_all);
        for p in &mut prepared {
            p.target = self.value_norm.normalise(f64::from(p.target)) as f32;
        }
        let n = prepared.len().max(1) as f32;
        let mean = prepared.iter().map(|p| p.advantage).sum::<f32>() / n;
        let std = (prepared.iter().map(|p| (p.advantage - mean).powi(2)).sum::<f32>() / n).sqrt().max(1e-5);
        for p in &mut prepared {
            p.advantage = (p.advantage - mean) / std;
        }
        let mean_return = returns_all.iter().sum::<f64>() / returns_all.len().max(1) as f64;
        Ok((observations, prepared, mean_return))
    }

    /// Behaviour cloning of the actor on labelled decisions (cross-entropy of each acting
    /// agent's label), `epochs` passes of `minibatch`-observation steps with the actor's Adam,
    /// each step's gradient computed in `grad_shards` shards ([`super::parallel`]); returns the
    /// last epoch's mean loss and label accuracy.
    pub fn imitate(&mut self, decisions: &[Decision], epochs: usize, minibatch: usize) -> anyhow::Result<(f64, f64)> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0xBC);
        let mut order: Vec<usize> = (0..decisions.len()).collect();
        let observations: Vec<&HtpObservation> = decisions.iter().map(|d| &d.observation).collect();
        let (lr, shards, max_norm) = (self.config.ppo.actor_lr, self.config.ppo.grad_shards, self.config.ppo.max_grad_norm);
        let mut last = (f64::NAN, f64::NAN);
        for _ in 0..epochs {
            order.shuffle(&mut rng);
            let (mut loss_sum, mut hits, mut count, mut steps) = (0.0, 0usize, 0usize, 0usize);
            for chunk in order.chunks(minibatch.max(1)) {
                let total = chunk.iter().map(|&i| decisions[i].acting.iter().filter(|on| **on).count()).sum();
                let device = self.device.clone();
                let (grads, parts) = parallel::sharded_gradients(self.model(), &device, parallel::deal_by_size(chunk, &observations, shards), parallel::Training { actor: true, critic: false }, |model, part: Vec<usize>| {
                    imitation_loss(model, &device, decisions, &observations, &part, total)
                })?;
                for (loss, h) in parts {
                    loss_sum += loss;
                    hits += h;
                }
                count += total;
                steps += 1;
                let grads = grads.actor.unwrap_or_else(|| unreachable!("actor gradients requested"));
                let HtpModel { actor, critic } = self.model.take().unwrap_or_else(|| unreachable!("model present"));
                self.model = Some(HtpModel { actor: clipped_step(&mut self.actor_optim, lr, actor, grads, max_norm).0, critic });
            }
            last = (loss_sum / steps.max(1) as f64, hits as f64 / count.max(1) as f64);
        }
        Ok(last)
    }

    /// One MAPPO update (several epochs of minibatches) from a batch of rollouts.
    pub fn update(&mut self, rollouts: &[Rollout]) -> anyhow::Result<UpdateStats> {
        let (observations, prepared, mean_return) = self.prepare(rollouts)?;
        anyhow::ensure!(!prepared.is_empty(), "no decisions in this batch of rollouts");
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ self.updates.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let ppo = self.config.ppo.clone();
        // The units shuffled and dealt into minibatches: single samples, or whole decisions
        // (every sample of one observation).
        let mut units: Vec<Vec<usize>> = match ppo.minibatch_by {
            MinibatchBy::Sample => (0..prepared.len()).map(|i| vec![i]).collect(),
            MinibatchBy::Decision => {
                let mut of: std::collections::BTreeMap<usize, Vec<usize>> = std::collections::BTreeMap::new();
                for (i, p) in prepared.iter().enumerate() {
                    of.entry(p.observation).or_default().push(i);
                }
                of.into_values().collect()
            }
        };
        let minibatch = units.len().div_ceil(ppo.minibatches.max(1));
        let mut stats = UpdateStats { samples: prepared.len(), mean_return, ..UpdateStats::default() };
        let mut steps = 0usize;
        let train_actor = self.updates >= ppo.critic_warmup_updates;
        for _ in 0..ppo.epochs {
            units.shuffle(&mut rng);
            let mut epoch_kl = 0.0;
            let mut epoch_steps = 0usize;
            for chunk in units.chunks(minibatch) {
                let s = self.step(&observations, chunk.iter().flatten().map(|&i| prepared[i]).collect(), &ppo, train_actor)?;
                stats.add(&s);
                epoch_kl += s.approx_kl;
                epoch_steps += 1;
                steps += 1;
            }
            if ppo.target_kl.is_some_and(|t| epoch_kl / epoch_steps.max(1) as f64 > t) {
                break;
            }
        }
        stats.mean_over(steps);
        self.updates += 1;
        Ok(stats)
    }

    /// One gradient step on a minibatch: its observations split into `grad_shards` shards whose
    /// losses and gradients are computed in parallel ([`super::parallel`]) and summed.
    fn step(&mut self, observations: &[&HtpObservation], samples: Vec<Prepared>, ppo: &super::config::PpoConfig, train_actor: bool) -> anyhow::Result<UpdateStats> {
        let n = samples.len();
        let mut local: Vec<usize> = samples.iter().map(|s| s.observation).collect();
        local.sort_unstable();
        local.dedup();
        let shards: Vec<(Vec<usize>, Vec<Prepared>)> = parallel::deal_by_size(&local, observations, ppo.grad_shards)
            .into_iter()
            .map(|part| {
                let mine = samples.iter().filter(|s| part.binary_search(&s.observation).is_ok()).copied().collect();
                (part, mine)
            })
            .collect();
        let device = self.device.clone();
        let (grads, parts) = parallel::sharded_gradients(self.model(), &device, shards, parallel::Training { actor: train_actor, critic: true }, |model, shard| {
            shard_loss(model, &device, observations, &shard.0, &shard.1, n, ppo, train_actor)
        })?;
        let mut stats = UpdateStats { samples: n, ..UpdateStats::default() };
        for part in &parts {
            stats.add(part);
        }
        let HtpModel { actor, critic } = self.model.take().unwrap_or_else(|| unreachable!("model present"));
        let actor = match grads.actor {
            Some(g) => {
                let (actor, norm) = clipped_step(&mut self.actor_optim, ppo.actor_lr, actor, g, ppo.max_grad_norm);
                stats.actor_grad_norm = norm;
                actor
            }
            None => actor,
        };
        let critic = match grads.critic {
            Some(g) => {
                let (critic, norm) = clipped_step(&mut self.critic_optim, ppo.critic_lr, critic, g, ppo.max_grad_norm);
                stats.critic_grad_norm = norm;
                critic
            }
            None => critic,
        };
        self.model = Some(HtpModel { actor, critic });
        Ok(stats)
    }
}

/// One shard's share of a minibatch's loss, over its observations `local` (sorted indices
/// into `observations`): its samples' PPO losses weighted by `samples.len() / total`, so the
/// shards' losses (and gradients, and statistics) sum to the minibatch's means. The shard runs
/// as one padded batch per size bucket ([`size_buckets`]), weighted the same way, so padding
/// costs little when graphs of very different sizes share a minibatch.
#[allow(clippy::too_many_arguments)]
fn shard_loss(model: &HtpModel, device: &Device, observations: &[&HtpObservation], local: &[usize], samples: &[Prepared], total: usize, ppo: &super::config::PpoConfig, train_actor: bool) -> parallel::ShardLoss<UpdateStats> {
    let (loss, parts) = per_size_bucket(observations, local, |members| {
        let mine: Vec<Prepared> = samples.iter().filter(|s| members.binary_search(&s.observation).is_ok()).copied().collect();
        if mine.is_empty() {
            return Ok(None);
        }
        bucket_loss(model, device, observations, members, &mine, total, ppo, train_actor).map(Some)
    })?;
    let loss = loss.ok_or_else(|| anyhow::anyhow!("a shard without samples"))?;
    let mut stats = UpdateStats { samples: samples.len(), ..UpdateStats::default() };
    for part in &parts {
        stats.add(part);
    }
    Ok((loss, stats))
}

/// Runs `loss` on each size bucket ([`size_buckets`]) of the observations `local` (sorted
/// indices into `observations`; each bucket's indices passed sorted too) and sums the losses;
/// returns the sum (`None` when no bucket had one) and each bucket's statistics. A bucket whose
/// `loss` is `None` adds nothing.
#[allow(clippy::type_complexity)]
fn per_size_bucket<S>(observations: &[&HtpObservation], local: &[usize], mut loss: impl FnMut(&[usize]) -> anyhow::Result<Option<(Tensor<1>, S)>>) -> anyhow::Result<(Option<Tensor<1>>, Vec<S>)> {
    let obs: Vec<&HtpObservation> = local.iter().map(|&i| observations[i]).collect();
    let mut sum: Option<Tensor<1>> = None;
    let mut stats = Vec::new();
    for bucket in size_buckets(&obs) {
        let members: Vec<usize> = bucket.iter().map(|&j| local[j]).collect();
        let Some((part, s)) = loss(&members)? else { continue };
        stats.push(s);
        sum = Some(match sum {
            Some(l) => l + part,
            None => part,
        });
    }
    Ok((sum, stats))
}

/// The PPO loss of the samples of one padded batch of `local` (sorted observation indices),
/// weighted by `samples.len() / total`.
#[allow(clippy::too_many_arguments)]
fn bucket_loss(model: &HtpModel, device: &Device, observations: &[&HtpObservation], local: &[usize], samples: &[Prepared], total: usize, ppo: &super::config::PpoConfig, train_actor: bool) -> parallel::ShardLoss<UpdateStats> {
    let obs: Vec<&HtpObservation> = local.iter().map(|&i| observations[i]).collect();
    let batch = HtpBatch::new(&obs, device)?;
    let (a, g) = (batch.agents.len(), batch.ghosts.len());
    let position = |s: &Prepared| local.binary_search(&s.observation).unwrap_or_else(|_| unreachable!("observation listed"));
    let row = |s: &Prepared| position(s) * a + s.agent;
    let rows: Vec<i64> = samples.iter().map(|s| row(s) as i64).collect();
    let cells: Vec<i64> = samples.iter().map(|s| (row(s) * g) as i64 + i64::from(s.action)).collect();
    let n = samples.len();
    let weight = n as f64 / total.max(1) as f64;
    let int = |v: Vec<i64>| Tensor::<1, Int>::from_data(TensorData::new(v, [n]), device);
    let float = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [n]), device);
    let values = model.critic.forward(&batch).reshape([obs.len() * a]).select(0, int(rows.clone()));
    let v_loss = value_loss(
        values,
        float(samples.iter().map(|s| s.old_value).collect()),
        float(samples.iter().map(|s| s.target).collect()),
        ppo.clip,
        ppo.huber_delta,
    );
    let scalar = |t: Tensor<1>| -> f64 { weight * t.into_data().try_to_vec::<f32>().map(|v| f64::from(v[0])).unwrap_or(f64::NAN) };
    let mut stats = UpdateStats { samples: n, value_loss: scalar(v_loss.clone().detach()), ..UpdateStats::default() };
    let value_part = v_loss.mul_scalar(ppo.value_coef);
    // The actor runs only when it trains: a forward whose graph never reaches `backward`
    // would stay in burn's autodiff graph (memory grows every step).
    let loss = if train_actor {
        let out = model.actor.forward(&batch);
        let b = obs.len();
        let mut new_lp = out.log_probs.clone().reshape([b * a * g]).select(0, int(cells));
        // Team draws in distinct regions (`Sampling::Joint`) are scored by the joint choice's
        // log-probability, the same for each of the decision's samples.
        if samples.iter().any(|s| s.team.is_some()) {
            let joint = joint_log_probs(&out.log_probs, samples, position, device)?;
            let pick = joint.select(0, int(samples.iter().map(|s| position(s) as i64).collect()));
            let is_team = Tensor::<1, Bool>::from_data(TensorData::new(samples.iter().map(|s| s.team.is_some()).collect::<Vec<bool>>(), [n]), device);
            new_lp = new_lp.mask_where(is_team, pick);
        }
        let entropy_rows = (out.log_probs.clone().exp() * out.log_probs).sum_dim(2).neg().reshape([b * a]);
        let entropy = entropy_rows.select(0, int(rows)).mean();
        let old_lp = float(samples.iter().map(|s| s.old_log_prob).collect());
        let advantages = float(samples.iter().map(|s| s.advantage).collect());
        let p_loss = policy_loss(new_lp.clone(), old_lp.clone(), advantages, ppo.clip);
        let log_ratio = new_lp.detach() - old_lp;
        stats.policy_loss = scalar(p_loss.clone().detach());
        stats.entropy = scalar(entropy.clone().detach());
        stats.approx_kl = scalar(approx_kl(log_ratio.clone()));
        stats.clip_fraction = scalar(log_ratio.exp().sub_scalar(1.0).abs().greater_elem(ppo.clip).float().mean());
        p_loss - entropy.mul_scalar(ppo.entropy_coef) + value_part
    } else {
        value_part
    };
    Ok((loss.mul_scalar(weight), stats))
}

/// Per observation of a padded batch's `log_probs` `[b, a, g]`, the joint log-probability of
/// its team draw, `Σ ln p_i(g_i) − ln Z` over the acting agents (0 for observations without
/// one), where `Z` is the chance that the agents' independent choices land in distinct open
/// regions ([`DistinctRegions`]). `ln Z` enters with its value from `f64` tables and its
/// gradient `Σ m_ir ∂ ln w_ir` from the marginals `m` of the same tables, since the sum over
/// assignments has no tensor form. `position` gives a sample's observation in the batch.
fn joint_log_probs(log_probs: &Tensor<3>, samples: &[Prepared], position: impl Fn(&Prepared) -> usize, device: &Device) -> anyhow::Result<Tensor<1>> {
    let [b, a, g] = log_probs.dims();
    let mut team: Vec<Option<&Decision>> = vec![None; b];
    for s in samples {
        if let Some(d) = s.team {
            team[position(s)] = Some(d);
        }
    }
    let k = team.iter().flatten().map(|d| d.open_regions()).max().unwrap_or(1).max(1);
    let values = log_probs.clone().detach().into_data().try_to_vec::<f32>().map_err(|e| anyhow::anyhow!("log-probabilities: {e:?}"))?;
    let (mut one_hot, mut marginals, mut chosen_index, mut acting) = (vec![0.0f32; b * g * k], vec![0.0f32; b * a * k], vec![0i64; b * a], vec![0.0f32; b * a]);
    let mut ln_z = vec![0.0f32; b];
    for (p, d) in team.iter().enumerate() {
        let Some(d) = d else { continue };
        for (ghost, &label) in d.regions.iter().enumerate().filter(|(_, l)| **l > 0) {
            one_hot[(p * g + ghost) * k + label as usize - 1] = 1.0;
        }
        let agents: Vec<usize> = (0..d.acting.len()).filter(|&i| d.acting[i]).collect();
        let rows: Vec<&[f32]> = agents.iter().map(|&i| &values[(p * a + i) * g..(p * a + i) * g + d.regions.len()]).collect();
        // A checked decision always has mass in its open regions; weights the current policy
        // rounds to nothing leave the draw unnormalised rather than fail the update.
        if let Ok(dist) = DistinctRegions::new(region_masses(&rows, &d.regions, d.open_regions())) {
            ln_z[p] = dist.normaliser().ln() as f32;
            for (&i, row) in agents.iter().zip(dist.marginals()) {
                for (r, m) in row.into_iter().enumerate() {
                    marginals[(p * a + i) * k + r] = m as f32;
                }
            }
        }
        for &i in &agents {
            chosen_index[p * a + i] = i64::from(d.actions[i]);
            acting[p * a + i] = 1.0;
        }
    }
    let tensor3 = |v: Vec<f32>, shape: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, shape), device);
    let mass = log_probs.clone().exp().matmul(tensor3(one_hot, [b, g, k])).clamp_min(MIN_REGION_MASS).log();
    let ln_z = Tensor::<1>::from_data(TensorData::new(ln_z, [b]), device) + (tensor3(marginals, [b, a, k]) * (mass.clone() - mass.detach())).sum_dim(2).sum_dim(1).reshape([b]);
    let index = Tensor::<3, Int>::from_data(TensorData::new(chosen_index, [b, a, 1]), device);
    let chosen = log_probs.clone().gather(2, index).reshape([b, a]) * Tensor::<2>::from_data(TensorData::new(acting, [b, a]), device);
    Ok(chosen.sum_dim(1).reshape([b]) - ln_z)
}

/// One shard's share of a behaviour-cloning minibatch: minus the log-probability of each label
/// of `decisions[part]`, summed and divided by the minibatch's `total` labels (so the shards sum
/// to the minibatch's mean), with the shard's loss value and correctly predicted labels. Like
/// [`shard_loss`], it runs one padded batch per size bucket.
fn imitation_loss(model: &HtpModel, device: &Device, decisions: &[Decision], observations: &[&HtpObservation], part: &[usize], total: usize) -> parallel::ShardLoss<(f64, usize)> {
    let (loss, parts) = per_size_bucket(observations, part, |members| imitation_bucket_loss(model, device, decisions, observations, members, total).map(Some))?;
    let loss = loss.ok_or_else(|| anyhow::anyhow!("a behaviour-cloning shard without decisions"))?;
    let value = parts.iter().map(|(v, _)| v).sum();
    let hits = parts.iter().map(|(_, h)| h).sum();
    Ok((loss, (value, hits)))
}

/// The behaviour-cloning loss of one padded batch of `decisions[part]`, divided by `total`.
fn imitation_bucket_loss(model: &HtpModel, device: &Device, decisions: &[Decision], observations: &[&HtpObservation], part: &[usize], total: usize) -> parallel::ShardLoss<(f64, usize)> {
    let obs: Vec<&HtpObservation> = part.iter().map(|&i| observations[i]).collect();
    let batch = HtpBatch::new(&obs, device)?;
    let (a, g) = (batch.agents.len(), batch.ghosts.len());
    let labels: Vec<(usize, u32)> = part
        .iter()
        .enumerate()
        .flat_map(|(b, &i)| decisions[i].acting.iter().enumerate().filter(|(_, on)| **on).map(move |(agent, _)| (b * a + agent, decisions[i].actions[agent])))
        .collect();
    let log_probs = model.actor.forward(&batch).log_probs;
    let predicted = log_probs.clone().argmax(2).reshape([obs.len() * a]).into_data().convert::<i64>().try_to_vec::<i64>().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let hits = labels.iter().filter(|&&(row, label)| predicted[row] == i64::from(label)).count();
    let cells: Vec<i64> = labels.iter().map(|&(row, label)| (row * g) as i64 + i64::from(label)).collect();
    let n = cells.len();
    let chosen = log_probs.reshape([obs.len() * a * g]).select(0, Tensor::<1, Int>::from_data(TensorData::new(cells, [n]), device));
    let loss = chosen.sum().neg().div_scalar(total.max(1) as f64);
    let value = loss.clone().detach().into_data().try_to_vec::<f32>().map(|v| f64::from(v[0])).unwrap_or(f64::NAN);
    Ok((loss, (value, hits)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::activation::log_softmax;
    use mantm_htp::observation::SyntheticSizes;

    /// The joint log-probability in closed form, in `f64`: `Σ ln p_i(g_i) − ln Z` over rows of
    /// `logits` (agents × ghosts, softmaxed per row).
    fn joint_f64(logits: &[f64], d: &Decision, g: usize) -> f64 {
        let rows: Vec<Vec<f64>> = logits.chunks(g).map(|r| {
            let top = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lse = top + r.iter().map(|x| (x - top).exp()).sum::<f64>().ln();
            r.iter().map(|x| x - lse).collect()
        }).collect();
        let k = d.open_regions();
        let masses: Vec<Vec<f64>> = rows.iter().map(|r| (0..k).map(|j| r.iter().zip(&d.regions).filter(|(_, l)| **l as usize == j + 1).map(|(x, _)| x.exp()).sum()).collect()).collect();
        let z = DistinctRegions::new(masses).expect("distribution").normaliser();
        (0..rows.len()).map(|i| rows[i][d.actions[i] as usize]).sum::<f64>() - z.ln()
    }

    /// A team draw's joint log-probability has the closed form's value and gradient (central
    /// differences on the logits): the normaliser's gradient comes from the marginals.
    #[test]
    fn joint_log_probs_match_the_closed_form_value_and_gradient() {
        let sizes = SyntheticSizes { agents: 2, main: 2, ghosts_per_main: 3, history_steps: 1 };
        let observation = HtpObservation::synthetic(sizes, 4);
        let g = observation.n_ghosts();
        assert_eq!(g, 6);
        let d = Decision { step: 0, observation, acting: vec![true, true], actions: vec![1, 4], log_probs: vec![-1.0, -1.0], regions: vec![1, 1, 2, 2, 3, 0] };
        let logits: Vec<f64> = vec![0.3, 1.2, -0.4, 0.8, 0.1, 2.0, 1.5, -0.2, 0.6, 0.9, 0.0, -1.0];
        let device = Device::flex().autodiff();
        let leaf = Tensor::<3>::from_data(TensorData::new(logits.iter().map(|&x| x as f32).collect::<Vec<f32>>(), [1, 2, g]), &device).require_grad();
        let sample = Prepared { observation: 0, agent: 0, action: 1, old_log_prob: -1.0, team: Some(&d), old_value: 0.0, advantage: 0.0, target: 0.0 };
        let joint = joint_log_probs(&log_softmax(leaf.clone(), 2), &[sample], |s| s.observation, &device).expect("joint");
        let value = f64::from(joint.clone().into_data().try_to_vec::<f32>().expect("f32")[0]);
        assert!((value - joint_f64(&logits, &d, g)).abs() < 1e-5, "{value} against {}", joint_f64(&logits, &d, g));
        let grads = joint.sum().backward();
        let grad = leaf.grad(&grads).expect("a gradient").into_data().try_to_vec::<f32>().expect("f32");
        for i in 0..logits.len() {
            let h = 1e-5;
            let (mut up, mut down) = (logits.clone(), logits.clone());
            up[i] += h;
            down[i] -= h;
            let numeric = (joint_f64(&up, &d, g) - joint_f64(&down, &d, g)) / (2.0 * h);
            assert!((f64::from(grad[i]) - numeric).abs() < 1e-3, "logit {i}: {} against {numeric}", grad[i]);
        }
    }
}
