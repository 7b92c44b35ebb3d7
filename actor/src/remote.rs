//! Training mode: batches of K seeded HTP episodes (one per env, in parallel) on the latest
//! weights, their decisions batched into shared forwards, each finished episode sent as one
//! trajectory chunk.
//!
//! The actor never loses its place: episode seeds and chunk sequence numbers only move
//! forward, and chunks stay queued until the learner acknowledges them. When the connection
//! breaks, the unacknowledged chunks are sent again after reconnecting (the learner drops
//! duplicates by sequence number); the one chunk in flight on the dead connection is the only
//! one whose fate is unknown, and the log line says so. Chunks the learner refuses as stale or
//! malformed are dropped with a log line.

use crate::link::{Backoff, Client, LinkError, Target};
use crate::weights::{Policy, WatchEnd, follow};
use crate::args::Args;
use anyhow::Context;
use mantm_common::floorplan::LoadOptions;
use mantm_common::floorplan::catalog::resolve_all;
use mantm_htp::rl::reward::RewardConfig;
use mantm_htp::batcher::Batcher;
use mantm_htp::rl::rollout::{EpisodeRules, Rollout, rollout, rollout_batched};
use mantm_common::sim::{EnvConfig, PlanSpace, default_horizon};
use mantm_proto::trajectory::{ChunkHeader, chunk_from_rollout};
use mantm_proto::stop_signal::stop_signal;
use mantm_proto::v1;
use rayon::prelude::*;
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use mantm_proto::refusal::{Remedy, remedy};

/// How long to wait for the first weights after registering.
const FIRST_WEIGHTS_TIMEOUT: Duration = Duration::from_secs(60);

/// Everything that survives reconnects.
struct Place {
    /// Episodes started so far (episode k has seed `training_episode_seed(seed, k)`).
    episodes: u64,
    /// Next chunk sequence number.
    sequence: u64,
    /// Batches run (the team size cycles per batch).
    batches: u64,
    /// Chunks not yet acknowledged, oldest first.
    unsent: VecDeque<v1::TrajectoryChunk>,
}

/// Runs until SIGTERM / Ctrl-C, or a permanent error.
pub fn run(args: &Args, url: &str) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    runtime.block_on(async {
        tokio::select! {
            r = train(args, url) => r,
            signal = stop_signal() => {
                tracing::info!(%signal, "stopping: the episodes in progress and unacknowledged chunks are dropped");
                Ok(())
            }
        }
    })
}

/// A rule named in the learner's `RegisterResponse`; an empty name comes from a learner older
/// than the field, which ran the default.
fn learner_rule<T: std::str::FromStr<Err = String> + Default>(name: &str) -> anyhow::Result<T> {
    if name.is_empty() { Ok(T::default()) } else { name.parse().map_err(anyhow::Error::msg) }
}

async fn train(args: &Args, url: &str) -> anyhow::Result<()> {
    let pool = Arc::new(rayon::ThreadPoolBuilder::new().num_threads(args.envs).build().context("building the env thread pool")?);
    let plans = resolve_all(&args.maps, &LoadOptions::default())?;
    let spaces: Vec<Arc<PlanSpace>> = plans.into_iter().map(|p| PlanSpace::new(p).map(Arc::new)).collect::<Result<_, _>>()?;
    anyhow::ensure!(!spaces.is_empty(), "no plans");
    let actor_id = args.actor_id.clone().unwrap_or_else(|| {
        let host = std::fs::read_to_string("/etc/hostname").map(|h| h.trim().to_string()).unwrap_or_else(|_| "actor".into());
        format!("{host}-{}", std::process::id())
    });
    let tls_ca = match &args.tls_ca {
        Some(p) => Some(std::fs::read(p).with_context(|| format!("reading {}", p.display()))?),
        None => None,
    };
    let target = Target { url: url.to_string(), token: args.auth_token.clone(), tls_ca };
    let mut register = v1::RegisterRequest { actor_id: actor_id.clone(), envs: args.envs as u32, capabilities: vec!["htp".into(), format!("backend={}", args.device.backend.name())], first_unacknowledged: 0 };
    let mut backoff = Backoff::new(Duration::from_secs_f64(args.max_backoff_s.max(0.2)), args.seed);
    let mut place = Place { episodes: 0, sequence: 0, batches: 0, unsent: VecDeque::new() };
    let (latest_tx, mut latest) = watch::channel::<Option<Arc<Policy>>>(None);
    loop {
        // Every chunk below the first unsent one was acknowledged.
        register.first_unacknowledged = place.unsent.front().map_or(place.sequence, |c| c.sequence);
        let (client, reg) = match target.connect(&register, &mut backoff).await {
            Ok(ok) => ok,
            Err(e @ LinkError::Unauthenticated(_)) | Err(e @ LinkError::Address { .. }) => return Err(e.into()),
        };
        // A restarted actor continues where the learner says it stopped: one episode per
        // sequence number, so its next seeds are new too.
        place.sequence = place.sequence.max(reg.next_sequence);
        place.episodes = place.episodes.max(reg.next_sequence);
        let rewards: RewardConfig = match &reg.reward_config {
            Some(c) => RewardConfig::try_from(c).context("the learner's reward config")?,
            #[allow(deprecated)]
            None => serde_json::from_str(&reg.reward_config_json).context("the learner's reward config (JSON)")?,
        };
        let replan = learner_rule(&reg.replan).context("the learner's replan rule")?;
        let sampling = learner_rule(&reg.sampling).context("the learner's sampling rule")?;
        let critic_global = learner_rule(&reg.critic_global).context("the learner's critic global")?;
        let rules = EpisodeRules { rewards, replan, sampling, joint_from_agents: reg.joint_from_agents as usize, critic_global };
        tracing::info!(actor = actor_id, session = reg.session, version = reg.policy_version, next_sequence = place.sequence, replan = %rules.replan, sampling = %rules.sampling, joint_from_agents = rules.joint_from_agents, critic_global = %rules.critic_global, "registered with the learner");
        let watcher = tokio::spawn(follow(client.clone(), latest_tx.clone(), args.device.device()));
        let got_weights = matches!(
            tokio::time::timeout(FIRST_WEIGHTS_TIMEOUT, latest.wait_for(|p| p.as_ref().is_some_and(|p| p.incarnation == reg.incarnation && p.version >= reg.policy_version))).await,
            Ok(Ok(_))
        );
        if !got_weights {
            tracing::warn!("no weights from the learner in time; reconnecting");
            watcher.abort();
            tokio::time::sleep(backoff.next_delay()).await;
            continue;
        }
        let end = session(args, &actor_id, reg.session, client, &spaces, &pool, &rules, &latest, &mut place, &mut backoff, &watcher).await;
        let end = match end {
            SessionEnd::WatchEnded => match watcher.await {
                Ok(WatchEnd::LearnerStopping) => SessionEnd::LearnerStopping,
                Ok(WatchEnd::Lost(reason)) => SessionEnd::Lost(reason),
                Err(e) => SessionEnd::Lost(e.to_string()),
            },
            other => {
                watcher.abort();
                other
            }
        };
        match end {
            SessionEnd::WatchEnded => {}
            SessionEnd::Lost(reason) => {
                let pending = place.unsent.len();
                tracing::warn!(reason, pending, first_sequence = place.unsent.front().map(|c| c.sequence), "learner connection lost; unacknowledged chunks will be sent again after reconnecting (the one in flight may arrive twice and is then dropped as a duplicate)");
            }
            SessionEnd::LearnerStopping => tracing::info!("the learner is stopping; waiting for it to come back"),
        }
        tokio::time::sleep(backoff.next_delay()).await;
    }
}

/// Why a session ended.
enum SessionEnd {
    /// A push or the weights stream failed.
    Lost(String),
    /// The learner announced its shutdown.
    LearnerStopping,
    /// The weights stream ended (its result tells which of the two).
    WatchEnded,
}

#[allow(clippy::too_many_arguments)]
async fn session(
    args: &Args,
    actor_id: &str,
    session: u64,
    mut client: Client,
    spaces: &[Arc<PlanSpace>],
    pool: &Arc<rayon::ThreadPool>,
    rules: &EpisodeRules,
    latest: &watch::Receiver<Option<Arc<Policy>>>,
    place: &mut Place,
    backoff: &mut Backoff,
    watcher: &tokio::task::JoinHandle<WatchEnd>,
) -> SessionEnd {
    loop {
        while let Some(chunk) = place.unsent.front_mut() {
            chunk.session = session;
            match client.push_chunk(chunk.clone()).await {
                Ok(r) => {
                    let r = r.into_inner();
                    tracing::debug!(sequence = chunk.sequence, transitions = r.accepted_transitions, duplicate = r.duplicate, "chunk acknowledged");
                    place.unsent.pop_front();
                    backoff.reset();
                }
                Err(status) => match remedy(&status) {
                    Remedy::Drop => {
                        tracing::warn!(sequence = chunk.sequence, code = ?status.code(), reason = status.message(), "chunk refused; dropped");
                        place.unsent.pop_front();
                    }
                    Remedy::Retry => {
                        let wait = backoff.next_delay();
                        tracing::debug!(wait_ms = wait.as_millis() as u64, reason = status.message(), "learner busy; retrying");
                        tokio::time::sleep(wait).await;
                    }
                    Remedy::Reconnect => return SessionEnd::Lost(format!("{:?}: {}", status.code(), status.message())),
                },
            }
        }
        if watcher.is_finished() {
            return SessionEnd::WatchEnded;
        }
        let Some(policy) = latest.borrow().clone() else { return SessionEnd::Lost("no weights".into()) };
        let agents = args.agents[(place.batches % args.agents.len() as u64) as usize];
        let first = place.episodes;
        let k = args.envs as u64;
        let started = Instant::now();
        let batch = run_envs(args, spaces, pool, rules, &policy, agents, first, k).await;
        place.episodes += k;
        place.batches += 1;
        match batch {
            Ok(rollouts) => {
                let env_steps: u64 = rollouts.iter().map(|(r, _, _)| r.env_steps()).sum();
                tracing::info!(version = policy.version, agents, episodes = rollouts.len(), env_steps_per_s = env_steps as f64 / started.elapsed().as_secs_f64(), "batch done");
                for (r, map, seed) in rollouts {
                    let header = ChunkHeader {
                        actor_id: actor_id.to_string(),
                        session,
                        sequence: place.sequence,
                        policy_version: policy.version,
                        policy_incarnation: policy.incarnation,
                    };
                    place.sequence += 1;
                    place.unsent.push_back(chunk_from_rollout(&r, &header, &map, seed));
                }
            }
            Err(e) => tracing::error!(error = format!("{e:#}"), "a batch of episodes failed; skipped"),
        }
    }
}

/// Runs `k` episodes from episode number `first` in parallel on the env pool.
#[allow(clippy::too_many_arguments)]
async fn run_envs(
    args: &Args,
    spaces: &[Arc<PlanSpace>],
    pool: &Arc<rayon::ThreadPool>,
    rules: &EpisodeRules,
    policy: &Arc<Policy>,
    agents: usize,
    first: u64,
    k: u64,
) -> anyhow::Result<Vec<(Rollout, String, u64)>> {
    let jobs: Vec<(Arc<PlanSpace>, EnvConfig, u64)> = (first..first + k)
        .map(|e| {
            let space = spaces[(e % spaces.len() as u64) as usize].clone();
            let horizon = args.horizon.unwrap_or_else(|| default_horizon(space.plan()));
            let cfg = EnvConfig { n_agents: agents, horizon, ..EnvConfig::default() };
            (space, cfg, mantm_htp::rl::rollout::training_episode_seed(args.seed, e))
        })
        .collect();
    let (pool, rules, policy) = (pool.clone(), rules.clone(), policy.clone());
    let wait = Duration::from_secs_f64(args.batch_wait_ms.max(0.0) / 1e3);
    let device = args.device.device();
    tokio::task::spawn_blocking(move || {
        // With several envs, their decisions share one forward (the batcher stops with the batch).
        let batcher = (k > 1).then(|| Batcher::spawn(policy.actor.clone(), device.clone(), k as usize, wait).map(Arc::new)).transpose()?;
        pool.install(|| {
            jobs.into_par_iter()
                .map(|(space, cfg, seed)| {
                    let map = space.plan().name().to_string();
                    let r = match &batcher {
                        Some(b) => rollout_batched(space, cfg, seed, b.clone(), &rules)?,
                        None => rollout(space, cfg, seed, policy.actor.clone(), device.clone(), &rules)?,
                    };
                    Ok((r, map, seed))
                })
                .collect::<anyhow::Result<Vec<_>>>()
        })
    })
    .await
    .context("episode task")?
}
