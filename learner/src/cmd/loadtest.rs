//! `mantm loadtest`: a load generator against a running learner. `--actors` simulated actors
//! (each on its own connection) push valid synthetic trajectory chunks of realistic size as fast
//! as the learner takes them, `--eval-clients` clients call `Evaluate` in a loop, and
//! `--watchers` follow `WatchWeights` to time the weight broadcast. It stops after `--duration`
//! or `--max-requests`, whichever comes first, and reports per-RPC latency percentiles
//! (hdrhistogram), errors by gRPC status, throughput, and the learner's queue depth and RSS over
//! time (from its `Status` RPC and `/metrics`), as a table, JSON and a PNG.

use anyhow::Context;
use hdrhistogram::Histogram;
use mantm_htp::observation::SyntheticSizes;
use mantm_htp::rl::rollout::Rollout;
use mantm_proto::auth::BearerToken;
use mantm_proto::trajectory::{ChunkHeader, chunk_from_rollout};
use mantm_proto::v1;
use mantm_proto::v1::evaluation_client::EvaluationClient;
use mantm_proto::v1::learner_client::LearnerClient;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// Arguments of `mantm loadtest`.
#[derive(Debug, clap::Args)]
pub struct LoadtestArgs {
    /// Learner URL.
    #[arg(long, env = "MANTM_TARGET", default_value = "http://127.0.0.1:50051")]
    target: String,
    /// The learner's Prometheus endpoint (default: the target's host, port 9090, `/metrics`).
    #[arg(long)]
    metrics_url: Option<String>,
    /// Simulated actors, one connection each.
    #[arg(long, default_value_t = 4)]
    actors: usize,
    /// Concurrent evaluation clients.
    #[arg(long, default_value_t = 1)]
    eval_clients: usize,
    /// `WatchWeights` followers timing the weight broadcast.
    #[arg(long, default_value_t = 0)]
    watchers: usize,
    /// How long to run, e.g. `30s`, `2m`, `500ms`.
    #[arg(long, default_value = "30s", value_parser = parse_duration)]
    duration: Duration,
    /// Stop after this many requests in all.
    #[arg(long)]
    max_requests: Option<u64>,
    /// Bearer token of the learner.
    #[arg(long, env = "MANTM_AUTH_TOKEN", hide_env_values = true)]
    auth_token: Option<String>,
    /// Write the report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Plot over time (default: the JSON path with `.png`).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Decisions per synthetic chunk (an episode of 300 steps has about 20).
    #[arg(long, default_value_t = 20)]
    decisions: usize,
    /// Agents in the synthetic episodes.
    #[arg(long, default_value_t = 3)]
    agents: usize,
    /// Main nodes per synthetic observation.
    #[arg(long, default_value_t = 30)]
    main_nodes: usize,
    /// Ghosts per main node.
    #[arg(long, default_value_t = 4)]
    ghosts_per_main: usize,
    /// Planner the evaluation clients ask for.
    #[arg(long, default_value = "nearest")]
    eval_planner: String,
    /// Episode length of those evaluations, env steps.
    #[arg(long, default_value_t = 60)]
    eval_horizon: u32,
    /// Seed of the synthetic chunks.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Send real episodes instead: each actor steps an env on the bundled plans with the
    /// untrained HTP (sampling), `--agents` agents, `--horizon` steps, one chunk per episode.
    #[arg(long)]
    real_envs: bool,
    /// Episode length with `--real-envs`, env steps.
    #[arg(long, default_value_t = 300)]
    horizon: u32,
}

/// `30s`, `2m`, `500ms`, `1h` or plain seconds.
fn parse_duration(s: &str) -> Result<Duration, String> {
    let (number, unit) = s.find(|c: char| c.is_ascii_alphabetic()).map_or((s, "s"), |i| s.split_at(i));
    let v: f64 = number.trim().parse().map_err(|_| format!("`{s}` is not a duration like 30s, 2m or 500ms"))?;
    let secs = match unit {
        "ms" => v / 1000.0,
        "s" => v,
        "m" => v * 60.0,
        "h" => v * 3600.0,
        other => return Err(format!("unknown unit `{other}` in `{s}` (ms, s, m, h)")),
    };
    if !(secs.is_finite() && secs > 0.0 && secs < 1e7) {
        return Err(format!("`{s}` must be a positive duration"));
    }
    Ok(Duration::from_secs_f64(secs))
}

/// Latency and errors of one RPC.
struct RpcStats {
    micros: Histogram<u64>,
    errors: BTreeMap<String, u64>,
}

impl RpcStats {
    fn new() -> Self {
        Self { micros: Histogram::new_with_bounds(1, 600_000_000, 3).unwrap_or_else(|_| unreachable!("valid bounds")), errors: BTreeMap::new() }
    }

    fn record(&mut self, started: Instant, result: Result<(), &tonic::Status>) {
        let _ = self.micros.record(started.elapsed().as_micros().max(1) as u64);
        if let Err(s) = result {
            *self.errors.entry(status_name(s.code())).or_default() += 1;
        }
    }

    fn merge(&mut self, other: &RpcStats) {
        let _ = self.micros.add(&other.micros);
        for (k, v) in &other.errors {
            *self.errors.entry(k.clone()).or_default() += v;
        }
    }

    fn to_json(&self) -> serde_json::Value {
        let ms = |q: f64| self.micros.value_at_quantile(q) as f64 / 1000.0;
        json!({
            "count": self.micros.len(),
            "errors": self.errors,
            "p50_ms": ms(0.5), "p90_ms": ms(0.9), "p99_ms": ms(0.99), "max_ms": self.micros.max() as f64 / 1000.0,
        })
    }
}

type Stats = BTreeMap<&'static str, RpcStats>;

/// The canonical gRPC name of a status code (`RESOURCE_EXHAUSTED`).
fn status_name(code: tonic::Code) -> String {
    let camel = format!("{code:?}");
    let mut out = String::new();
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

/// What every task shares: the stop flag and the request budget.
struct Run {
    stop: AtomicBool,
    requests: AtomicU64,
    max_requests: u64,
    acked_transitions: AtomicU64,
}

impl Run {
    /// Takes one request from the budget; false once the run is over.
    fn take(&self) -> bool {
        !self.stop.load(Ordering::Relaxed) && self.requests.fetch_add(1, Ordering::Relaxed) < self.max_requests
    }
}

type Learner = LearnerClient<InterceptedService<Channel, BearerToken>>;

async fn connect(target: &str) -> anyhow::Result<Channel> {
    tonic::transport::Endpoint::from_shared(target.to_string())?.tcp_nodelay(true).connect().await.with_context(|| format!("connecting to {target}"))
}

async fn actor(i: usize, args: Arc<LoadtestArgs>, token: BearerToken, run: Arc<Run>) -> anyhow::Result<Stats> {
    let mut stats = Stats::new();
    let mut client: Learner = LearnerClient::with_interceptor(connect(&args.target).await?, token).max_encoding_message_size(64 << 20);
    let actor_id = format!("loadtest-{}-{i}", std::process::id());
    let t = Instant::now();
    let reg = client.register(v1::RegisterRequest { actor_id: actor_id.clone(), envs: 1, capabilities: vec!["synthetic".into()], first_unacknowledged: 0 }).await;
    stats.entry("Register").or_insert_with(RpcStats::new).record(t, reg.as_ref().map(|_| ()));
    let reg = reg.context("Register")?.into_inner();
    let sizes = SyntheticSizes { agents: args.agents, main: args.main_nodes, ghosts_per_main: args.ghosts_per_main, history_steps: 20 };
    let rollout = Rollout::synthetic(sizes, args.decisions, args.seed.wrapping_add(i as u64))?;
    let header = ChunkHeader { actor_id, session: reg.session, sequence: 0, policy_version: 0, policy_incarnation: reg.incarnation };
    let template = chunk_from_rollout(&rollout, &header, "synthetic", args.seed);
    let spaces = if args.real_envs { Some(Arc::new(super::bench::bundled_spaces()?)) } else { None };
    let (mut sequence, mut version) = (reg.next_sequence, reg.policy_version);
    while run.take() {
        let mut chunk = match &spaces {
            Some(spaces) => real_chunk(spaces.clone(), &args, &header, mantm_htp::rl::rollout::training_episode_seed(i as u64, sequence)).await?,
            None => template.clone(),
        };
        chunk.sequence = sequence;
        chunk.policy_version = version;
        let t = Instant::now();
        let r = client.push_chunk(chunk).await;
        stats.entry("PushChunk").or_insert_with(RpcStats::new).record(t, r.as_ref().map(|_| ()));
        match r {
            Ok(ack) => {
                let ack = ack.into_inner();
                sequence += 1;
                version = ack.policy_version;
                run.acked_transitions.fetch_add(ack.accepted_transitions, Ordering::Relaxed);
            }
            Err(s) if s.code() == tonic::Code::FailedPrecondition => {
                if let Ok(st) = client.status(v1::StatusRequest {}).await {
                    version = st.into_inner().policy_version;
                }
            }
            Err(s) if s.code() == tonic::Code::ResourceExhausted => tokio::time::sleep(Duration::from_millis(20)).await,
            Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
    Ok(stats)
}

/// One real episode of the untrained HTP as a chunk (stepped off the async threads).
async fn real_chunk(spaces: Arc<Vec<Arc<mantm_common::sim::PlanSpace>>>, args: &LoadtestArgs, header: &ChunkHeader, seed: u64) -> anyhow::Result<v1::TrajectoryChunk> {
    let cfg = mantm_common::sim::EnvConfig { n_agents: args.agents, horizon: args.horizon, ..Default::default() };
    let header = header.clone();
    tokio::task::spawn_blocking(move || {
        let space = spaces[(seed % spaces.len() as u64) as usize].clone();
        let map = space.plan().name().to_string();
        let actor = mantm_htp::planner::fresh_model().actor.clone();
        let r = mantm_htp::rl::rollout::rollout(space, cfg, seed, actor, burn::tensor::Device::flex(), &Default::default())?;
        Ok(chunk_from_rollout(&r, &header, &map, seed))
    })
    .await?
}

async fn evaluator(args: Arc<LoadtestArgs>, token: BearerToken, run: Arc<Run>) -> anyhow::Result<Stats> {
    let mut stats = Stats::new();
    let mut client = EvaluationClient::with_interceptor(connect(&args.target).await?, token);
    let t = Instant::now();
    let maps = client.list_maps(v1::ListMapsRequest {}).await;
    stats.entry("ListMaps").or_insert_with(RpcStats::new).record(t, maps.as_ref().map(|_| ()));
    let map = maps.context("ListMaps")?.into_inner().maps.into_iter().next().context("the learner lists no maps")?.name;
    let mut seed = args.seed;
    while run.take() {
        let request = v1::EvaluateRequest { planner: args.eval_planner.clone(), maps: vec![map.clone()], agents: 2, episodes: 1, seed, horizon: args.eval_horizon, replan: String::new() };
        seed += 1;
        let t = Instant::now();
        let r = client.evaluate(request).await;
        stats.entry("Evaluate").or_insert_with(RpcStats::new).record(t, r.as_ref().map(|_| ()));
        if r.is_err() {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    Ok(stats)
}

/// Follows the weights; records, per new version, the time from publication to its last piece.
async fn watcher(args: Arc<LoadtestArgs>, token: BearerToken, run: Arc<Run>) -> anyhow::Result<Stats> {
    let mut stats = Stats::new();
    let mut client: Learner = LearnerClient::with_interceptor(connect(&args.target).await?, token).max_decoding_message_size(64 << 20);
    let mut stream = client.watch_weights(v1::WatchWeightsRequest { have_version: None, have_incarnation: None }).await.context("WatchWeights")?.into_inner();
    let mut first = true;
    let broadcast = stats.entry("WeightsBroadcast").or_insert_with(RpcStats::new);
    loop {
        let piece = tokio::select! {
            p = stream.message() => p,
            _ = async { while !run.stop.load(Ordering::Relaxed) { tokio::time::sleep(Duration::from_millis(50)).await } } => break,
        };
        let Some(piece) = piece? else { break };
        if piece.last {
            if !first {
                let now = crate::clock::unix_micros();
                let _ = broadcast.micros.record(now.saturating_sub(piece.published_unix_micros).max(1));
            }
            first = false;
        }
    }
    Ok(stats)
}

/// One sample of the learner's state.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct Sample {
    t_s: f64,
    accepted_transitions: u64,
    queue_depth: u32,
    policy_version: u64,
    rss_bytes: Option<f64>,
}

/// `GET` of a plain-HTTP URL's body (the learner's `/metrics`).
fn http_get(url: &str) -> Option<String> {
    use std::io::{Read, Write};
    let rest = url.strip_prefix("http://")?;
    let (host, path) = rest.split_once('/').map_or((rest, "/"), |(h, p)| (h, p));
    let mut s = std::net::TcpStream::connect(host).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
    write!(s, "GET /{} HTTP/1.0\r\nHost: {host}\r\n\r\n", path.trim_start_matches('/')).ok()?;
    let mut text = String::new();
    s.read_to_string(&mut text).ok()?;
    Some(text.split_once("\r\n\r\n").map_or(text.clone(), |(_, b)| b.to_string()))
}

fn gauge(text: &str, name: &str) -> Option<f64> {
    text.lines().find_map(|l| l.strip_prefix(name).and_then(|v| v.trim().parse().ok()))
}

/// Runs the load test.
pub fn run(args: LoadtestArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.agents >= 1 && args.agents <= 8 && args.decisions >= 1 && args.main_nodes >= 1 && args.main_nodes <= 100, "synthetic sizes out of range");
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    runtime.block_on(load(Arc::new(args)))
}

async fn load(args: Arc<LoadtestArgs>) -> anyhow::Result<()> {
    let token = BearerToken::new(args.auth_token.as_deref()).map_err(|e| anyhow::anyhow!("{}", e.message()))?;
    let metrics_url = args.metrics_url.clone().unwrap_or_else(|| {
        let host = args.target.trim_start_matches("http://").trim_start_matches("https://").rsplit_once(':').map_or("127.0.0.1", |(h, _)| h).to_string();
        format!("http://{host}:9090/metrics")
    });
    let mut status_client: Learner = LearnerClient::with_interceptor(connect(&args.target).await?, token.clone());
    let run = Arc::new(Run { stop: AtomicBool::new(false), requests: AtomicU64::new(0), max_requests: args.max_requests.unwrap_or(u64::MAX), acked_transitions: AtomicU64::new(0) });
    let start = Instant::now();
    let sample = |s: v1::StatusResponse, rss: Option<f64>| Sample { t_s: start.elapsed().as_secs_f64(), accepted_transitions: s.accepted_transitions, queue_depth: s.queue_depth, policy_version: s.policy_version, rss_bytes: rss };
    let scrape = |url: String| async move { tokio::task::spawn_blocking(move || http_get(&url).and_then(|t| gauge(&t, "mantm_process_rss_bytes"))).await.ok().flatten() };
    let first = status_client.status(v1::StatusRequest {}).await.context("the learner's Status (is the token right?)")?.into_inner();
    let mut timeline = vec![sample(first, scrape(metrics_url.clone()).await)];
    let mut tasks = tokio::task::JoinSet::new();
    for i in 0..args.actors {
        tasks.spawn(actor(i, args.clone(), token.clone(), run.clone()));
    }
    for _ in 0..args.eval_clients {
        tasks.spawn(evaluator(args.clone(), token.clone(), run.clone()));
    }
    for _ in 0..args.watchers {
        tasks.spawn(watcher(args.clone(), token.clone(), run.clone()));
    }
    let deadline = start + args.duration;
    while Instant::now() < deadline && run.requests.load(Ordering::Relaxed) < run.max_requests && !tasks.is_empty() {
        tokio::time::sleep(Duration::from_millis(1000).min(deadline.saturating_duration_since(Instant::now()))).await;
        if let Ok(s) = status_client.status(v1::StatusRequest {}).await {
            timeline.push(sample(s.into_inner(), scrape(metrics_url.clone()).await));
        }
    }
    run.stop.store(true, Ordering::Relaxed);
    let elapsed = start.elapsed().as_secs_f64();
    let mut stats = Stats::new();
    let mut failures = Vec::new();
    while let Some(joined) = tasks.join_next().await {
        match joined {
            Ok(Ok(s)) => {
                for (k, v) in &s {
                    stats.entry(k).or_insert_with(RpcStats::new).merge(v);
                }
            }
            Ok(Err(e)) => failures.push(format!("{e:#}")),
            Err(e) => failures.push(e.to_string()),
        }
    }
    if let Ok(s) = status_client.status(v1::StatusRequest {}).await {
        timeline.push(sample(s.into_inner(), scrape(metrics_url.clone()).await));
    }
    let (begin, end) = (timeline[0], *timeline.last().unwrap_or(&timeline[0]));
    let learner_rate = (end.accepted_transitions - begin.accepted_transitions) as f64 / (end.t_s - begin.t_s).max(1e-3);
    let acked = run.acked_transitions.load(Ordering::Relaxed);
    let report = json!({
        "target": args.target,
        "actors": args.actors,
        "eval_clients": args.eval_clients,
        "watchers": args.watchers,
        "duration_s": elapsed,
        "transitions_per_s": acked as f64 / elapsed,
        "acknowledged_transitions": acked,
        "chunk": {"decisions": args.decisions, "agents": args.agents, "main_nodes": args.main_nodes, "ghosts_per_main": args.ghosts_per_main},
        "rpcs": stats.iter().map(|(k, v)| (k.to_string(), v.to_json())).collect::<serde_json::Map<_, _>>(),
        "learner": {
            "transitions_per_s": learner_rate,
            "policy_versions": end.policy_version - begin.policy_version,
            "queue_depth_max": timeline.iter().map(|s| s.queue_depth).max(),
            "rss_bytes_before": begin.rss_bytes,
            "rss_bytes_after": end.rss_bytes,
        },
        "task_failures": failures,
        "timeline": timeline,
    });
    println!("{:<18} {:>8} {:>9} {:>9} {:>9} {:>9}  errors", "rpc", "count", "p50 ms", "p90 ms", "p99 ms", "max ms");
    for (name, s) in &stats {
        let j = s.to_json();
        println!(
            "{name:<18} {:>8} {:>9.2} {:>9.2} {:>9.2} {:>9.2}  {}",
            j["count"], j["p50_ms"].as_f64().unwrap_or(0.0), j["p90_ms"].as_f64().unwrap_or(0.0), j["p99_ms"].as_f64().unwrap_or(0.0), j["max_ms"].as_f64().unwrap_or(0.0), j["errors"]
        );
    }
    println!(
        "{:.1} s: {:.0} transitions/s acknowledged ({:.0}/s by the learner's count), {} new policy versions, queue depth ≤ {}, learner RSS {} → {} MB",
        elapsed,
        acked as f64 / elapsed,
        learner_rate,
        end.policy_version - begin.policy_version,
        report["learner"]["queue_depth_max"],
        begin.rss_bytes.map_or("?".into(), |b| format!("{:.0}", b / 1e6)),
        end.rss_bytes.map_or("?".into(), |b| format!("{:.0}", b / 1e6)),
    );
    for f in &failures {
        tracing::warn!(failure = f, "a load task failed");
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(plot) = args.plot.clone().or_else(|| args.json.as_ref().map(|j| j.with_extension("png"))) {
        draw(&timeline, &plot)?;
    }
    anyhow::ensure!(failures.is_empty() || !stats.is_empty(), "every load task failed: {}", failures.join("; "));
    Ok(())
}

/// One point of the load test's timeline chart.
struct TimelineRow {
    t_s: f64,
    rate: Option<f64>,
    queue_depth: f64,
    rss_mb: Option<f64>,
}

/// Two panels over time: ingest rate, and queue depth with RSS.
fn draw(timeline: &[Sample], path: &std::path::Path) -> anyhow::Result<()> {
    let rows: Vec<TimelineRow> = timeline
        .iter()
        .enumerate()
        .map(|(i, s)| TimelineRow {
            t_s: s.t_s,
            rate: i.checked_sub(1).map(|p| s.accepted_transitions.saturating_sub(timeline[p].accepted_transitions) as f64 / (s.t_s - timeline[p].t_s).max(1e-3)),
            queue_depth: f64::from(s.queue_depth),
            rss_mb: s.rss_bytes.map(|r| r / 1e6),
        })
        .collect();
    crate::chart::draw_panels(path, &rows, ("seconds", |r| r.t_s), (2, 1), vec![
        ("transitions/s accepted by the learner", vec![("transitions/s", |r| r.rate)]),
        ("learner queue depth (chunks) and RSS (MB)", vec![("queue depth", |r| Some(r.queue_depth)), ("RSS MB", |r| r.rss_mb)]),
    ])
}

#[cfg(test)]
mod tests {
    use super::{parse_duration, status_name};
    use std::time::Duration;

    #[test]
    fn durations_parse_with_units_and_refuse_nonsense() {
        assert_eq!(parse_duration("30s"), Ok(Duration::from_secs(30)));
        assert_eq!(parse_duration("2m"), Ok(Duration::from_secs(120)));
        assert_eq!(parse_duration("500ms"), Ok(Duration::from_millis(500)));
        assert_eq!(parse_duration("7"), Ok(Duration::from_secs(7)));
        for bad in ["", "-3s", "abc", "5x", "NaNs", "0s"] {
            assert!(parse_duration(bad).is_err(), "{bad}");
        }
        assert_eq!(status_name(tonic::Code::ResourceExhausted), "RESOURCE_EXHAUSTED");
        assert_eq!(status_name(tonic::Code::Ok), "OK");
    }
}
