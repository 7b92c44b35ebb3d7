//! What the learner's services share: the published weights, the ingest queue, the actor
//! registry and the counters. The training thread is the only writer of weights.

use mantm_common::rl::rollout::Rollout;
use std::collections::{HashMap, HashSet};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};

/// One published policy version: a safetensors file with the network config in its header.
#[derive(Debug, Clone)]
pub struct Weights {
    /// Policy version (the learner's update count).
    pub version: u64,
    /// The weight file's bytes (pieces sent to watchers are slices of it).
    pub bytes: mantm_proto::Bytes,
    /// The learner is stopping: this is its last version.
    pub stopping: bool,
    /// Publication time, microseconds since the Unix epoch.
    pub published_unix_micros: u64,
}

/// Now, microseconds since the Unix epoch.
pub fn unix_micros() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64)
}

/// A chunk that passed every check, waiting for the trainer.
#[derive(Debug)]
pub struct Accepted {
    /// The episode.
    pub rollout: Rollout,
    /// The plan it ran on.
    pub map: String,
    /// Policy version that acted.
    pub version: u64,
}

/// What flows through the ingest queue.
#[derive(Debug)]
pub enum Work {
    /// An episode to train on.
    Chunk(Box<Accepted>),
    /// Finish the current update, checkpoint and stop.
    Stop,
}

/// Limits of ingest, from the command line.
#[derive(Debug, Clone)]
pub struct IngestSettings {
    /// Chunks whose policy is more versions behind than this are refused.
    pub max_policy_lag: u64,
    /// How long a push waits for room in a full queue before `RESOURCE_EXHAUSTED`.
    pub push_timeout: Duration,
    /// Queue capacity, chunks.
    pub queue_capacity: usize,
    /// Largest accepted message, bytes.
    pub max_message_bytes: usize,
}

/// Monotonic counters, also exported as Prometheus metrics.
#[derive(Debug, Default)]
pub struct Counters {
    /// Chunks taken into the queue.
    pub accepted_chunks: AtomicU64,
    /// Samples (agent decisions) in them.
    pub accepted_transitions: AtomicU64,
    /// Env steps in them.
    pub env_steps: AtomicU64,
    /// Chunks refused.
    pub rejected_chunks: AtomicU64,
    /// Chunks received again (acknowledged, not re-added).
    pub duplicate_chunks: AtomicU64,
}

/// One registered actor.
#[derive(Debug)]
struct ActorEntry {
    session: u64,
    next_sequence: u64,
    in_flight: HashSet<u64>,
    last_seen: Instant,
}

/// How a chunk's sequence number stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claim {
    /// New: it is reserved until [`Shared::finish`].
    New,
    /// Already received (or being received right now).
    Duplicate,
    /// The actor or its session is not registered.
    UnknownSession,
}

/// An actor counts as connected this long after its last call.
const CONNECTED_WINDOW: Duration = Duration::from_secs(30);

/// State shared by the gRPC services and the training thread.
pub struct Shared {
    /// Ingest limits.
    pub ingest: IngestSettings,
    /// Where trainer checkpoints are kept (`htp@<version>` reads them).
    pub checkpoint_dir: PathBuf,
    /// JSON of the reward settings every actor must use.
    pub reward_json: String,
    weights: watch::Receiver<Weights>,
    queue: mpsc::Sender<Work>,
    stopping: AtomicBool,
    actors: Mutex<HashMap<String, ActorEntry>>,
    incarnation: u64,
    next_session: AtomicU64,
    /// Counters.
    pub counters: Counters,
    /// Updates done.
    pub updates: AtomicU64,
}

impl Shared {
    /// State around the weights channel and the ingest queue.
    pub fn new(ingest: IngestSettings, checkpoint_dir: PathBuf, reward_json: String, weights: watch::Receiver<Weights>, queue: mpsc::Sender<Work>) -> Self {
        // Sessions and versions from an earlier run of the learner must not match: this run is
        // named by its start time.
        let incarnation = unix_micros().max(1);
        Self {
            ingest,
            checkpoint_dir,
            reward_json,
            weights,
            queue,
            stopping: AtomicBool::new(false),
            actors: Mutex::new(HashMap::new()),
            incarnation,
            next_session: AtomicU64::new(1),
            counters: Counters::default(),
            updates: AtomicU64::new(0),
        }
    }

    /// This run of the learner (its start time, µs since the Unix epoch): version numbers are
    /// unique only within one incarnation, since a resumed learner reuses numbers past its checkpoint.
    pub fn incarnation(&self) -> u64 {
        self.incarnation
    }

    /// The current weights.
    pub fn weights(&self) -> Weights {
        self.weights.borrow().clone()
    }

    /// A receiver that sees every new version.
    pub fn subscribe(&self) -> watch::Receiver<Weights> {
        self.weights.clone()
    }

    /// The ingest queue.
    pub fn queue(&self) -> &mpsc::Sender<Work> {
        &self.queue
    }

    /// Chunks waiting in the queue.
    pub fn queue_depth(&self) -> usize {
        self.ingest.queue_capacity.saturating_sub(self.queue.capacity())
    }

    /// Marks the learner as stopping: pushes are refused from now on.
    pub fn begin_stop(&self) {
        self.stopping.store(true, Ordering::SeqCst);
    }

    /// Whether the learner is stopping.
    pub fn is_stopping(&self) -> bool {
        self.stopping.load(Ordering::SeqCst)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, ActorEntry>> {
        self.actors.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Registers (or re-registers) an actor: a new session, and the next sequence it owes.
    pub fn register(&self, actor_id: &str) -> (u64, u64) {
        let session = (self.incarnation << 8) + self.next_session.fetch_add(1, Ordering::Relaxed);
        let mut actors = self.lock();
        let entry = actors.entry(actor_id.to_string()).or_insert_with(|| ActorEntry {
            session,
            next_sequence: 0,
            in_flight: HashSet::new(),
            last_seen: Instant::now(),
        });
        entry.session = session;
        entry.last_seen = Instant::now();
        (session, entry.next_sequence)
    }

    /// Reserves a chunk's sequence number, or says why not.
    pub fn claim(&self, actor_id: &str, session: u64, sequence: u64) -> Claim {
        let mut actors = self.lock();
        let Some(entry) = actors.get_mut(actor_id).filter(|e| e.session == session) else { return Claim::UnknownSession };
        entry.last_seen = Instant::now();
        if sequence < entry.next_sequence || !entry.in_flight.insert(sequence) {
            return Claim::Duplicate;
        }
        Claim::New
    }

    /// Ends a claim: `taken` when the chunk entered the queue (its sequence is then done).
    pub fn finish(&self, actor_id: &str, sequence: u64, taken: bool) {
        let mut actors = self.lock();
        if let Some(entry) = actors.get_mut(actor_id) {
            entry.in_flight.remove(&sequence);
            if taken {
                entry.next_sequence = entry.next_sequence.max(sequence + 1);
            }
        }
    }

    /// Actors heard from within the last 30 s.
    pub fn connected_actors(&self) -> usize {
        self.lock().values().filter(|e| e.last_seen.elapsed() < CONNECTED_WINDOW).count()
    }
}
