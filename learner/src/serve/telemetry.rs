//! Prometheus metrics: the recorder, metric descriptions, and a sampler of the gauges nothing
//! else updates (queue depth, connected actors, ingest rates, process RSS), which also feeds the
//! dashboard's service charts. `serve::dashboard` serves the text at `/metrics`.

use super::board::Sample;
use super::state::Shared;
use metrics_exporter_prometheus::PrometheusHandle;
use mantm_proto::refusal::Refusal;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// How often the sampled gauges refresh.
const SAMPLE_PERIOD: Duration = Duration::from_secs(2);

/// Installs the process's Prometheus recorder; the handle renders `/metrics`.
pub fn install() -> anyhow::Result<PrometheusHandle> {
    let handle = metrics_exporter_prometheus::PrometheusBuilder::new()
        .install_recorder()
        .map_err(|e| anyhow::anyhow!("the metrics recorder: {e}"))?;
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
    metrics::describe_gauge!("mantm_env_steps_per_second", "Env steps accepted per second over the last sampling period.");
    metrics::describe_gauge!("mantm_reward", "Mean reward per agent-episode of the last update.");
    metrics::describe_gauge!("mantm_train_coverage", "Mean Coverage of the last update's episodes.");
    metrics::describe_gauge!("mantm_eval_steps", "Greedy evaluation Steps (N = 3), last evaluation.");
    metrics::describe_gauge!("mantm_eval_coverage", "Greedy evaluation Coverage (N = 3), last evaluation.");
    metrics::describe_gauge!("mantm_policy_loss", "Clipped surrogate loss of the last update.");
    metrics::describe_gauge!("mantm_value_loss", "Value loss of the last update.");
    metrics::describe_gauge!("mantm_entropy", "Mean policy entropy of the last update.");
    metrics::describe_gauge!("mantm_approx_kl", "KL estimate to the acting policy, last update.");
    metrics::describe_counter!("mantm_dashboard_requests_total", "Dashboard requests answered, by page.");
    // Every refusal reason from the start, so `rate()` over each is defined before the first.
    // (Invalid chunks are counted by field, `invalid_<field>`, as they come.)
    for refusal in Refusal::ALL.into_iter().filter(|r| *r != Refusal::Invalid) {
        metrics::counter!("mantm_chunks_rejected_total", "reason" => refusal.reason().to_ascii_lowercase()).increment(0);
    }
    for counter in ["mantm_chunks_duplicate_total", "mantm_connections_refused_total", "mantm_trained_transitions_total", "mantm_transitions_total", "mantm_env_steps_total", "mantm_chunks_accepted_total"] {
        metrics::counter!(counter).increment(0);
    }
    Ok(handle)
}

/// Resident set size of this process, bytes (Linux; `None` elsewhere).
pub fn rss_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// Refreshes the sampled gauges until the learner stops.
pub async fn sample(shared: Arc<Shared>, handle: PrometheusHandle) {
    let counts = || (Instant::now(), shared.counters.accepted_transitions.load(Ordering::Relaxed), shared.counters.env_steps.load(Ordering::Relaxed));
    let mut last = counts();
    let mut tick = tokio::time::interval(SAMPLE_PERIOD);
    while !shared.is_stopping() {
        tick.tick().await;
        let now = counts();
        let secs = now.0.duration_since(last.0).as_secs_f64().max(1e-3);
        let (rate, env_rate) = ((now.1 - last.1) as f64 / secs, (now.2 - last.2) as f64 / secs);
        last = now;
        let (queue, connected, rss) = (shared.queue_depth() as f64, shared.connected_actors() as f64, rss_bytes());
        metrics::gauge!("mantm_transitions_per_second").set(rate);
        metrics::gauge!("mantm_env_steps_per_second").set(env_rate);
        metrics::gauge!("mantm_queue_depth").set(queue);
        metrics::gauge!("mantm_connected_actors").set(connected);
        if let Some(rss) = rss {
            metrics::gauge!("mantm_process_rss_bytes").set(rss as f64);
        }
        shared.board.sample(Sample {
            t_s: shared.board.uptime_s(),
            transitions_total: now.1,
            env_steps_total: now.2,
            queue_depth: queue,
            rss_mib: rss.map_or(f64::NAN, |b| b as f64 / f64::from(1u32 << 20)),
            connected_actors: connected,
        });
        handle.run_upkeep();
    }
}
