//! What the learner's services share: the published weights, the ingest queue, the actor
//! registry and the counters. The training thread is the only writer of weights.

use crate::clock::unix_micros;
use mantm_htp::config::Architecture;
use mantm_htp::rl::rollout::{EpisodeRules, Rollout};
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc, watch};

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


/// A chunk that passed every check, waiting for the trainer.
#[derive(Debug)]
pub struct Accepted {
    /// The episode.
    pub rollout: Rollout,
    /// The plan it ran on.
    pub map: String,
    /// Policy version that acted.
    pub version: u64,
    /// Its share of the queue's byte budget, given back when the trainer takes it.
    pub memory: tokio::sync::OwnedSemaphorePermit,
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
    /// Bytes of accepted chunks the queue may hold, KiB.
    pub queue_kib: u32,
    /// How long a `StreamChunks` call may wait for its next chunk.
    pub message_deadline: Duration,
    /// `WatchWeights` and `GetWeights` streams open at once.
    pub max_weight_streams: usize,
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
    /// Samples the trainer has updated on (equal to `accepted_transitions` once stopped).
    pub trained_transitions: AtomicU64,
}

/// One registered actor.
#[derive(Debug)]
struct ActorEntry {
    session: u64,
    /// Every sequence below this one was taken into the queue.
    next_sequence: u64,
    /// Sequences above `next_sequence` already taken (pushes may finish out of order).
    taken_above: BTreeSet<u64>,
    in_flight: HashSet<u64>,
    last_seen: Instant,
    stats: ActorStats,
}

/// Reasons kept per actor in [`ActorStats::refused`]; more are counted under `other`.
const MAX_REASONS_PER_ACTOR: usize = 16;

/// What an actor's pushes came to, for the dashboard's actors table.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ActorStats {
    /// Chunks taken into the queue.
    pub accepted: u64,
    /// Chunks received again and acknowledged.
    pub duplicates: u64,
    /// Chunks refused, by refusal reason (`STALE_VERSION`).
    pub refused: BTreeMap<&'static str, u64>,
    /// Versions between the learner's policy and the one that acted, on the last accepted chunk.
    pub last_lag: Option<u64>,
}

/// One row of the actors table.
#[derive(Debug, Clone)]
pub struct ActorRow {
    /// The actor's id.
    pub id: String,
    /// Since its last call.
    pub last_seen: Duration,
    /// Its pushes.
    pub stats: ActorStats,
}

/// Sequences are accepted only this far above an actor's `next_sequence`: an actor never has
/// more unacknowledged chunks than this, and a far-off sequence (2^63, `u64::MAX`) can neither
/// make later chunks look like duplicates nor grow the table of taken sequences.
pub const SEQUENCE_WINDOW: u64 = 1024;

/// How a chunk's sequence number stands.
#[derive(Debug)]
pub enum Claim<'a> {
    /// New: reserved until the [`Reservation`] is taken or dropped.
    New(Reservation<'a>),
    /// Already taken into the queue: acknowledge it, do not add it again.
    Duplicate,
    /// Another push of the same chunk is under way; the sender should retry later (it may fail).
    InFlight,
    /// Too far above the actor's next sequence (see [`SEQUENCE_WINDOW`]).
    OutOfWindow {
        /// The actor's next sequence.
        next_sequence: u64,
    },
    /// The actor or its session is not registered.
    UnknownSession,
}

/// A claimed sequence number. Dropping it without [`Reservation::taken`] (a failed, timed-out
/// or cancelled push: the client went away while the queue was full) releases the claim, so
/// the actor's resend is received rather than answered as a duplicate.
pub struct Reservation<'a> {
    shared: &'a Shared,
    actor_id: String,
    sequence: u64,
    taken: bool,
}

impl std::fmt::Debug for Reservation<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reservation").field("actor_id", &self.actor_id).field("sequence", &self.sequence).finish()
    }
}

impl Reservation<'_> {
    /// The chunk entered the queue: its sequence is done.
    pub fn taken(mut self) {
        self.taken = true;
    }
}

impl Drop for Reservation<'_> {
    fn drop(&mut self) {
        self.shared.finish(&self.actor_id, self.sequence, self.taken);
    }
}

/// An actor counts as connected this long after its last call; after that its entry may be
/// evicted to make room for another (it registers again, saying where it stands).
const CONNECTED_WINDOW: Duration = Duration::from_secs(30);

/// Most actors the learner keeps an entry for: a `Register` when the table is full and no
/// entry is idle is refused with `RESOURCE_EXHAUSTED`.
pub const MAX_ACTORS: usize = 4096;

/// Highest first sequence a registering actor may name, far below `u64::MAX`, so its window
/// can never overflow.
const MAX_FIRST_SEQUENCE: u64 = 1 << 62;

/// What one push came to, for [`Shared::note_push`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PushOutcome {
    /// Taken into the queue, from a policy this many versions behind.
    Accepted {
        /// Versions behind the learner's current one.
        lag: u64,
    },
    /// Received again and acknowledged.
    Duplicate,
    /// Refused, with the refusal's reason.
    Refused(&'static str),
}

/// A `Register` the actor table has no room for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the learner already serves {MAX_ACTORS} actors, each heard from within the last {} s", CONNECTED_WINDOW.as_secs())]
pub struct ActorTableFull;

/// State shared by the gRPC services and the training thread.
pub struct Shared {
    /// Ingest limits.
    pub ingest: IngestSettings,
    /// Where trainer checkpoints are kept (`htp@<version>` reads them).
    pub checkpoint_dir: PathBuf,
    /// The training run whose checkpoints those are (others' are never served).
    pub run: u64,
    /// The reward settings and replan rule every actor must use.
    pub rules: EpisodeRules,
    /// The network trained, whose observations alone are accepted.
    pub network: Architecture,
    weights: watch::Receiver<Weights>,
    queue: mpsc::Sender<Work>,
    queue_bytes: Arc<Semaphore>,
    weight_streams: Arc<Semaphore>,
    /// Old checkpoints being read for `GetWeights` (one at a time).
    pub checkpoint_reads: Semaphore,
    stopping: AtomicBool,
    actors: Mutex<HashMap<String, ActorEntry>>,
    incarnation: u64,
    next_session: AtomicU64,
    /// Counters.
    pub counters: Counters,
    /// Updates done.
    pub updates: AtomicU64,
    /// What the dashboard shows beyond the counters.
    pub board: super::board::Board,
}

impl Shared {
    /// State around the weights channel and the ingest queue.
    pub fn new(
        ingest: IngestSettings,
        (checkpoint_dir, run): (PathBuf, u64),
        (rules, network): (EpisodeRules, Architecture),
        weights: watch::Receiver<Weights>,
        queue: mpsc::Sender<Work>,
    ) -> Self {
        // Sessions and versions from an earlier run of the learner must not match: this run is
        // named by its start time.
        let incarnation = unix_micros().max(1);
        Self {
            checkpoint_dir,
            run,
            rules,
            network,
            weights,
            queue,
            queue_bytes: Arc::new(Semaphore::new(ingest.queue_kib.max(1) as usize)),
            weight_streams: Arc::new(Semaphore::new(ingest.max_weight_streams.max(1))),
            checkpoint_reads: Semaphore::new(1),
            stopping: AtomicBool::new(false),
            actors: Mutex::new(HashMap::new()),
            incarnation,
            next_session: AtomicU64::new(1),
            counters: Counters::default(),
            updates: AtomicU64::new(0),
            board: super::board::Board::default(),
            ingest,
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

    /// Waits (until `deadline`) for room for a chunk of `bytes` in the queue's byte budget;
    /// `None` when it did not come in time.
    pub async fn reserve_queue_bytes(&self, bytes: usize, deadline: tokio::time::Instant) -> Option<OwnedSemaphorePermit> {
        let kib = u32::try_from(bytes.div_ceil(1024).max(1)).unwrap_or(u32::MAX).min(self.ingest.queue_kib.max(1));
        tokio::time::timeout_at(deadline, self.queue_bytes.clone().acquire_many_owned(kib)).await.ok()?.ok()
    }

    /// One of the weight-stream permits, held while a stream is open (`None`: all taken).
    pub fn weight_stream(&self) -> Option<OwnedSemaphorePermit> {
        self.weight_streams.clone().try_acquire_owned().ok()
    }

    /// Bytes of accepted chunks in the queue.
    pub fn queued_bytes(&self) -> usize {
        (self.ingest.queue_kib as usize).saturating_sub(self.queue_bytes.available_permits()) * 1024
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

    /// Registers (or re-registers) an actor: a new session, and the next sequence it owes. A
    /// new (or evicted) actor starts at `first_unacknowledged`, the lowest sequence it has not
    /// had acknowledged; a known one keeps the learner's record.
    pub fn register(&self, actor_id: &str, first_unacknowledged: u64) -> Result<(u64, u64), ActorTableFull> {
        let session = self.new_session();
        let mut actors = self.lock();
        if !actors.contains_key(actor_id) && actors.len() >= MAX_ACTORS {
            // Make room by forgetting the longest-silent actor with nothing in flight.
            let idle = actors
                .iter()
                .filter(|(_, e)| e.in_flight.is_empty() && e.last_seen.elapsed() >= CONNECTED_WINDOW)
                .min_by_key(|(_, e)| e.last_seen)
                .map(|(id, _)| id.clone())
                .ok_or(ActorTableFull)?;
            actors.remove(&idle);
            metrics::counter!("mantm_actors_evicted_total").increment(1);
        }
        let entry = actors.entry(actor_id.to_string()).or_insert_with(|| ActorEntry {
            session,
            next_sequence: first_unacknowledged.min(MAX_FIRST_SEQUENCE),
            taken_above: BTreeSet::new(),
            in_flight: HashSet::new(),
            last_seen: Instant::now(),
            stats: ActorStats::default(),
        });
        entry.session = session;
        entry.last_seen = Instant::now();
        Ok((session, entry.next_sequence))
    }

    /// A session number no one can guess (a pushed chunk must name its actor's), unique within
    /// this incarnation.
    fn new_session(&self) -> u64 {
        let counter = self.next_session.fetch_add(1, Ordering::Relaxed);
        let random = getrandom::u64().unwrap_or_else(|_| self.incarnation.rotate_left(17));
        // The low 20 bits count, so two sessions never collide; the rest are random.
        (random << 20) | (counter & 0xF_FFFF)
    }

    /// Actors the learner keeps an entry for.
    pub fn actor_entries(&self) -> usize {
        self.lock().len()
    }

    /// Reserves a chunk's sequence number, or says why not.
    pub fn claim(&self, actor_id: &str, session: u64, sequence: u64) -> Claim<'_> {
        let mut actors = self.lock();
        let Some(entry) = actors.get_mut(actor_id).filter(|e| e.session == session) else { return Claim::UnknownSession };
        entry.last_seen = Instant::now();
        if sequence < entry.next_sequence || entry.taken_above.contains(&sequence) {
            return Claim::Duplicate;
        }
        if sequence - entry.next_sequence >= SEQUENCE_WINDOW {
            return Claim::OutOfWindow { next_sequence: entry.next_sequence };
        }
        if !entry.in_flight.insert(sequence) {
            return Claim::InFlight;
        }
        Claim::New(Reservation { shared: self, actor_id: actor_id.to_string(), sequence, taken: false })
    }

    /// Ends a claim: `taken` when the chunk entered the queue (its sequence is then done).
    fn finish(&self, actor_id: &str, sequence: u64, taken: bool) {
        let mut actors = self.lock();
        if let Some(entry) = actors.get_mut(actor_id) {
            entry.in_flight.remove(&sequence);
            if taken && sequence >= entry.next_sequence {
                entry.taken_above.insert(sequence);
                while entry.taken_above.remove(&entry.next_sequence) {
                    entry.next_sequence += 1;
                }
            }
        }
    }

    /// Counts what a push of registered actor `actor_id` came to: accepted at `lag` versions
    /// behind, a duplicate, or refused for `reason`. Unknown ids are ignored, so the table
    /// stays bounded by [`MAX_ACTORS`] whatever clients name.
    pub fn note_push(&self, actor_id: &str, outcome: PushOutcome) {
        let mut actors = self.lock();
        let Some(entry) = actors.get_mut(actor_id) else { return };
        let stats = &mut entry.stats;
        match outcome {
            PushOutcome::Accepted { lag } => {
                stats.accepted += 1;
                stats.last_lag = Some(lag);
            }
            PushOutcome::Duplicate => stats.duplicates += 1,
            PushOutcome::Refused(reason) => {
                let reason = if stats.refused.len() < MAX_REASONS_PER_ACTOR || stats.refused.contains_key(reason) { reason } else { "other" };
                *stats.refused.entry(reason).or_default() += 1;
            }
        }
    }

    /// The actors table: the `limit` most recently heard-from actors (most recent first) and
    /// how many entries there are in all.
    pub fn actor_rows(&self, limit: usize) -> (Vec<ActorRow>, usize) {
        let actors = self.lock();
        let mut rows: Vec<ActorRow> = actors.iter().map(|(id, e)| ActorRow { id: id.clone(), last_seen: e.last_seen.elapsed(), stats: e.stats.clone() }).collect();
        rows.sort_by(|a, b| a.last_seen.cmp(&b.last_seen).then_with(|| a.id.cmp(&b.id)));
        rows.truncate(limit);
        (rows, actors.len())
    }

    /// Actors heard from within the last 30 s.
    pub fn connected_actors(&self) -> usize {
        self.lock().values().filter(|e| e.last_seen.elapsed() < CONNECTED_WINDOW).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared() -> Shared {
        let (_weights_tx, weights_rx) = watch::channel(Weights { version: 0, bytes: Vec::new().into(), stopping: false, published_unix_micros: 0 });
        let (queue_tx, _queue_rx) = mpsc::channel(4);
        let ingest = IngestSettings { max_policy_lag: 4, push_timeout: Duration::from_millis(10), queue_capacity: 4, max_message_bytes: 1 << 20, queue_kib: 1024, message_deadline: Duration::from_secs(1), max_weight_streams: 4 };
        Shared::new(ingest, (PathBuf::from("unused"), 1), (EpisodeRules::default(), Architecture::Htp), weights_rx, queue_tx)
    }

    #[test]
    fn a_taken_sequence_is_a_duplicate_and_a_dropped_claim_is_released() {
        let s = shared();
        let (session, next) = s.register("a", 0).expect("room");
        assert_eq!(next, 0);
        let Claim::New(r) = s.claim("a", session, 0) else { panic!("new") };
        assert!(matches!(s.claim("a", session, 0), Claim::InFlight), "a resend while the first push waits is not acknowledged");
        // The push's future is dropped (client cancelled, deadline fired) before the queue had room.
        drop(r);
        let Claim::New(r) = s.claim("a", session, 0) else { panic!("the resend is received, not called a duplicate") };
        r.taken();
        assert!(matches!(s.claim("a", session, 0), Claim::Duplicate));
        assert_eq!(s.register("a", 0).expect("room").1, 1, "a re-registered actor owes sequence 1");
    }

    #[test]
    fn a_cancelled_push_future_releases_its_claim() {
        let s = Arc::new(shared());
        let (session, _) = s.register("a", 0).expect("room");
        let runtime = tokio::runtime::Builder::new_current_thread().enable_time().build().expect("runtime");
        let state = s.clone();
        // The push holds its reservation across an await that never completes, and is cancelled.
        let push = async move {
            let Claim::New(r) = state.claim("a", session, 0) else { panic!("new") };
            std::future::pending::<()>().await;
            r.taken();
        };
        runtime.block_on(async { tokio::time::timeout(Duration::from_millis(5), push).await.expect_err("cancelled") });
        assert!(matches!(s.claim("a", session, 0), Claim::New(_)), "the episode can be sent again");
    }

    #[test]
    fn out_of_order_pushes_are_each_counted_once() {
        let s = shared();
        let (session, _) = s.register("a", 0).expect("room");
        let Claim::New(r2) = s.claim("a", session, 2) else { panic!("2") };
        r2.taken();
        // 0 and 1 are below the highest taken sequence but were never received: not duplicates.
        let Claim::New(r0) = s.claim("a", session, 0) else { panic!("0 is new") };
        r0.taken();
        assert_eq!(s.register("a", 0).expect("room").1, 1, "1 is still owed");
        let session = s.register("a", 0).expect("room").0;
        assert!(matches!(s.claim("a", session, 2), Claim::Duplicate));
        let Claim::New(r1) = s.claim("a", session, 1) else { panic!("1 is new") };
        r1.taken();
        assert_eq!(s.register("a", 0).expect("room").1, 3, "0, 1 and 2 are done");
    }

    #[test]
    fn pushes_are_counted_per_known_actor_only() {
        let s = shared();
        s.register("a", 0).expect("room");
        s.note_push("a", PushOutcome::Accepted { lag: 1 });
        s.note_push("a", PushOutcome::Duplicate);
        s.note_push("a", PushOutcome::Refused("STALE_VERSION"));
        s.note_push("a", PushOutcome::Refused("STALE_VERSION"));
        s.note_push("nobody", PushOutcome::Accepted { lag: 0 });
        let (rows, total) = s.actor_rows(10);
        assert_eq!(total, 1, "an unregistered id makes no entry");
        let stats = &rows[0].stats;
        assert_eq!((stats.accepted, stats.duplicates, stats.last_lag), (1, 1, Some(1)));
        assert_eq!(stats.refused.get("STALE_VERSION"), Some(&2));
    }

    #[test]
    fn far_sequences_are_refused_and_never_overflow() {
        let s = shared();
        let (session, _) = s.register("a", 0).expect("room");
        for far in [SEQUENCE_WINDOW, 1 << 63, u64::MAX] {
            assert!(matches!(s.claim("a", session, far), Claim::OutOfWindow { next_sequence: 0 }), "{far}");
        }
        let Claim::New(r) = s.claim("a", session, 0) else { panic!("0 is still new") };
        r.taken();
        assert!(matches!(s.claim("a", session, 1), Claim::New(_)));
        assert!(matches!(s.claim("a", session + 1, 1), Claim::UnknownSession), "another session's chunk");
    }

    #[test]
    fn a_full_table_evicts_only_idle_actors_and_an_evicted_actor_resumes_where_it_stood() {
        let s = shared();
        let (session, _) = s.register("kept", 0).expect("room");
        for i in 1..MAX_ACTORS {
            s.register(&format!("a{i}"), 0).expect("room");
        }
        assert_eq!(s.register("one-more", 0), Err(ActorTableFull), "every actor was heard from just now");
        // `a1` falls silent for longer than the connected window.
        let long_ago = Instant::now().checked_sub(CONNECTED_WINDOW + Duration::from_secs(1)).expect("clock");
        s.lock().get_mut("a1").expect("a1").last_seen = long_ago;
        s.register("one-more", 0).expect("a1 makes room");
        assert_eq!(s.actor_entries(), MAX_ACTORS);
        assert!(matches!(s.claim("kept", session, 0), Claim::New(_)), "the others keep their sessions");
        // `a1` comes back having had sequences 0..=40 acknowledged: it goes on at 41, inside its window.
        s.lock().get_mut("a2").expect("a2").last_seen = long_ago;
        let (session, next) = s.register("a1", 41).expect("a2 makes room");
        assert_eq!(next, 41);
        assert!(matches!(s.claim("a1", session, 41), Claim::New(_)));
        assert!(matches!(s.claim("a1", session, 40), Claim::Duplicate), "acknowledged before the eviction");
        // A first sequence near u64::MAX is clamped, so the window never overflows.
        s.lock().get_mut("a3").expect("a3").last_seen = long_ago;
        let (_, next) = s.register("far", u64::MAX).expect("a3 makes room");
        assert_eq!(next, MAX_FIRST_SEQUENCE);
    }
}
