//! The `mantm.v1.Learner` service: registration, validated trajectory ingest into the bounded
//! queue, and weights as chunked streams.
//!
//! Ingest order of checks: learner stopping (`UNAVAILABLE`), chunk contents (`INVALID_ARGUMENT`,
//! naming the field), the acting policy's learner incarnation (`FAILED_PRECONDITION`: a resumed
//! learner reuses version numbers), session (`FAILED_PRECONDITION`), policy version too old or from the future
//! (`FAILED_PRECONDITION`: stale data is refused, not down-weighted, so every update is at most
//! `max_policy_lag` versions off-policy), duplicate sequence (acknowledged, not re-added), then
//! the queue: a full queue makes the call wait up to `push_timeout`, then `RESOURCE_EXHAUSTED`.
//! Every refusal is counted by reason in `mantm_chunks_rejected_total`.

use super::state::{Accepted, Claim, PushOutcome, SEQUENCE_WINDOW, Shared, Weights, Work};
use mantm_proto::auth::Role;
use mantm_proto::refusal::Refusal;
use mantm_htp::features::fits;
use mantm_proto::trajectory::{MAX_ACTOR_ID_BYTES, rollout_from_chunk};
use mantm_proto::v1;
use mantm_proto::v1::learner_server::Learner;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

/// Refuses a call that does not come with the actor credential: an evaluation client may
/// not register, push, or read weights and status.
fn actor_only<T>(request: &Request<T>) -> Result<(), Status> {
    match Role::of(request) {
        Some(Role::Actor) => Ok(()),
        _ => {
            metrics::counter!("mantm_permission_denied_total").increment(1);
            Err(Status::permission_denied("this credential may use the Evaluation service only; the Learner service needs the actor token"))
        }
    }
}

/// Bytes per weights message.
pub const WEIGHTS_PIECE_BYTES: usize = 1 << 20;

/// The Learner service.
#[derive(Clone)]
pub struct LearnerApi {
    shared: Arc<Shared>,
}

impl LearnerApi {
    /// The service over shared state.
    pub fn new(shared: Arc<Shared>) -> Self {
        Self { shared }
    }

    /// Counts and logs a refusal under its reason in lower case (`stale_version`), with
    /// `message` for people.
    fn reject(&self, refusal: Refusal, message: impl Into<String>) -> Status {
        self.reject_as(refusal.reason().to_ascii_lowercase(), refusal, message)
    }

    /// [`Self::reject`] under metric label `label` (an invalid chunk's `invalid_<field>`).
    fn reject_as(&self, label: String, refusal: Refusal, message: impl Into<String>) -> Status {
        let status = refusal.status(message);
        self.shared.counters.rejected_chunks.fetch_add(1, Ordering::Relaxed);
        metrics::counter!("mantm_chunks_rejected_total", "reason" => label.clone()).increment(1);
        tracing::warn!(reason = label, message = status.message(), "chunk refused");
        status
    }

    /// Checks one chunk and queues it, counting a refusal against its actor when it is known.
    async fn ingest(&self, chunk: v1::TrajectoryChunk) -> Result<v1::PushChunkResponse, Status> {
        // Ids longer than any registered one's are not copied.
        let actor_id = if chunk.actor_id.len() <= MAX_ACTOR_ID_BYTES { chunk.actor_id.clone() } else { String::new() };
        let result = self.ingest_checked(chunk).await;
        if let Err(status) = &result
            && let Some(refusal) = Refusal::of(status)
        {
            self.shared.note_push(&actor_id, PushOutcome::Refused(refusal.reason()));
        }
        result
    }

    /// [`Self::ingest`]'s checks and queueing.
    async fn ingest_checked(&self, chunk: v1::TrajectoryChunk) -> Result<v1::PushChunkResponse, Status> {
        let shared = &self.shared;
        if shared.is_stopping() {
            return Err(self.reject(Refusal::Stopping, "the learner is shutting down"));
        }
        let deadline = tokio::time::Instant::now() + shared.ingest.push_timeout;
        // About what the rollout holds in memory: mostly the same packed floats.
        let bytes = prost::Message::encoded_len(&chunk);
        let (header, record, rollout) = rollout_from_chunk(&chunk).map_err(|e| self.reject_as(format!("invalid_{}", e.field), Refusal::Invalid, e.to_string()))?;
        // Only the rollout is kept while the chunk waits for room.
        drop(chunk);
        if let Some(e) = rollout.decisions().iter().map(|d| &d.observation).chain(rollout.tail()).find_map(|o| fits(shared.network, o).err()) {
            return Err(self.reject_as("invalid_network".into(), Refusal::Invalid, e.to_string()));
        }
        let current = shared.weights().version;
        if header.policy_incarnation != shared.incarnation() {
            return Err(self.reject(
                Refusal::OtherIncarnation,
                format!(
                    "policy version {} of learner incarnation {} is not this learner's (incarnation {}): its number may name other weights here",
                    header.policy_version,
                    header.policy_incarnation,
                    shared.incarnation()
                ),
            ));
        }
        if header.policy_version > current {
            return Err(self.reject(Refusal::FutureVersion, format!("policy version {} is newer than the learner's {current}", header.policy_version)));
        }
        if current - header.policy_version > shared.ingest.max_policy_lag {
            return Err(self.reject(
                Refusal::StaleVersion,
                format!(
                    "policy version {} is {} versions behind {current} (max_policy_lag {})",
                    header.policy_version,
                    current - header.policy_version,
                    shared.ingest.max_policy_lag
                ),
            ));
        }
        let reservation = match shared.claim(&header.actor_id, header.session, header.sequence) {
            Claim::UnknownSession => {
                return Err(self.reject(Refusal::UnknownSession, format!("actor `{}` session {} is not registered: call Register", header.actor_id, header.session)));
            }
            Claim::Duplicate => {
                shared.counters.duplicate_chunks.fetch_add(1, Ordering::Relaxed);
                metrics::counter!("mantm_chunks_duplicate_total").increment(1);
                shared.note_push(&header.actor_id, PushOutcome::Duplicate);
                return Ok(v1::PushChunkResponse { accepted_transitions: 0, duplicate: true, policy_version: current });
            }
            Claim::InFlight => {
                return Err(self.reject(Refusal::InFlight, format!("sequence {} is being received by another push: retry in a moment", header.sequence)));
            }
            Claim::OutOfWindow { next_sequence } => {
                return Err(self.reject(
                    Refusal::SequenceWindow,
                    format!("sequence {} is not within {SEQUENCE_WINDOW} of the next sequence {next_sequence} this actor owes", header.sequence),
                ));
            }
            Claim::New(reservation) => reservation,
        };
        let transitions = rollout.samples().len() as u64;
        let env_steps = rollout.env_steps();
        let Some(memory) = shared.reserve_queue_bytes(bytes, deadline).await else {
            return Err(self.reject(
                Refusal::QueueFull,
                format!("the ingest queue holds its budget of {} MiB: retry in a moment", shared.ingest.queue_kib / 1024),
            ));
        };
        let work = Work::Chunk(Box::new(Accepted { rollout, map: record.map.clone(), version: header.policy_version, memory }));
        let wait = deadline.saturating_duration_since(tokio::time::Instant::now());
        let sent = shared.queue().send_timeout(work, wait).await;
        match sent {
            Ok(()) => {
                reservation.taken();
                shared.note_push(&header.actor_id, PushOutcome::Accepted { lag: current - header.policy_version });
                let c = &shared.counters;
                c.accepted_chunks.fetch_add(1, Ordering::Relaxed);
                c.accepted_transitions.fetch_add(transitions, Ordering::Relaxed);
                c.env_steps.fetch_add(env_steps, Ordering::Relaxed);
                metrics::counter!("mantm_chunks_accepted_total").increment(1);
                metrics::counter!("mantm_transitions_total").increment(transitions);
                metrics::counter!("mantm_env_steps_total").increment(env_steps);
                tracing::debug!(actor = header.actor_id, sequence = header.sequence, map = record.map, transitions, "chunk accepted");
                Ok(v1::PushChunkResponse { accepted_transitions: transitions, duplicate: false, policy_version: current })
            }
            Err(tokio::sync::mpsc::error::SendTimeoutError::Timeout(_)) => {
                Err(self.reject(Refusal::QueueFull, format!("the ingest queue is full ({} chunks): retry in a moment", shared.ingest.queue_capacity)))
            }
            Err(tokio::sync::mpsc::error::SendTimeoutError::Closed(_)) => Err(self.reject(Refusal::Stopping, "the trainer has stopped")),
        }
    }
}

/// The messages of one weights version published by learner `incarnation`.
fn pieces(w: &Weights, incarnation: u64) -> Vec<v1::WeightsChunk> {
    let total = w.bytes.len();
    let mut out: Vec<v1::WeightsChunk> = (0..total.div_ceil(WEIGHTS_PIECE_BYTES).max(1))
        .map(|i| {
            let start = (i * WEIGHTS_PIECE_BYTES).min(total);
            v1::WeightsChunk {
                version: w.version,
                total_bytes: total as u64,
                offset: start as u64,
                data: w.bytes.slice(start..(start + WEIGHTS_PIECE_BYTES).min(total)),
                last: false,
                learner_stopping: w.stopping,
                published_unix_micros: w.published_unix_micros,
                incarnation,
            }
        })
        .collect();
    if let Some(last) = out.last_mut() {
        last.last = true;
    }
    out
}

type WeightsStream = Pin<Box<dyn Stream<Item = Result<v1::WeightsChunk, Status>> + Send>>;

#[tonic::async_trait]
impl Learner for LearnerApi {
    async fn register(&self, request: Request<v1::RegisterRequest>) -> Result<Response<v1::RegisterResponse>, Status> {
        actor_only(&request)?;
        if self.shared.is_stopping() {
            return Err(Status::unavailable("the learner is shutting down"));
        }
        let r = request.into_inner();
        if r.actor_id.is_empty() || r.actor_id.len() > MAX_ACTOR_ID_BYTES {
            return Err(Status::invalid_argument(format!("actor_id must be 1 to {MAX_ACTOR_ID_BYTES} bytes")));
        }
        if r.envs == 0 || r.envs > 1024 {
            return Err(Status::invalid_argument(format!("envs must be 1..=1024, got {}", r.envs)));
        }
        let (session, next_sequence) = self.shared.register(&r.actor_id, r.first_unacknowledged).map_err(|e| Status::resource_exhausted(e.to_string()))?;
        tracing::info!(actor = r.actor_id, envs = r.envs, session, next_sequence, "actor registered");
        Ok(Response::new(v1::RegisterResponse {
            session,
            policy_version: self.shared.weights().version,
            max_policy_lag: self.shared.ingest.max_policy_lag.min(u64::from(u32::MAX)) as u32,
            // For actors that predate the `reward_config` message.
            #[allow(deprecated)]
            reward_config_json: serde_json::to_string(&self.shared.rules.rewards).map_err(|e| Status::internal(e.to_string()))?,
            reward_config: Some((&self.shared.rules.rewards).into()),
            replan: self.shared.rules.replan.to_string(),
            sampling: self.shared.rules.sampling.to_string(),
            joint_from_agents: u32::try_from(self.shared.rules.joint_from_agents).unwrap_or(u32::MAX),
            critic_global: self.shared.rules.critic_global.to_string(),
            max_message_bytes: self.shared.ingest.max_message_bytes as u64,
            next_sequence,
            incarnation: self.shared.incarnation(),
        }))
    }

    async fn push_chunk(&self, request: Request<v1::TrajectoryChunk>) -> Result<Response<v1::PushChunkResponse>, Status> {
        actor_only(&request)?;
        self.ingest(request.into_inner()).await.map(Response::new)
    }

    async fn stream_chunks(&self, request: Request<Streaming<v1::TrajectoryChunk>>) -> Result<Response<v1::StreamChunksResponse>, Status> {
        actor_only(&request)?;
        let mut stream = request.into_inner();
        let mut summary = v1::StreamChunksResponse::default();
        let deadline = self.shared.ingest.message_deadline;
        // A stream that goes quiet gives its permit back.
        while let Some(chunk) = tokio::time::timeout(deadline, stream.message())
            .await
            .map_err(|_| Status::deadline_exceeded(format!("no chunk for {} ms on this stream", deadline.as_millis())))??
        {
            let r = self.ingest(chunk).await?;
            summary.chunks += 1;
            summary.accepted_transitions += r.accepted_transitions;
            summary.duplicates += u32::from(r.duplicate);
        }
        Ok(Response::new(summary))
    }

    type WatchWeightsStream = WeightsStream;

    async fn watch_weights(&self, request: Request<v1::WatchWeightsRequest>) -> Result<Response<Self::WatchWeightsStream>, Status> {
        actor_only(&request)?;
        let permit = self.shared.weight_stream().ok_or_else(too_many_weight_streams)?;
        let request = request.into_inner();
        let incarnation = self.shared.incarnation();
        // A version of another incarnation is no version of ours, whatever its number.
        let mut have = request.have_version.filter(|_| request.have_incarnation == Some(incarnation));
        let mut updates = self.shared.subscribe();
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tokio::spawn(async move {
            // Held until the stream ends.
            let _permit = permit;
            loop {
                let w = updates.borrow_and_update().clone();
                // Any version other than the one the client holds, lower ones too: a learner
                // killed after publishing a version it had not checkpointed yet resumes below
                // it, and an actor kept on that lost version would have every chunk refused as
                // "newer than the learner's" until the learner moved past it, which it cannot
                // without accepted chunks.
                if have.is_none_or(|h| w.version != h) || w.stopping {
                    for piece in pieces(&w, incarnation) {
                        if tx.send(Ok(piece)).await.is_err() {
                            return;
                        }
                    }
                    have = Some(w.version);
                }
                if w.stopping {
                    return;
                }
                // A watcher that went away gives its stream back at once, not at the next version.
                tokio::select! {
                    changed = updates.changed() => if changed.is_err() { return },
                    () = tx.closed() => return,
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    type GetWeightsStream = WeightsStream;

    async fn get_weights(&self, request: Request<v1::GetWeightsRequest>) -> Result<Response<Self::GetWeightsStream>, Status> {
        actor_only(&request)?;
        let permit = self.shared.weight_stream().ok_or_else(too_many_weight_streams)?;
        let current = self.shared.weights();
        let w = match request.into_inner().version {
            None => current,
            Some(v) if v == current.version => current,
            Some(v) => {
                let (dir, run) = (self.shared.checkpoint_dir.clone(), self.shared.run);
                let _reading = self.shared.checkpoint_reads.acquire().await.map_err(|_| Status::unavailable("the learner is shutting down"))?;
                let bytes = tokio::task::spawn_blocking(move || kept_weights(&dir, run, v))
                    .await
                    .map_err(|e| Status::internal(format!("loading checkpoint: {e}")))??;
                Weights { version: v, bytes: bytes.into(), stopping: false, published_unix_micros: crate::clock::unix_micros() }
            }
        };
        // The permit goes with the stream and is given back when the client has it all.
        let stream = tokio_stream::iter(pieces(&w, self.shared.incarnation()).into_iter().map(move |p| {
            let _held = &permit;
            Ok(p)
        }));
        Ok(Response::new(Box::pin(stream)))
    }

    async fn status(&self, request: Request<v1::StatusRequest>) -> Result<Response<v1::StatusResponse>, Status> {
        actor_only(&request)?;
        let s = &self.shared;
        let c = &s.counters;
        Ok(Response::new(v1::StatusResponse {
            policy_version: s.weights().version,
            updates: s.updates.load(Ordering::Relaxed),
            accepted_chunks: c.accepted_chunks.load(Ordering::Relaxed),
            accepted_transitions: c.accepted_transitions.load(Ordering::Relaxed),
            rejected_chunks: c.rejected_chunks.load(Ordering::Relaxed),
            duplicate_chunks: c.duplicate_chunks.load(Ordering::Relaxed),
            queue_depth: s.queue_depth() as u32,
            connected_actors: s.connected_actors() as u32,
            env_steps: c.env_steps.load(Ordering::Relaxed),
            trained_transitions: c.trained_transitions.load(Ordering::Relaxed),
        }))
    }
}

/// The refusal of a weights stream when as many are open as the learner serves.
fn too_many_weight_streams() -> Status {
    metrics::counter!("mantm_weight_streams_refused_total").increment(1);
    Status::resource_exhausted("as many weight streams are open as the learner serves: retry later")
}

/// The safetensors bytes of training run `run`'s kept checkpoint `version`, or `NOT_FOUND`.
pub fn kept_weights(root: &std::path::Path, run: u64, version: u64) -> Result<Vec<u8>, Status> {
    let device = burn::tensor::Device::flex();
    match crate::mappo::checkpoint::load_version(root, run, version, &device) {
        Ok(Some((model, network))) => mantm_htp::checkpoint::to_bytes(&model, &network).map_err(Status::internal),
        Ok(None) => Err(Status::not_found(format!(
            "policy version {version} is not kept; kept: {:?}",
            crate::mappo::checkpoint::kept_versions(root, run)
        ))),
        Err(e) => Err(Status::internal(format!("checkpoint {version}: {e:#}"))),
    }
}
