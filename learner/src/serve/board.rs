//! What the dashboard shows that no counter holds: the training rows, the service's sampled
//! rates, the versions published, the latest greedy evaluation with its episode picture, and
//! the Evaluation service's latest result per planner. Every series is bounded: when full it
//! keeps every other point and samples half as often, so a run of any length fits.

use crate::greedy::Evaluation;
use crate::runlog::Row;
use mantm_common::episodes::Summary;
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Instant;

/// Charted ingest rates are averaged over this window, seconds (a chunk is a whole episode, so
/// a 2 s rate jumps between 0 and hundreds).
pub const RATE_WINDOW_S: f64 = 30.0;

/// `(t_s, per second)` of the counts `total` over [`RATE_WINDOW_S`] windows ending at each sample.
pub fn windowed_rates(samples: &[Sample], total: fn(&Sample) -> u64) -> Vec<(f64, f64)> {
    let mut start = 0;
    let mut out = Vec::with_capacity(samples.len());
    for (i, s) in samples.iter().enumerate().skip(1) {
        while start + 1 < i && samples[start + 1].t_s <= s.t_s - RATE_WINDOW_S {
            start += 1;
        }
        let (a, dt) = (&samples[start], s.t_s - samples[start].t_s);
        if dt > 0.0 {
            out.push((s.t_s, total(s).saturating_sub(total(a)) as f64 / dt));
        }
    }
    out
}

/// Points a series keeps before it thins itself.
pub const SERIES_POINTS: usize = 2048;
/// Published versions listed.
const VERSIONS_KEPT: usize = 12;
/// Evaluation-service results kept (planner × team size); the oldest goes first.
const SERVICE_RESULTS_KEPT: usize = 32;

/// A bounded series that thins itself: at [`SERIES_POINTS`] it drops every other point and
/// takes every second offered point from then on.
#[derive(Debug, Clone)]
pub struct Thinned<T> {
    points: Vec<T>,
    stride: u64,
    offered: u64,
}

impl<T> Default for Thinned<T> {
    fn default() -> Self {
        Self { points: Vec::new(), stride: 1, offered: 0 }
    }
}

impl<T> Thinned<T> {
    /// Offers a point; it is kept when it falls on the current stride.
    pub fn push(&mut self, point: T) {
        self.offered += 1;
        if (self.offered - 1) % self.stride != 0 {
            return;
        }
        if self.points.len() >= SERIES_POINTS {
            let mut i = 0;
            self.points.retain(|_| {
                i += 1;
                i % 2 == 1
            });
            self.stride *= 2;
        }
        self.points.push(point);
    }

    /// The points kept, oldest first.
    pub fn points(&self) -> &[T] {
        &self.points
    }
}

/// One sample of the service, taken by the telemetry sampler.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Seconds since the learner started.
    pub t_s: f64,
    /// Transitions accepted since the learner started.
    pub transitions_total: u64,
    /// Env steps accepted since the learner started (episodes arrive whole, so rates are
    /// charted over [`RATE_WINDOW_S`]).
    pub env_steps_total: u64,
    /// Chunks waiting in the queue.
    pub queue_depth: f64,
    /// Resident memory, MiB.
    pub rss_mib: f64,
    /// Actors heard from in the last 30 s.
    pub connected_actors: f64,
}

/// A published version.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VersionNote {
    /// The version.
    pub version: u64,
    /// Seconds since the learner started.
    pub t_s: f64,
    /// Wall time of the update that made it, seconds.
    pub update_s: f64,
    /// Samples it trained on.
    pub samples: usize,
}

/// The Evaluation service's latest answer for one planner and team size.
#[derive(Debug, Clone)]
pub struct ServiceResult {
    /// Means and 95 % intervals.
    pub summary: Summary,
    /// Episodes in it.
    pub episodes: usize,
    /// Seconds since the learner started.
    pub t_s: f64,
}

/// The latest greedy evaluation of the training policy.
#[derive(Debug, Clone)]
pub struct GreedyResult {
    /// The update it evaluated.
    pub update: u64,
    /// Its means.
    pub evaluation: Evaluation,
    /// Its first episode drawn as `mantm render` draws it (PNG), when drawing worked.
    pub picture: Option<Arc<Vec<u8>>>,
}

#[derive(Debug, Default)]
struct BoardData {
    rows: Thinned<Row>,
    samples: Thinned<Sample>,
    versions: VecDeque<VersionNote>,
    greedy: Option<GreedyResult>,
    service: BTreeMap<(String, u32), ServiceResult>,
}

/// The dashboard's store, written by the training thread, the sampler and the Evaluation
/// service, read by the dashboard.
#[derive(Debug)]
pub struct Board {
    started: Instant,
    data: Mutex<BoardData>,
}

impl Default for Board {
    fn default() -> Self {
        Self { started: Instant::now(), data: Mutex::default() }
    }
}

/// A consistent copy of what the board holds, for one page.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// Training rows (thinned), oldest first.
    pub rows: Vec<Row>,
    /// Service samples (thinned), oldest first.
    pub samples: Vec<Sample>,
    /// Recent versions, newest first.
    pub versions: Vec<VersionNote>,
    /// The latest greedy evaluation.
    pub greedy: Option<GreedyResult>,
    /// The Evaluation service's latest result per (planner, team size).
    pub service: Vec<((String, u32), ServiceResult)>,
    /// Seconds since the learner started.
    pub uptime_s: f64,
}

impl Board {
    fn lock(&self) -> MutexGuard<'_, BoardData> {
        self.data.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Seconds since the board (the learner) started.
    pub fn uptime_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// A training row was recorded.
    pub fn row(&self, row: &Row) {
        self.lock().rows.push(row.clone());
    }

    /// The sampler took a sample.
    pub fn sample(&self, sample: Sample) {
        self.lock().samples.push(sample);
    }

    /// A version was published after an update of `update_s` seconds on `samples` samples.
    pub fn published(&self, version: u64, update_s: f64, samples: usize) {
        let t_s = self.uptime_s();
        let mut data = self.lock();
        data.versions.push_front(VersionNote { version, t_s, update_s, samples });
        data.versions.truncate(VERSIONS_KEPT);
    }

    /// A greedy evaluation of update `update` ended; a missing picture keeps the last one.
    pub fn greedy(&self, update: u64, evaluation: Evaluation, picture: Option<Vec<u8>>) {
        let mut data = self.lock();
        let picture = picture.map(Arc::new).or_else(|| data.greedy.as_ref().and_then(|g| g.picture.clone()));
        data.greedy = Some(GreedyResult { update, evaluation, picture });
    }

    /// The Evaluation service answered `planner` (a bounded label) for `agents` agents.
    pub fn service_result(&self, planner: String, agents: u32, result: ServiceResult) {
        let mut data = self.lock();
        data.service.insert((planner, agents), result);
        while data.service.len() > SERVICE_RESULTS_KEPT {
            let oldest = data.service.iter().min_by(|a, b| a.1.t_s.total_cmp(&b.1.t_s)).map(|(k, _)| k.clone());
            match oldest {
                Some(k) => data.service.remove(&k),
                None => break,
            };
        }
    }

    /// The latest evaluation picture.
    pub fn picture(&self) -> Option<Arc<Vec<u8>>> {
        self.lock().greedy.as_ref().and_then(|g| g.picture.clone())
    }

    /// A copy of everything, for one page.
    pub fn snapshot(&self) -> Snapshot {
        let data = self.lock();
        Snapshot {
            rows: data.rows.points().to_vec(),
            samples: data.samples.points().to_vec(),
            versions: data.versions.iter().copied().collect(),
            greedy: data.greedy.clone(),
            service: data.service.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
            uptime_s: self.uptime_s(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thinned_series_stays_bounded_and_spans_the_whole_run() {
        let mut s = Thinned::default();
        for i in 0..(SERIES_POINTS as u64 * 10) {
            s.push(i);
        }
        let p = s.points();
        assert!(p.len() <= SERIES_POINTS && p.len() > SERIES_POINTS / 4, "{}", p.len());
        assert_eq!(p[0], 0, "the first point stays");
        assert!(*p.last().expect("points") > SERIES_POINTS as u64 * 9, "the latest points are kept");
        assert!(p.windows(2).all(|w| w[0] < w[1]), "in order");
    }

    #[test]
    fn rates_are_averaged_over_the_window() {
        // 300 env steps arrive every 10 s, sampled every 2 s.
        let samples: Vec<Sample> = (0..60)
            .map(|i| Sample { t_s: f64::from(i) * 2.0, transitions_total: 0, env_steps_total: u64::from(i as u32 / 5) * 300, queue_depth: 0.0, rss_mib: 0.0, connected_actors: 0.0 })
            .collect();
        let rates = windowed_rates(&samples, |s| s.env_steps_total);
        assert_eq!(rates.len(), 59);
        for &(t, r) in rates.iter().filter(|(t, _)| *t >= 40.0) {
            assert!((r - 30.0).abs() <= 10.0, "{r} env steps/s at {t} s, about 30");
        }
    }

    #[test]
    fn service_results_are_capped_oldest_first() {
        let board = Board::default();
        let m = mantm_common::metrics::MeanCi { mean: 1.0, ci95: 0.0 };
        let summary = Summary { steps: m, coverage: m, mutual_overlap: m };
        for i in 0..(SERVICE_RESULTS_KEPT + 5) {
            board.service_result(format!("p{i}"), 3, ServiceResult { summary, episodes: 1, t_s: i as f64 });
        }
        let snap = board.snapshot();
        assert_eq!(snap.service.len(), SERVICE_RESULTS_KEPT);
        assert!(!snap.service.iter().any(|((p, _), _)| p == "p0"), "the oldest went first");
    }
}
