//! Prometheus metrics on their own port: the exporter, metric descriptions, and a sampler of
//! the gauges nothing else updates (queue depth, connected actors, ingest rate, process RSS).

use super::state::Shared;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// How often the sampled gauges refresh.
const SAMPLE_PERIOD: Duration = Duration::from_secs(2);

/// Starts the `/metrics` endpoint on `listen` (inside the current tokio runtime).
pub fn install(listen: SocketAddr) -> anyhow::Result<()> {
    metrics_exporter_prometheus::PrometheusBuilder::new()
        .with_http_listener(listen)
        .install()
        .map_err(|e| anyhow::anyhow!("metrics endpoint on {listen}: {e}"))?;
    metrics::describe_counter!("mantm_transitions_total", "Transitions (agent decisions) accepted from actors.");
    metrics::describe_counter!("mantm_env_steps_total", "Env steps in accepted chunks.");
    metrics::describe_counter!("mantm_chunks_accepted_total", "Trajectory chunks accepted.");
    metrics::describe_counter!("mantm_chunks_rejected_total", "Trajectory chunks refused, by reason.");
    metrics::describe_counter!("mantm_chunks_duplicate_total", "Chunks received again and acknowledged without re-adding.");
    metrics::describe_counter!("mantm_checkpoint_failures_total", "Checkpoint writes that failed.");
    metrics::describe_counter!("mantm_evaluations_total", "Evaluate calls answered, by planner.");
    metrics::describe_gauge!("mantm_queue_depth", "Chunks waiting in the ingest queue.");
    metrics::describe_gauge!("mantm_policy_version", "Current policy version.");
    metrics::describe_gauge!("mantm_connected_actors", "Actors heard from in the last 30 s.");
    metrics::describe_gauge!("mantm_transitions_per_second", "Ingest rate over the last sampling period.");
    metrics::describe_gauge!("mantm_process_rss_bytes", "Resident memory of the learner process.");
    metrics::describe_histogram!("mantm_update_seconds", "Wall time of one MAPPO update.");
    metrics::describe_histogram!("mantm_evaluation_seconds", "Wall time of one Evaluate call.");
    Ok(())
}

/// Resident set size of this process, bytes (Linux; `None` elsewhere).
pub fn rss_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// Refreshes the sampled gauges until the learner stops.
pub async fn sample(shared: Arc<Shared>) {
    let mut last = (Instant::now(), shared.counters.accepted_transitions.load(Ordering::Relaxed));
    let mut tick = tokio::time::interval(SAMPLE_PERIOD);
    while !shared.is_stopping() {
        tick.tick().await;
        let now = (Instant::now(), shared.counters.accepted_transitions.load(Ordering::Relaxed));
        let rate = (now.1 - last.1) as f64 / now.0.duration_since(last.0).as_secs_f64().max(1e-3);
        last = now;
        metrics::gauge!("mantm_transitions_per_second").set(rate);
        metrics::gauge!("mantm_queue_depth").set(shared.queue_depth() as f64);
        metrics::gauge!("mantm_connected_actors").set(shared.connected_actors() as f64);
        if let Some(rss) = rss_bytes() {
            metrics::gauge!("mantm_process_rss_bytes").set(rss as f64);
        }
    }
}
