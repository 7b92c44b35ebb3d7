//! `mantm loadtest` against a real learner, and the learner under hostile conditions: a flood
//! of connections, a learner paused with SIGSTOP while actors keep sending, and a checkpoint
//! folder that cannot be written. After each, the learner is healthy and its count of accepted
//! transitions equals what the clients were acknowledged: nothing lost, nothing counted twice.

use mantm_proto::v1;
use mantm_proto::v1::learner_client::LearnerClient;
use mantm_tests::{Learner, bearer, run, stderr};
use nix::sys::signal::Signal;
use std::time::Duration;

const TOKEN: &str = "load-test-token-0123";

/// Small synthetic chunks, so updates are quick in the test profile.
const SMALL: [&str; 6] = ["--decisions", "3", "--main-nodes", "6", "--ghosts-per-main", "2"];

fn loadtest(learner: &Learner, json: &std::path::Path, extra: &[&str]) -> serde_json::Value {
    let target = learner.url();
    let metrics = format!("http://127.0.0.1:{}/metrics", learner.metrics_port);
    let mut args = vec!["loadtest", "--target", &target, "--metrics-url", &metrics, "--auth-token", TOKEN, "--json", json.to_str().expect("utf8")];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(extra);
    let o = run("mantm", &args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_str(&std::fs::read_to_string(json).expect("report")).expect("json")
}

async fn accepted(channel: &tonic::transport::Channel) -> v1::StatusResponse {
    LearnerClient::with_interceptor(channel.clone(), bearer(Some(TOKEN))).status(v1::StatusRequest {}).await.expect("status").into_inner()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn loadtest_reports_and_the_learner_loses_and_duplicates_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut learner = Learner::start(dir.path(), &["--fresh", "--auth-token", TOKEN, "--eval-every", "0", "--episodes-per-update", "2"]);
    let channel = learner.wait_healthy(Duration::from_secs(120)).await;

    let report = loadtest(&learner, &dir.path().join("r.json"), &["--actors", "2", "--eval-clients", "1", "--watchers", "1", "--duration", "5s", "--max-requests", "400"]);
    let push = &report["rpcs"]["PushChunk"];
    assert!(push["count"].as_u64().expect("count") > 0, "{report}");
    let (p50, p90, p99, max) = (push["p50_ms"].as_f64().expect("p50"), push["p90_ms"].as_f64().expect("p90"), push["p99_ms"].as_f64().expect("p99"), push["max_ms"].as_f64().expect("max"));
    assert!(0.0 < p50 && p50 <= p90 && p90 <= p99 && p99 <= max, "{push}");
    assert!(push["errors"].is_object() && report["rpcs"]["Evaluate"]["count"].as_u64().expect("evaluations") > 0, "{report}");
    assert!(report["transitions_per_s"].as_f64().expect("rate") > 0.0 && report["duration_s"].as_f64().expect("duration") < 30.0);
    assert!(report["learner"]["rss_bytes_after"].as_f64().is_some(), "RSS scraped from /metrics: {report}");
    assert!(dir.path().join("r.png").is_file(), "the plot");
    let s = accepted(&channel).await;
    assert_eq!(s.accepted_transitions, report["acknowledged_transitions"].as_u64().expect("acked"), "server count = client acknowledgements");
    assert_eq!(s.duplicate_chunks, 0);

    // A flood of new connections, each asking for health and one unauthenticated call.
    let mut flood = tokio::task::JoinSet::new();
    for _ in 0..200 {
        let url = learner.url();
        flood.spawn(async move {
            let channel = tonic::transport::Endpoint::from_shared(url).expect("url").connect().await.ok()?;
            let e = LearnerClient::new(channel).status(v1::StatusRequest {}).await.expect_err("no token");
            Some(e.code())
        });
    }
    while let Some(r) = flood.join_next().await {
        if let Some(code) = r.expect("task") {
            assert_eq!(code, tonic::Code::Unauthenticated);
        }
    }
    let before_pause = accepted(&channel).await;
    assert_eq!(before_pause.accepted_transitions, s.accepted_transitions, "the flood added nothing");

    // Pause the learner for 3 s while an actor keeps sending.
    let json = dir.path().join("paused.json");
    let target = learner.url();
    let metrics = format!("http://127.0.0.1:{}/metrics", learner.metrics_port);
    let pid = learner.pid();
    let pauser = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(1500));
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), Signal::SIGSTOP).expect("stop");
        std::thread::sleep(Duration::from_secs(3));
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), Signal::SIGCONT).expect("cont");
    });
    let mut args = vec!["loadtest", "--target", &target, "--metrics-url", &metrics, "--auth-token", TOKEN, "--json", json.to_str().expect("utf8"), "--actors", "1", "--eval-clients", "0", "--duration", "8s"];
    args.extend_from_slice(&SMALL);
    let o = run("mantm", &args);
    pauser.join().expect("pauser");
    assert!(o.status.success(), "{}", stderr(&o));
    let paused: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).expect("report")).expect("json");
    let max_ms = paused["rpcs"]["PushChunk"]["max_ms"].as_f64().expect("max");
    assert!(max_ms >= 2000.0, "one push waited through the pause: {max_ms} ms");
    let after = accepted(&channel).await;
    assert_eq!(after.accepted_transitions - before_pause.accepted_transitions, paused["acknowledged_transitions"].as_u64().expect("acked"));
    assert_eq!(after.duplicate_chunks, 0);
    learner.wait_healthy(Duration::from_secs(30)).await;

    // Real episodes instead of synthetic chunks.
    let real = loadtest(&learner, &dir.path().join("real.json"), &["--real-envs", "--horizon", "30", "--agents", "2", "--actors", "1", "--eval-clients", "0", "--duration", "3s"]);
    assert!(real["rpcs"]["PushChunk"]["count"].as_u64().expect("count") > 0, "{real}");
    let end = accepted(&channel).await;
    assert_eq!(end.accepted_transitions - after.accepted_transitions, real["acknowledged_transitions"].as_u64().expect("acked"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unwritable_checkpoint_folder_is_reported_and_training_goes_on() {
    let dir = tempfile::tempdir().expect("tempdir");
    let blocker = dir.path().join("not-a-folder");
    std::fs::write(&blocker, b"a file where the checkpoint folder should be").expect("write");
    let checkpoints = blocker.join("checkpoints");
    let mut learner = Learner::start(
        dir.path(),
        &["--fresh", "--auth-token", TOKEN, "--eval-every", "0", "--episodes-per-update", "1", "--checkpoint-every", "1", "--checkpoint-dir", checkpoints.to_str().expect("utf8")],
    );
    let channel = learner.wait_healthy(Duration::from_secs(120)).await;
    loadtest(&learner, &dir.path().join("r.json"), &["--actors", "1", "--eval-clients", "0", "--duration", "4s"]);
    let start = std::time::Instant::now();
    while accepted(&channel).await.policy_version < 3 {
        assert!(start.elapsed() < Duration::from_secs(120), "training stalled:\n{}", learner.log_text());
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let metrics = learner.metrics();
    assert!(metrics.lines().any(|l| l.starts_with("mantm_checkpoint_failures_total") && !l.ends_with(" 0")), "{metrics}");
    assert!(learner.log_text().contains("checkpoint not written"), "{}", learner.log_text());

    // A chunk acted by version 0 is now more than --max-policy-lag 2 versions old.
    let mut client = LearnerClient::with_interceptor(channel.clone(), bearer(Some(TOKEN)));
    let reg = client.register(v1::RegisterRequest { actor_id: "late".into(), envs: 1, capabilities: vec![], first_unacknowledged: 0 }).await.expect("register").into_inner();
    let sizes = mantm_htp::observation::SyntheticSizes { agents: 2, main: 3, ghosts_per_main: 2, history_steps: 1 };
    let header = mantm_proto::trajectory::ChunkHeader { actor_id: "late".into(), session: reg.session, sequence: 0, policy_version: 0, policy_incarnation: reg.incarnation };
    let stale = mantm_proto::trajectory::chunk_from_rollout(&mantm_htp::rl::rollout::Rollout::synthetic(sizes, 2, 0).expect("synthetic"), &header, "m", 0);
    let before = accepted(&channel).await.accepted_transitions;
    let e = client.push_chunk(stale).await.expect_err("stale");
    assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("behind"), "{}", e.message());
    assert_eq!(accepted(&channel).await.accepted_transitions, before);
    learner.wait_healthy(Duration::from_secs(10)).await;
}
