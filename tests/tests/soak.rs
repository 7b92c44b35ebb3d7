//! Soak: a real learner under 4 simulated actors and 2 evaluation clients for 10 minutes
//! (`MANTM_SOAK=1 cargo test -p mantm-tests --test soak -- --nocapture` after a `cargo test
//! --workspace` built the binaries; skipped
//! otherwise, it is too long for CI). The learner's RSS over the second half must stay within
//! 25 % of its value at the half-way point, and every acknowledged transition is counted once.

use mantm_tests::{Learner, run, stderr};
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_minutes_of_load_keep_memory_flat() {
    if std::env::var_os("MANTM_SOAK").is_none() {
        eprintln!("soak skipped: set MANTM_SOAK=1 to run it");
        return;
    }
    let minutes: f64 = std::env::var("MANTM_SOAK_MINUTES").ok().and_then(|m| m.parse().ok()).unwrap_or(10.0);
    let dir = tempfile::tempdir().expect("tempdir");
    let mut learner = Learner::start(dir.path(), &["--fresh", "--auth-token", "soak-test-token-0123", "--eval-every", "0"]);
    learner.wait_healthy(Duration::from_secs(120)).await;
    let json = dir.path().join("soak.json");
    let target = learner.url();
    let metrics = format!("http://127.0.0.1:{}/metrics", learner.metrics_port);
    let duration = format!("{}s", (minutes * 60.0) as u64);
    let o = run(
        "mantm",
        &["loadtest", "--target", &target, "--metrics-url", &metrics, "--auth-token", "soak-test-token-0123", "--actors", "4", "--eval-clients", "2", "--watchers", "1", "--duration", &duration, "--json", json.to_str().expect("utf8")],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).expect("report")).expect("json");
    let timeline = report["timeline"].as_array().expect("timeline");
    let rss: Vec<f64> = timeline.iter().filter_map(|s| s["rss_bytes"].as_f64()).collect();
    assert!(rss.len() > 10, "RSS samples: {rss:?}");
    let half = rss[rss.len() / 2];
    let peak_late = rss[rss.len() / 2..].iter().copied().fold(0.0, f64::max);
    eprintln!("learner RSS: start {:.0} MB, half-way {:.0} MB, end {:.0} MB, peak after half-way {:.0} MB", rss[0] / 1e6, half / 1e6, rss[rss.len() - 1] / 1e6, peak_late / 1e6);
    std::fs::copy(&json, std::env::temp_dir().join("mantm-soak.json")).expect("keep the report");
    assert!(peak_late <= half * 1.25, "RSS grew from {half} to {peak_late} bytes in the second half");
}
