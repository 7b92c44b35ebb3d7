//! The Evaluation service of a real `mantm serve` over loopback gRPC: auth, health, reflection
//! (v1 and v1alpha), listings, seeded evaluations that repeat exactly, and refused requests.

use mantm_proto::v1;
use mantm_proto::v1::evaluation_client::EvaluationClient;
use mantm_tests::{Learner, bearer};
use std::time::Duration;
use tonic::Code;

const TOKEN: &str = "evaluation-test-token-01";
const MAP: &str = "61b1d6555f6ba6281deed0bd6fc33571";

fn request(planner: &str, maps: &[&str], episodes: u32) -> v1::EvaluateRequest {
    v1::EvaluateRequest { planner: planner.into(), maps: maps.iter().map(|m| m.to_string()).collect(), agents: 2, episodes, seed: 3, horizon: 60, replan: String::new() }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn evaluation_api_answers_checks_and_refuses() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut learner = Learner::start(dir.path(), &["--auth-token", TOKEN, "--eval-every", "0", "--max-eval-episodes", "8"]);
    let channel = learner.wait_healthy(Duration::from_secs(120)).await;

    let mut health = tonic_health::pb::health_client::HealthClient::new(channel.clone());
    for service in ["", "mantm.v1.Evaluation", "mantm.v1.Learner"] {
        let r = health.check(tonic_health::pb::HealthCheckRequest { service: service.into() }).await.expect("health needs no token");
        assert_eq!(r.into_inner().status, tonic_health::pb::health_check_response::ServingStatus::Serving as i32, "{service}");
    }

    let mut anonymous = EvaluationClient::new(channel.clone());
    assert_eq!(anonymous.list_maps(v1::ListMapsRequest {}).await.expect_err("no token").code(), Code::Unauthenticated);
    let mut wrong = EvaluationClient::with_interceptor(channel.clone(), bearer(Some("guess")));
    assert_eq!(wrong.list_maps(v1::ListMapsRequest {}).await.expect_err("wrong token").code(), Code::Unauthenticated);

    let mut client = EvaluationClient::with_interceptor(channel.clone(), bearer(Some(TOKEN)));
    let maps = client.list_maps(v1::ListMapsRequest {}).await.expect("maps").into_inner().maps;
    assert_eq!(maps.len(), 8, "the bundled plans");
    let m = maps.iter().find(|m| m.name == MAP).expect("bundled plan listed");
    assert!(m.free_area_m2 > 10.0 && m.width_m > 1.0 && m.height_m > 1.0, "{m:?}");
    let planners = client.list_planners(v1::ListPlannersRequest {}).await.expect("planners").into_inner().planners;
    for p in ["nearest", "coscan", "tf", "htp", "ncm", "ans-merge", "maans", "htp@latest", "htp:fresh", "ncm:fresh", "ans-merge:fresh", "maans:fresh"] {
        assert!(planners.iter().any(|x| x == p), "{p} missing from {planners:?}");
    }

    let first = client.evaluate(request("nearest", &[MAP], 2)).await.expect("evaluate").into_inner();
    assert_eq!(first.episodes.len(), 2);
    assert_eq!(first.episodes.iter().map(|e| e.seed).collect::<Vec<_>>(), [3, 4]);
    for e in &first.episodes {
        assert_eq!(e.map, MAP);
        assert!(e.steps >= 1 && e.steps <= 60, "{e:?}");
        assert!(e.coverage > 0.05 && e.coverage <= 1.0, "{e:?}");
        assert!((0.0..=1.0).contains(&e.mutual_overlap), "{e:?}");
    }
    let summary = first.summary.as_ref().and_then(|s| s.coverage).expect("summary");
    let mean = first.episodes.iter().map(|e| e.coverage).sum::<f64>() / 2.0;
    assert!((summary.mean - mean).abs() < 1e-12, "summary mean {} vs {mean}", summary.mean);
    let again = client.evaluate(request("nearest", &[MAP], 2)).await.expect("evaluate").into_inner();
    assert_eq!(again.episodes, first.episodes, "the same seed gives the same episodes");
    // The replan rule: empty is the default, `spent`; `reached` (the old schedule) is recorded
    // and runs other episodes (these are `mantm eval`'s, which differ there too).
    assert_eq!(first.replan, "spent");
    let by_rule = |replan: &str| v1::EvaluateRequest { replan: replan.into(), seed: 5, horizon: 200, ..request("nearest", &[MAP], 2) };
    let spent = client.evaluate(by_rule("spent")).await.expect("spent").into_inner();
    let reached = client.evaluate(by_rule("reached")).await.expect("reached").into_inner();
    assert_eq!((spent.replan.as_str(), reached.replan.as_str()), ("spent", "reached"));
    assert_eq!(client.evaluate(by_rule("")).await.expect("default rule").into_inner().episodes, spent.episodes, "empty is `spent`");
    assert_ne!(spent.episodes, reached.episodes, "replanning spent goals changes the episodes");

    let mut stream = client.evaluate_stream(request("nearest", &[MAP], 2)).await.expect("stream").into_inner();
    let mut progress = Vec::new();
    while let Some(p) = stream.message().await.expect("progress") {
        progress.push(p);
    }
    assert_eq!(progress.len(), 3, "one message per episode, then the result");
    assert_eq!(progress.iter().map(|p| (p.done, p.total)).collect::<Vec<_>>(), [(1, 2), (2, 2), (2, 2)]);
    let streamed = progress[2].result.as_ref().expect("the last message holds the result");
    assert_eq!(streamed.episodes, first.episodes, "streamed and unary evaluations agree");
    let e = client.evaluate_stream(request("nearest", &["no-such-map"], 1)).await.expect_err("checked before streaming");
    assert_eq!(e.code(), Code::NotFound);

    // `htp`, `ncm`, `ans-merge` and `maans` are the shipped weights, as on the command line;
    // `htp@latest` the learner's own.
    for name in ["htp", "htp@latest", "ncm", "ans-merge", "maans"] {
        let htp = client.evaluate(request(name, &[MAP], 1)).await.expect("htp evaluates").into_inner();
        assert_eq!(htp.episodes.len(), 1);
        assert!(htp.episodes[0].coverage > 0.05, "{name}: {:?}", htp.episodes[0]);
    }

    type Bad = (&'static str, v1::EvaluateRequest, Code, &'static str);
    let cases: Vec<Bad> = vec![
        ("unknown map", request("nearest", &["no-such-map"], 1), Code::NotFound, "no-such-map"),
        ("10^9 episodes", request("nearest", &[MAP], 1_000_000_000), Code::InvalidArgument, "at most 8"),
        ("0 agents", v1::EvaluateRequest { agents: 0, ..request("nearest", &[MAP], 1) }, Code::InvalidArgument, "agents"),
        ("99 agents", v1::EvaluateRequest { agents: 99, ..request("nearest", &[MAP], 1) }, Code::InvalidArgument, "agents"),
        ("no maps", request("nearest", &[], 1), Code::InvalidArgument, "maps"),
        ("huge horizon", v1::EvaluateRequest { horizon: 1_000_000, ..request("nearest", &[MAP], 1) }, Code::InvalidArgument, "horizon"),
        ("unknown replan rule", v1::EvaluateRequest { replan: "soon".into(), ..request("nearest", &[MAP], 1) }, Code::InvalidArgument, "unknown replan rule `soon`; known: reached, spent"),
        ("unknown planner", request("teleport", &[MAP], 1), Code::NotFound, "teleport"),
        ("a file path", request("htp:/etc/passwd", &[MAP], 1), Code::NotFound, "unknown planner"),
        ("a version not kept", request("htp@999", &[MAP], 1), Code::NotFound, "not kept"),
    ];
    for (what, req, code, words) in cases {
        let e = client.evaluate(req).await.expect_err(what);
        assert_eq!(e.code(), code, "{what}: {e:?}");
        assert!(e.message().contains(words), "{what}: `{}` should mention `{words}`", e.message());
    }

    use tonic_reflection::pb::{v1 as r1, v1alpha as r1a};
    let mut reflection = r1::server_reflection_client::ServerReflectionClient::with_interceptor(channel.clone(), bearer(Some(TOKEN)));
    let ask = r1::ServerReflectionRequest { host: String::new(), message_request: Some(r1::server_reflection_request::MessageRequest::ListServices(String::new())) };
    let mut answers = reflection.server_reflection_info(tokio_stream::iter([ask])).await.expect("reflection v1").into_inner();
    let Some(r1::server_reflection_response::MessageResponse::ListServicesResponse(list)) = answers.message().await.expect("answer").and_then(|a| a.message_response) else {
        panic!("no service list")
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    for s in ["mantm.v1.Evaluation", "mantm.v1.Learner", "grpc.health.v1.Health"] {
        assert!(names.iter().any(|n| n == s), "v1 reflection lists {names:?}");
    }
    let mut alpha = r1a::server_reflection_client::ServerReflectionClient::with_interceptor(channel.clone(), bearer(Some(TOKEN)));
    let ask = r1a::ServerReflectionRequest { host: String::new(), message_request: Some(r1a::server_reflection_request::MessageRequest::ListServices(String::new())) };
    let mut answers = alpha.server_reflection_info(tokio_stream::iter([ask])).await.expect("reflection v1alpha").into_inner();
    let Some(r1a::server_reflection_response::MessageResponse::ListServicesResponse(list)) = answers.message().await.expect("answer").and_then(|a| a.message_response) else {
        panic!("no service list")
    };
    assert!(list.service.iter().any(|s| s.name == "mantm.v1.Evaluation"), "v1alpha reflection");

    let metrics = learner.metrics();
    assert!(metrics.contains("mantm_evaluations_total{planner=\"nearest\"} 6"), "{metrics}");
    assert!(metrics.contains("mantm_process_rss_bytes") || metrics.contains("mantm_policy_version"), "{metrics}");
    let r = health.check(tonic_health::pb::HealthCheckRequest { service: String::new() }).await.expect("still healthy");
    assert_eq!(r.into_inner().status, tonic_health::pb::health_check_response::ServingStatus::Serving as i32);
}

/// `mantm_evaluations_running` in a metrics text.
fn running(metrics: &str) -> f64 {
    metrics.lines().find_map(|l| l.strip_prefix("mantm_evaluations_running ")?.trim().parse().ok()).unwrap_or(0.0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancelled_evaluations_keep_their_slot_until_their_work_stops() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut learner = Learner::start(dir.path(), &["--auth-token", TOKEN, "--eval-every", "0", "--eval-concurrency", "1", "--max-eval-episodes", "64"]);
    let channel = learner.wait_healthy(Duration::from_secs(120)).await;
    let client = EvaluationClient::with_interceptor(channel.clone(), bearer(Some(TOKEN)));
    // Callers that give up after 300 ms, over and over, with a long evaluation each.
    let mut callers = tokio::task::JoinSet::new();
    for _ in 0..6 {
        let mut client = client.clone();
        callers.spawn(async move {
            let long = v1::EvaluateRequest { horizon: 600, ..request("coscan", &[MAP], 32) };
            let _ = tokio::time::timeout(Duration::from_millis(300), client.evaluate(long)).await;
        });
    }
    let mut most = 0.0f64;
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(4) {
        most = most.max(running(&learner.metrics()));
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    while callers.join_next().await.is_some() {}
    assert!(most >= 1.0, "an evaluation ran");
    assert!(most <= 1.0, "{most} evaluations ran at once with --eval-concurrency 1");
    // The cancelled work stops starting episodes, so the slot comes back and a new call runs.
    let mut client = client.clone();
    let done = tokio::time::timeout(Duration::from_secs(120), client.evaluate(request("nearest", &[MAP], 1))).await;
    assert_eq!(done.expect("the slot came back").expect("evaluate").into_inner().episodes.len(), 1);
}
