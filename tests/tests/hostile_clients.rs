//! A real `mantm serve` against hostile clients that hold a valid token: memory bombs (unary,
//! concurrent and streamed), maximum-size chunks, 10,000 connections and 100,000 Registers
//! leave its resident memory within a stated budget, and afterwards it still takes a real
//! chunk and has lost nothing it accepted. Roles: an evaluation credential is refused on every
//! Learner RPC. And a learner refuses to start open to the network or with a weak token.

use mantm_proto::Bytes;
use mantm_proto::refusal::Refusal;
use mantm_proto::v1;
use mantm_proto::v1::evaluation_client::EvaluationClient;
use mantm_proto::v1::learner_client::LearnerClient;
use mantm_tests::{Learner, bearer, run, stderr, synthetic_chunk};
use prost::bytes::BufMut;
use std::time::Duration;
use tonic::codec::{BufferSettings, Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::codegen::http::uri::PathAndQuery;
use tonic::metadata::MetadataValue;
use tonic::transport::Channel;
use tonic::{Code, Request, Status};

const TOKEN: &str = "hostile-actor-token-0123";
const EVAL_TOKEN: &str = "hostile-eval-token-0123";

/// The learner's default largest message.
const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// How much a learner's peak resident memory may grow under one attack.
const ATTACK_BUDGET_BYTES: u64 = 512 << 20;

const MIB: f64 = (1 << 20) as f64;

/// Sends bytes as they are, whatever they encode: what a hostile client can put on the wire.
#[derive(Debug, Clone, Default)]
struct RawBytes;

#[derive(Debug, Clone, Default)]
struct RawEncoder;

impl Encoder for RawEncoder {
    type Item = Bytes;
    type Error = Status;

    fn encode(&mut self, item: Bytes, buf: &mut EncodeBuf<'_>) -> Result<(), Status> {
        buf.put_slice(&item);
        Ok(())
    }

    fn buffer_settings(&self) -> BufferSettings {
        BufferSettings::default()
    }
}

impl Codec for RawBytes {
    type Encode = Bytes;
    type Decode = v1::PushChunkResponse;
    type Encoder = RawEncoder;
    type Decoder = ResponseDecoder;

    fn encoder(&mut self) -> RawEncoder {
        RawEncoder
    }

    fn decoder(&mut self) -> ResponseDecoder {
        ResponseDecoder(tonic_prost::ProstDecoder::new(BufferSettings::default()))
    }
}

/// Decodes the learner's answers (a `PushChunkResponse`, or a `StreamChunksResponse`, whose
/// fields the test does not read).
#[derive(Debug)]
struct ResponseDecoder(tonic_prost::ProstDecoder<v1::PushChunkResponse>);

impl Decoder for ResponseDecoder {
    type Item = v1::PushChunkResponse;
    type Error = Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<v1::PushChunkResponse>, Status> {
        self.0.decode(buf)
    }
}

fn authorized<T>(message: T) -> Request<T> {
    let mut request = Request::new(message);
    request.metadata_mut().insert("authorization", MetadataValue::try_from(format!("Bearer {TOKEN}")).expect("ascii"));
    request
}

/// One raw `PushChunk`.
async fn push_raw(channel: Channel, bytes: Bytes) -> Result<v1::PushChunkResponse, Status> {
    let mut grpc = tonic::client::Grpc::new(channel);
    grpc.ready().await.map_err(|e| Status::unavailable(e.to_string()))?;
    grpc.unary(authorized(bytes), PathAndQuery::from_static("/mantm.v1.Learner/PushChunk"), RawBytes).await.map(tonic::Response::into_inner)
}

/// One raw `StreamChunks` of `messages`.
async fn stream_raw(channel: Channel, messages: Vec<Bytes>) -> Result<v1::PushChunkResponse, Status> {
    let mut grpc = tonic::client::Grpc::new(channel);
    grpc.ready().await.map_err(|e| Status::unavailable(e.to_string()))?;
    let stream = tokio_stream::iter(messages);
    grpc.client_streaming(authorized(stream), PathAndQuery::from_static("/mantm.v1.Learner/StreamChunks"), RawBytes).await.map(tonic::Response::into_inner)
}

/// The memory bomb: empty decisions (`0x2A 0x00`) filling a maximum-size message.
fn bomb() -> Bytes {
    std::iter::repeat_n([0x2A, 0x00], (MAX_MESSAGE_BYTES - 64) / 2).flatten().collect::<Vec<u8>>().into()
}

/// A maximum-size chunk that passes the wire check (one decision of 4 million floats) and is
/// refused only after decoding, as its shapes do not match.
fn dense() -> Bytes {
    let observation = v1::Observation { nodes: vec![0.5; (MAX_MESSAGE_BYTES - 4096) / 4], globals: vec![0.0; 4], ..Default::default() };
    let chunk = v1::TrajectoryChunk {
        actor_id: "dense".into(),
        decisions: vec![v1::Decision { step: 0, observation: Some(observation), acting: vec![true], actions: vec![0], log_probs: vec![0.0], regions: Vec::new() }],
        ..Default::default()
    };
    prost::Message::encode_to_vec(&chunk).into()
}

/// A real-shaped episode chunk.
fn legit_chunk(reg: &v1::RegisterResponse, actor_id: &str, sequence: u64) -> v1::TrajectoryChunk {
    synthetic_chunk(reg, actor_id, sequence, 2)
}

fn learner_client(channel: &Channel, token: &str) -> LearnerClient<tonic::service::interceptor::InterceptedService<Channel, mantm_proto::auth::BearerToken>> {
    LearnerClient::with_interceptor(channel.clone(), bearer(Some(token)))
}

/// A learner with the actor token, `extra` flags and no in-training evaluations, once healthy.
async fn serving(dir: &std::path::Path, extra: &[&str]) -> (Learner, Channel) {
    let mut flags = vec!["--fresh", "--auth-token", TOKEN, "--eval-every", "0"];
    flags.extend_from_slice(extra);
    let mut learner = Learner::start(dir, &flags);
    let channel = learner.wait_healthy(Duration::from_secs(120)).await;
    (learner, channel)
}

/// Runs `attack`, then checks the learner's peak memory grew by less than the budget and
/// prints the figures.
async fn within_budget<F: std::future::Future<Output = ()>>(learner: &Learner, name: &str, attack: F) {
    let (rss, peak_before) = learner.rss_and_peak_bytes();
    attack.await;
    let (after, peak) = learner.rss_and_peak_bytes();
    eprintln!("{name}: RSS {:.0} MiB before, peak {:.0} MiB (was {:.0}), {:.0} MiB after", rss as f64 / MIB, peak as f64 / MIB, peak_before as f64 / MIB, after as f64 / MIB);
    assert!(peak < peak_before.max(rss) + ATTACK_BUDGET_BYTES, "{name}: peak {peak} bytes from {rss} (budget {ATTACK_BUDGET_BYTES})");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn memory_attacks_stay_within_budget_and_lose_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (learner, channel) = serving(dir.path(), &["--episodes-per-update", "1000"]).await;
    let mut client = learner_client(&channel, TOKEN);
    let reg = client.register(v1::RegisterRequest { actor_id: "honest".into(), envs: 1, ..Default::default() }).await.expect("register").into_inner();
    client.push_chunk(legit_chunk(&reg, "honest", 0)).await.expect("a real chunk before");

    // 8 concurrent maximum-size bombs, each on its own connection.
    within_budget(&learner, "8 concurrent bombs", async {
        let mut calls = tokio::task::JoinSet::new();
        for _ in 0..8 {
            let channel = tonic::transport::Endpoint::from_shared(learner.url()).expect("url").connect().await.expect("connect");
            calls.spawn(push_raw(channel, bomb()));
        }
        while let Some(r) = calls.join_next().await {
            let e = r.expect("task").expect_err("a bomb is refused");
            assert!(e.code() == Code::InvalidArgument || e.code() == Code::ResourceExhausted, "{e:?}");
            if e.code() == Code::InvalidArgument {
                assert_eq!(Refusal::of(&e), Some(Refusal::Invalid), "{e:?}");
                assert!(e.message().contains("decisions"), "{}", e.message());
            }
        }
    })
    .await;

    // A stream of them: 32 bombs one after another, and a StreamChunks call of bombs.
    within_budget(&learner, "a stream of bombs", async {
        for _ in 0..32 {
            let e = push_raw(channel.clone(), bomb()).await.expect_err("refused");
            assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
        }
        let e = stream_raw(channel.clone(), vec![bomb(), bomb(), bomb()]).await.expect_err("refused");
        assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    })
    .await;

    // 8 concurrent maximum-size chunks that decode: bounded by the ingest permits.
    within_budget(&learner, "8 concurrent dense chunks", async {
        let mut calls = tokio::task::JoinSet::new();
        for _ in 0..8 {
            calls.spawn(push_raw(channel.clone(), dense()));
        }
        while let Some(r) = calls.join_next().await {
            let e = r.expect("task").expect_err("refused after decoding");
            assert!(e.code() == Code::InvalidArgument || e.code() == Code::ResourceExhausted, "{e:?}");
        }
    })
    .await;

    // Still serving, and nothing accepted was lost.
    client.push_chunk(legit_chunk(&reg, "honest", 1)).await.expect("a real chunk after");
    let status = client.status(v1::StatusRequest {}).await.expect("status").into_inner();
    assert_eq!(status.accepted_chunks, 2, "{status:?}");
    let metrics = learner.metrics();
    assert!(metrics.lines().any(|l| l.starts_with("mantm_chunks_rejected_total{reason=\"invalid_decisions\"}")), "bombs counted by reason");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_thousand_connections_and_a_hundred_thousand_registers_stay_within_budget() {
    // The test itself holds 10,000 sockets.
    let (_, hard) = nix::sys::resource::getrlimit(nix::sys::resource::Resource::RLIMIT_NOFILE).expect("getrlimit");
    nix::sys::resource::setrlimit(nix::sys::resource::Resource::RLIMIT_NOFILE, hard.min(65_536), hard).expect("setrlimit");
    let dir = tempfile::tempdir().expect("tempdir");
    let (learner, channel) = serving(dir.path(), &["--episodes-per-update", "1000"]).await;
    let mut client = learner_client(&channel, TOKEN);
    let reg = client.register(v1::RegisterRequest { actor_id: "honest".into(), envs: 1, ..Default::default() }).await.expect("register").into_inner();
    client.push_chunk(legit_chunk(&reg, "honest", 0)).await.expect("a real chunk");

    let port = learner.port;
    within_budget(&learner, "10,000 connections", async {
        let sockets = tokio::task::spawn_blocking(move || {
            (0..10_000).filter_map(|_| std::net::TcpStream::connect(("127.0.0.1", port)).ok()).collect::<Vec<_>>()
        })
        .await
        .expect("connect");
        assert!(sockets.len() >= 9_000, "{} connected", sockets.len());
        tokio::time::sleep(Duration::from_secs(2)).await;
    })
    .await;
    assert!(learner.metrics().lines().any(|l| l.starts_with("mantm_connections_refused_total") && !l.ends_with(" 0")), "connections past the limit are closed");

    // The flood, while the honest actor keeps pushing an episode every half second.
    let flooding = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let honest = {
        let (mut client, reg, flooding) = (client.clone(), reg.clone(), flooding.clone());
        tokio::spawn(async move {
            let mut sequence = 1;
            while flooding.load(std::sync::atomic::Ordering::Relaxed) {
                let ack = client.push_chunk(legit_chunk(&reg, "honest", sequence)).await.expect("the honest actor's chunk during the flood").into_inner();
                assert!(!ack.duplicate, "{ack:?}");
                sequence += 1;
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
            sequence
        })
    };
    within_budget(&learner, "100,000 Registers", async {
        let mut tasks = tokio::task::JoinSet::new();
        for t in 0..16 {
            let mut client = learner_client(&channel, TOKEN);
            tasks.spawn(async move {
                let (mut ok, mut full) = (0usize, 0usize);
                for i in 0..6_250 {
                    match client.register(v1::RegisterRequest { actor_id: format!("flood-{t}-{i}"), envs: 1, ..Default::default() }).await {
                        Ok(_) => ok += 1,
                        Err(e) if e.code() == Code::ResourceExhausted => full += 1,
                        Err(e) => panic!("register: {e:?}"),
                    }
                }
                (ok, full)
            });
        }
        let (mut ok, mut full) = (0, 0);
        while let Some(r) = tasks.join_next().await {
            let (o, f) = r.expect("task");
            ok += o;
            full += f;
        }
        // The table holds 4096 actors, "honest" among them: a flood actor is evicted only once
        // it has been silent for 30 s, so on a slow machine a few thousand more get in.
        assert_eq!(ok + full, 100_000);
        assert!(ok >= 4095 && full > 50_000, "{ok} registered, {full} refused");
    })
    .await;
    flooding.store(false, std::sync::atomic::Ordering::Relaxed);
    let pushed = honest.await.expect("honest actor");

    // The honest actor kept its session and its place; every chunk it was acknowledged counts.
    let status = client.status(v1::StatusRequest {}).await.expect("status").into_inner();
    assert_eq!(status.accepted_chunks, pushed, "{status:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_evaluation_credential_is_refused_on_every_learner_rpc() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_learner, channel) = serving(dir.path(), &["--eval-token", EVAL_TOKEN]).await;
    let mut actor = learner_client(&channel, TOKEN);
    let reg = actor.register(v1::RegisterRequest { actor_id: "honest".into(), envs: 1, ..Default::default() }).await.expect("register").into_inner();

    let mut evaluator = learner_client(&channel, EVAL_TOKEN);
    let denied = |r: Result<Code, Status>| assert_eq!(r.map_err(|e| e.code()), Err(Code::PermissionDenied));
    let chunk = legit_chunk(&reg, "honest", 0);
    denied(evaluator.register(v1::RegisterRequest { actor_id: "honest".into(), envs: 1, ..Default::default() }).await.map(|_| Code::Ok));
    denied(evaluator.push_chunk(chunk.clone()).await.map(|_| Code::Ok));
    denied(evaluator.stream_chunks(tokio_stream::iter(vec![chunk.clone()])).await.map(|_| Code::Ok));
    denied(evaluator.watch_weights(v1::WatchWeightsRequest::default()).await.map(|_| Code::Ok));
    denied(evaluator.get_weights(v1::GetWeightsRequest::default()).await.map(|_| Code::Ok));
    denied(evaluator.status(v1::StatusRequest {}).await.map(|_| Code::Ok));

    // With the actor token: a far-off sequence is refused, and cannot make later chunks duplicates.
    for far in [1u64 << 63, u64::MAX] {
        let mut bad = chunk.clone();
        bad.sequence = far;
        let e = actor.push_chunk(bad).await.expect_err("far sequence");
        assert_eq!((e.code(), Refusal::of(&e)), (Code::InvalidArgument, Some(Refusal::SequenceWindow)), "{far}: {e:?}");
    }
    // The evaluation token evaluates; the actor's session and place are untouched.
    let planners = EvaluationClient::with_interceptor(channel.clone(), bearer(Some(EVAL_TOKEN))).list_planners(v1::ListPlannersRequest {}).await.expect("list planners");
    assert!(planners.into_inner().planners.iter().any(|p| p == "htp"));
    let ack = actor.push_chunk(chunk).await.expect("the actor's chunk").into_inner();
    assert!(!ack.duplicate && ack.accepted_transitions > 0, "{ack:?}");
}

#[test]
fn a_learner_refuses_to_start_open_or_with_a_weak_token() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ckpt = dir.path().join("checkpoints");
    let ckpt = ckpt.to_str().expect("utf8");
    let serve = |extra: &[&str]| {
        let mut args = vec!["serve", "--fresh", "--listen", "0.0.0.0:0", "--metrics-listen", "127.0.0.1:0", "--checkpoint-dir", ckpt];
        args.extend_from_slice(extra);
        run("mantm", &args)
    };
    let open = serve(&[]);
    assert!(!open.status.success() && stderr(&open).contains("--insecure"), "{}", stderr(&open));
    let placeholder = serve(&["--auth-token", "replace-me-before-deploying"]);
    assert!(!placeholder.status.success() && stderr(&placeholder).contains("placeholder"), "{}", stderr(&placeholder));
    let short = serve(&["--auth-token", "short-token"]);
    assert!(!short.status.success() && stderr(&short).contains("16 bytes"), "{}", stderr(&short));
    let same = serve(&["--auth-token", TOKEN, "--eval-token", TOKEN]);
    assert!(!same.status.success() && stderr(&same).contains("differ"), "{}", stderr(&same));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_open_learner_on_the_network_starts_with_insecure_and_says_so() {
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("open.log");
    let address_file = dir.path().join("open.addr");
    let file = std::fs::File::create(&log).expect("log");
    let mut child = std::process::Command::new(mantm_tests::binary("mantm"))
        .args(["serve", "--fresh", "--eval-every", "0", "--insecure", "--listen", "0.0.0.0:0", "--metrics-listen", "127.0.0.1:0"])
        .arg("--checkpoint-dir")
        .arg(dir.path().join("checkpoints"))
        .arg("--address-file")
        .arg(&address_file)
        .stdout(file.try_clone().expect("log"))
        .stderr(file)
        .spawn()
        .expect("mantm serve");
    let (port, _) = mantm_tests::wait_bound(&mut child, &address_file, &log);
    let url = format!("http://127.0.0.1:{port}");
    let started = std::time::Instant::now();
    let status = loop {
        assert!(child.try_wait().expect("wait").is_none(), "exited:\n{}", std::fs::read_to_string(&log).unwrap_or_default());
        if let Ok(channel) = tonic::transport::Endpoint::from_shared(url.clone()).expect("url").connect().await {
            if let Ok(s) = LearnerClient::new(channel).status(v1::StatusRequest {}).await {
                break s.into_inner();
            }
        }
        assert!(started.elapsed() < Duration::from_secs(120), "not serving");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(status.accepted_chunks, 0);
    assert!(std::fs::read_to_string(&log).expect("log").contains("serving without a token"), "an open learner says so");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn weight_streams_past_the_limit_are_refused_until_one_closes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_learner, channel) = serving(dir.path(), &["--max-weight-streams", "2"]).await;
    let mut client = learner_client(&channel, TOKEN);
    // Two watchers that never read past the first piece hold both streams.
    let first = client.watch_weights(v1::WatchWeightsRequest::default()).await.expect("first watcher").into_inner();
    let _second = client.watch_weights(v1::WatchWeightsRequest::default()).await.expect("second watcher").into_inner();
    assert_eq!(client.watch_weights(v1::WatchWeightsRequest::default()).await.expect_err("third").code(), Code::ResourceExhausted);
    assert_eq!(client.get_weights(v1::GetWeightsRequest::default()).await.expect_err("a one-off read too").code(), Code::ResourceExhausted);
    drop(first);
    // The closed stream's permit comes back once the server notices.
    let started = std::time::Instant::now();
    let mut pieces = loop {
        match client.get_weights(v1::GetWeightsRequest::default()).await {
            Ok(r) => break r.into_inner(),
            Err(e) => assert!(e.code() == Code::ResourceExhausted && started.elapsed() < Duration::from_secs(30), "{e:?}"),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let mut bytes = 0;
    while let Some(piece) = pieces.message().await.expect("piece") {
        bytes += piece.data.len();
    }
    assert!(bytes > 1000, "the weights came whole: {bytes} bytes");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clients_that_never_finish_their_push_cannot_hold_the_ingest_permits() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_learner, channel) = serving(dir.path(), &["--ingest-concurrency", "2", "--push-deadline-ms", "1500"]).await;
    // Four pushes whose body never comes: two hold the permits, two wait for them.
    let mut stalled = tokio::task::JoinSet::new();
    for _ in 0..4 {
        let channel = channel.clone();
        stalled.spawn(async move {
            let mut grpc = tonic::client::Grpc::new(channel);
            grpc.ready().await.map_err(|e| Status::unavailable(e.to_string()))?;
            let never = tokio_stream::pending::<Bytes>();
            grpc.client_streaming(authorized(never), PathAndQuery::from_static("/mantm.v1.Learner/PushChunk"), RawBytes).await.map(tonic::Response::into_inner)
        });
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut client = learner_client(&channel, TOKEN);
    let reg = client.register(v1::RegisterRequest { actor_id: "honest".into(), envs: 1, ..Default::default() }).await.expect("register").into_inner();
    let ack = client.push_chunk(legit_chunk(&reg, "honest", 0)).await.expect("the honest push gets a permit once the stalled ones time out").into_inner();
    assert!(!ack.duplicate && ack.accepted_transitions > 0, "{ack:?}");
    while let Some(r) = stalled.join_next().await {
        let e = r.expect("task").expect_err("never completes");
        assert_eq!(e.code(), Code::DeadlineExceeded, "{e:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_clients_cannot_hold_the_http_port_and_the_dashboard_needs_the_token() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (learner, _channel) = serving(dir.path(), &["--eval-token", EVAL_TOKEN]).await;
    let addr = format!("127.0.0.1:{}", learner.metrics_port);
    // More idle connections than the port keeps: they say nothing, and are never closed by us.
    let idle: Vec<std::net::TcpStream> = (0..80).map(|_| std::net::TcpStream::connect(&addr).expect("connect")).collect();
    let started = std::time::Instant::now();
    // Idle connections are dropped after 10 s, so scrapes get through again.
    let answer = loop {
        let addr = addr.clone();
        let got = tokio::task::spawn_blocking(move || std::panic::catch_unwind(|| mantm_tests::http_get(&addr, "/metrics", &[])).ok()).await.expect("join");
        if let Some((200, body)) = got {
            break body;
        }
        assert!(started.elapsed() < Duration::from_secs(40), "/metrics never answered while idle clients held the port");
        tokio::time::sleep(Duration::from_millis(500)).await;
    };
    assert!(answer.contains("mantm_policy_version"), "{answer:.300}");
    eprintln!("/metrics answered {:.1} s after 80 idle connections were opened", started.elapsed().as_secs_f64());
    drop(idle);
    let get = |path: &'static str, headers: Vec<(&'static str, String)>| {
        let addr = addr.clone();
        async move {
            tokio::task::spawn_blocking(move || {
                let h: Vec<(&str, &str)> = headers.iter().map(|(k, v)| (*k, v.as_str())).collect();
                mantm_tests::http_get(&addr, path, &h).0
            })
            .await
            .expect("join")
        }
    };
    assert_eq!(get("/live", vec![]).await, 401);
    assert_eq!(get("/live", vec![("Authorization", "Bearer not-the-token-at-all".into())]).await, 401);
    assert_eq!(get("/?token=not-the-token-at-all", vec![]).await, 401);
    assert_eq!(get("/live", vec![("Authorization", format!("Bearer {EVAL_TOKEN}"))]).await, 200, "the evaluation token opens the dashboard");
    assert_eq!(get("/?token=hostile-eval-token-0123", vec![]).await, 303, "a right token in the URL becomes a cookie");
}
