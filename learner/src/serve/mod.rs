//! `mantm serve`: the learner server. One gRPC port carries the `Learner` service (actors
//! register, push trajectory chunks, watch weights), the `Evaluation` service, gRPC health and
//! server reflection (v1 and v1alpha); Prometheus metrics are on a second port. A training
//! thread turns accepted episodes into MAPPO updates and publishes each new version.
//!
//! Start-up: the latest checkpoint in `--checkpoint-dir` is resumed; without one the weights
//! come from `--init`, else the shipped `models/htp.safetensors`, else (`--fresh`) fresh ones.
//! SIGTERM or Ctrl-C: pushes are refused, the running update finishes, a checkpoint and the
//! run report are written, the final version is sent to watching actors marked
//! `learner_stopping`, and the server exits.

pub mod board;
pub mod bound;
pub mod dashboard;
pub mod evaluation;
pub mod learner_api;
pub mod limits;
pub mod state;
pub mod telemetry;
pub mod training;

use crate::mappo::config::TrainConfig;
use crate::mappo::trainer::Trainer;
use crate::runlog::RunInfo;
use anyhow::Context;
use evaluation::{EvaluationApi, MapCatalog};
use learner_api::LearnerApi;
use mantm_common::floorplan::{LoadOptions, catalog};
use mantm_htp::checkpoint;
use mantm_common::sim::PlanSpace;
use mantm_proto::auth::RequireBearer;
use mantm_proto::stop_signal::stop_signal;
use mantm_proto::v1::evaluation_server::EvaluationServer;
use mantm_proto::v1::learner_server::LearnerServer;
use state::{IngestSettings, Shared, Work};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tonic::service::interceptor::InterceptedService;
use training::TrainingSettings;

/// How long open calls may run on after shutdown began.
const HARD_STOP_AFTER: Duration = Duration::from_secs(10);
/// HTTP/2 streams (calls) one connection may have open at once.
const MAX_STREAMS_PER_CONNECTION: u32 = 64;
/// An idle connection is pinged this often ...
const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(30);
/// ... and closed when a ping is not answered within this.
const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(20);

/// Arguments of `mantm serve` (each also read from its `MANTM_*` environment variable).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// burn backend the trainer runs on (the Evaluation service and the periodic greedy
    /// evaluation stay on the CPU: their batch-1 decisions are latency-bound).
    #[command(flatten)]
    pub device: mantm_htp::device::DeviceArgs,
    /// gRPC address.
    #[arg(long, env = "MANTM_LISTEN", default_value = "127.0.0.1:50051")]
    pub listen: SocketAddr,
    /// HTTP address of Prometheus `/metrics` and the live dashboard (`/`).
    #[arg(long, env = "MANTM_METRICS_LISTEN", default_value = "127.0.0.1:9090")]
    pub metrics_listen: SocketAddr,
    /// Once both ports are bound, write them here as JSON (`{"grpc": .., "metrics": ..}`), so a
    /// launcher that asked for port 0 learns which ports the OS gave.
    #[arg(long, env = "MANTM_ADDRESS_FILE")]
    pub address_file: Option<PathBuf>,
    /// A read-only credential for the dashboard alone (at least 16 bytes); the actor and
    /// evaluation tokens open it too. Without any token the dashboard is open.
    #[arg(long, env = "MANTM_DASHBOARD_TOKEN", hide_env_values = true)]
    pub dashboard_token: Option<String>,
    /// Trainer checkpoints: resumed from on start, `htp@<version>` evaluations read them.
    #[arg(long, env = "MANTM_CHECKPOINT_DIR", default_value = "checkpoints")]
    pub checkpoint_dir: PathBuf,
    /// Keep a run report here (`metrics.csv`, `curves.png`, `report.md`, `htp.safetensors`).
    #[arg(long, env = "MANTM_RUN_DIR")]
    pub run_dir: Option<PathBuf>,
    /// The actor token: `authorization: Bearer <token>` on every RPC but health (at least 16
    /// bytes, not a placeholder).
    #[arg(long, visible_alias = "actor-token", env = "MANTM_AUTH_TOKEN", hide_env_values = true)]
    pub auth_token: Option<String>,
    /// The evaluation token: the Evaluation service and reflection only (`PERMISSION_DENIED`
    /// on every Learner RPC). Needs `--auth-token`.
    #[arg(long, env = "MANTM_EVAL_TOKEN", hide_env_values = true)]
    pub eval_token: Option<String>,
    /// Serve without a token on a non-loopback address (otherwise the learner refuses to start).
    #[arg(long, env = "MANTM_INSECURE")]
    pub insecure: bool,
    /// Training config (YAML or JSON `TrainConfig`); defaults are the official settings.
    #[arg(long, env = "MANTM_CONFIG")]
    pub config: Option<PathBuf>,
    /// When agents replan between global steps in the actors' and the greedy evaluation's
    /// episodes (`reached` or `spent`), over the config's `replan` (default `spent`); actors are
    /// told it when they register.
    #[arg(long, value_name = "REPLAN")]
    pub replan: Option<mantm_common::planners::Replan>,
    /// Initial weights when there is no checkpoint (default: the shipped weights of the config's
    /// network, `models/<network>.safetensors`).
    #[arg(long, env = "MANTM_INIT")]
    pub init: Option<PathBuf>,
    /// Start from fresh random weights when there is no checkpoint.
    #[arg(long, env = "MANTM_FRESH")]
    pub fresh: bool,
    /// Ignore checkpoints already in `--checkpoint-dir` (they are replaced as training goes).
    #[arg(long)]
    pub restart: bool,
    /// TLS certificate (PEM); with `--tls-key`, the server speaks TLS.
    #[arg(long, env = "MANTM_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// TLS private key (PEM).
    #[arg(long, env = "MANTM_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Episodes of one team size per MAPPO update.
    #[arg(long, env = "MANTM_EPISODES_PER_UPDATE", default_value_t = 4)]
    pub episodes_per_update: usize,
    /// Ingest queue capacity, chunks (one chunk is one episode).
    #[arg(long, env = "MANTM_QUEUE_CAPACITY", default_value_t = 64)]
    pub queue_capacity: usize,
    /// Chunks from a policy more than this many versions old are refused.
    #[arg(long, env = "MANTM_MAX_POLICY_LAG", default_value_t = 2)]
    pub max_policy_lag: u64,
    /// Largest accepted message, MiB (larger ones fail with OUT_OF_RANGE).
    #[arg(long, env = "MANTM_MAX_MESSAGE_MIB", default_value_t = 16)]
    pub max_message_mib: usize,
    /// Bytes of accepted chunks the ingest queue may hold, MiB (beyond: pushes wait, then
    /// RESOURCE_EXHAUSTED).
    #[arg(long, env = "MANTM_QUEUE_MIB", default_value_t = 512)]
    pub queue_mib: u32,
    /// `PushChunk` calls received and decoded at once (others wait for `--push-timeout-ms`).
    #[arg(long, env = "MANTM_INGEST_CONCURRENCY", default_value_t = 4)]
    pub ingest_concurrency: usize,
    /// `StreamChunks` calls open at once (one more is refused with RESOURCE_EXHAUSTED).
    #[arg(long, env = "MANTM_INGEST_STREAMS", default_value_t = 4)]
    pub ingest_streams: usize,
    /// Client connections open at once (one more is closed when accepted).
    #[arg(long, env = "MANTM_MAX_CONNECTIONS", default_value_t = 1024)]
    pub max_connections: usize,
    /// `WatchWeights` and `GetWeights` streams open at once.
    #[arg(long, env = "MANTM_MAX_WEIGHT_STREAMS", default_value_t = 256)]
    pub max_weight_streams: usize,
    /// A `PushChunk` must arrive whole and be answered within this once it is being received,
    /// milliseconds (DEADLINE_EXCEEDED otherwise); a `StreamChunks` call may wait this long for
    /// each next chunk.
    #[arg(long, env = "MANTM_PUSH_DEADLINE_MS", default_value_t = 60_000)]
    pub push_deadline_ms: u64,
    /// How long a push waits for room in a full queue before RESOURCE_EXHAUSTED, milliseconds.
    #[arg(long, env = "MANTM_PUSH_TIMEOUT_MS", default_value_t = 5000)]
    pub push_timeout_ms: u64,
    /// Trainer checkpoints every this many updates.
    #[arg(long, env = "MANTM_CHECKPOINT_EVERY", default_value_t = 5)]
    pub checkpoint_every: u64,
    /// Trainer checkpoints kept (`htp@<version>` works for these).
    #[arg(long, env = "MANTM_KEEP_CHECKPOINTS", default_value_t = 3)]
    pub keep_checkpoints: usize,
    /// Maps of the Evaluation service and of the in-training evaluation: files, folders,
    /// bundled ids, `bundled`, `proc:<seed>`, `proc-office:<seed>`.
    #[arg(long, env = "MANTM_EVAL_MAPS", num_args = 1.., value_delimiter = ',', default_values_t = ["bundled".to_string()])]
    pub eval_maps: Vec<String>,
    /// Greedy evaluation of the training policy every this many updates (0: never).
    #[arg(long, env = "MANTM_EVAL_EVERY", default_value_t = 5)]
    pub eval_every: u64,
    /// Episodes of that evaluation.
    #[arg(long, default_value_t = 4)]
    pub eval_episodes: u64,
    /// Their length, env steps.
    #[arg(long, default_value_t = 300)]
    pub eval_horizon: u32,
    /// Most episodes one Evaluate request may ask for (maps × episodes).
    #[arg(long, env = "MANTM_MAX_EVAL_EPISODES", default_value_t = 64)]
    pub max_eval_episodes: u32,
    /// Evaluate calls running at once (the others wait).
    #[arg(long, env = "MANTM_EVAL_CONCURRENCY", default_value_t = 2)]
    pub eval_concurrency: usize,
    /// Run name in the report.
    #[arg(long, default_value = "serve")]
    pub name: String,
    /// Seed of fresh weights and of minibatch order.
    #[arg(long, env = "MANTM_SEED", default_value_t = 0)]
    pub seed: u64,
}

/// Stops the server when the training thread ends, however it ends (an error, a panic): the
/// stop flag is set, so health goes NOT_SERVING and the process exits (non-zero on a failure).
struct StopOnExit {
    shared: Arc<Shared>,
    done: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for StopOnExit {
    fn drop(&mut self) {
        if std::thread::panicking() {
            tracing::error!("the training thread panicked; the learner stops");
        }
        self.shared.begin_stop();
        if let Some(done) = self.done.take() {
            let _ = done.send(());
        }
    }
}

/// Runs the server until SIGTERM or Ctrl-C.
pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    tokio::runtime::Builder::new_multi_thread().enable_all().build().context("starting the runtime")?.block_on(serve(args))
}

/// The trainer to start from, with its env-step count.
fn initial_trainer(args: &ServeArgs, config: TrainConfig) -> anyhow::Result<(Trainer, u64)> {
    let device = args.device.device();
    if !args.restart {
        if let Some((trainer, env_steps)) = Trainer::load_latest(&args.checkpoint_dir, &device)? {
            anyhow::ensure!(
                trainer.config == config,
                "{}: the checkpoint was trained with another config (give the same --config, or --restart)",
                args.checkpoint_dir.display()
            );
            tracing::info!(version = trainer.updates, env_steps, "resuming from checkpoint");
            return Ok((trainer, env_steps));
        }
    }
    if args.fresh {
        return Ok((Trainer::new(config, args.seed, &device)?, 0));
    }
    let on = device.clone().autodiff();
    let loaded = match &args.init {
        Some(path) => checkpoint::load(path, &on),
        // The shipped weights of the network the config names (`htp`, `ncm`, `ans-merge` or `maans`).
        None => mantm_htp::planner::shipped_model_of(config.network.architecture, &on),
    };
    let (model, network) = loaded.with_context(|| "initial weights (use --fresh for fresh ones)".to_string())?;
    let source = args.init.as_ref().map_or_else(|| format!("the shipped {} weights", config.network.architecture.name()), |p| p.display().to_string());
    anyhow::ensure!(network == config.network, "{source}: its network config differs from the training config");
    tracing::info!(weights = source, "starting from weights");
    Ok((Trainer::with_model(model, config, args.seed, &device), 0))
}

/// The credentials check, refusing weak tokens and, without `--insecure`, an open learner on
/// an address other hosts can reach.
fn credentials(args: &ServeArgs) -> anyhow::Result<RequireBearer> {
    // An empty variable (compose's `${MANTM_EVAL_TOKEN:-}`) is no token.
    fn token(t: &Option<String>) -> Option<&str> {
        t.as_deref().filter(|t| !t.is_empty())
    }
    let auth = RequireBearer::new(token(&args.auth_token), token(&args.eval_token))?;
    if let Some(t) = token(&args.dashboard_token) {
        mantm_proto::auth::check_token(t, "dashboard")?;
    }
    anyhow::ensure!(
        auth.is_required() || args.listen.ip().is_loopback() || args.insecure,
        "refusing to serve {} without a token: anyone who reaches it could push episodes and read weights. Give --auth-token (`openssl rand -hex 32`), listen on loopback, or pass --insecure",
        args.listen
    );
    if !auth.is_required() {
        tracing::warn!(listen = %args.listen, "serving without a token: every client may push episodes");
    }
    Ok(auth)
}

async fn serve(args: ServeArgs) -> anyhow::Result<()> {
    let auth = credentials(&args)?;
    anyhow::ensure!(args.episodes_per_update >= 1, "--episodes-per-update must be at least 1");
    anyhow::ensure!(args.queue_capacity >= 1, "--queue-capacity must be at least 1");
    let config = TrainConfig::load_with(args.config.as_deref(), args.replan)?;
    let (rules, network) = (config.episode_rules(), config.network.architecture);
    let plans = catalog::resolve_all(&args.eval_maps, &LoadOptions::default())?;
    let spaces: Vec<Arc<PlanSpace>> = plans.into_iter().map(|p| PlanSpace::new(p).map(Arc::new)).collect::<Result<_, _>>()?;
    let maps = Arc::new(MapCatalog::new(spaces)?);
    let (trainer, env_steps) = initial_trainer(&args, config)?;
    let (weights_tx, weights_rx) = tokio::sync::watch::channel(training::publish(&trainer, false)?);
    let (queue_tx, queue_rx) = tokio::sync::mpsc::channel(args.queue_capacity);
    let max_message_bytes = args.max_message_mib.max(1) << 20;
    let ingest = IngestSettings {
        max_policy_lag: args.max_policy_lag,
        push_timeout: Duration::from_millis(args.push_timeout_ms),
        queue_capacity: args.queue_capacity,
        max_message_bytes,
        queue_kib: args.queue_mib.max(1).saturating_mul(1024),
        message_deadline: Duration::from_millis(args.push_deadline_ms),
        max_weight_streams: args.max_weight_streams,
    };
    let shared = Arc::new(Shared::new(ingest, (args.checkpoint_dir.clone(), trainer.run), (rules, network), weights_rx, queue_tx));
    let metrics_handle = telemetry::install()?;
    metrics::gauge!("mantm_policy_version").set(trainer.updates as f64);
    tokio::spawn(telemetry::sample(shared.clone(), metrics_handle.clone()));
    let dashboard_auth = dashboard::DashboardAuth::new([args.auth_token.as_deref(), args.eval_token.as_deref(), args.dashboard_token.as_deref()]);
    let http = dashboard::start(args.metrics_listen, shared.clone(), metrics_handle, dashboard_auth, args.name.clone()).await?;

    let settings = TrainingSettings {
        episodes_per_update: args.episodes_per_update,
        checkpoint_every: args.checkpoint_every,
        keep_checkpoints: args.keep_checkpoints,
        eval_every: args.eval_every,
        eval_episodes: args.eval_episodes,
        eval_horizon: args.eval_horizon,
        run_dir: args.run_dir.clone(),
        info: RunInfo {
            name: args.name.clone(),
            mode: "learner server with remote actors".into(),
            seed: args.seed,
            plans: String::new(),
            agents: Vec::new(),
            horizon: args.eval_horizon,
            episodes_per_update: args.episodes_per_update as u64,
        },
    };
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let eval_spaces = maps.spaces();
    let thread_shared = shared.clone();
    let trainer_thread = std::thread::Builder::new().name("trainer".into()).spawn(move || {
        // Runs when the thread ends, by returning or by panicking: the server stops either way.
        let _stop = StopOnExit { shared: thread_shared.clone(), done: Some(done_tx) };
        let result = training::run(trainer, env_steps, queue_rx, thread_shared, weights_tx, settings, eval_spaces);
        if let Err(e) = &result {
            tracing::error!(error = format!("{e:#}"), "training stopped with an error");
        }
        result
    })?;

    let (health, health_service) = tonic_health::server::health_reporter();
    health.set_serving::<LearnerServer<LearnerApi>>().await;
    health.set_serving::<EvaluationServer<EvaluationApi>>().await;
    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(mantm_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(mantm_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()?;
    let learner = LearnerServer::new(LearnerApi::new(shared.clone()))
        .max_decoding_message_size(max_message_bytes)
        .max_encoding_message_size(max_message_bytes);
    let learner = limits::IngestLimit::new(
        learner,
        (args.ingest_concurrency, args.ingest_streams),
        Duration::from_millis(args.push_timeout_ms),
        Duration::from_millis(args.push_deadline_ms),
    );
    let evaluation = EvaluationServer::new(EvaluationApi::new(shared.clone(), maps, args.eval_concurrency, args.max_eval_episodes))
        .max_decoding_message_size(max_message_bytes);

    let mut builder = tonic::transport::Server::builder()
        // Streams one connection may open at once, and pings that find dead peers.
        .max_concurrent_streams(MAX_STREAMS_PER_CONNECTION)
        .http2_keepalive_interval(Some(KEEPALIVE_INTERVAL))
        .http2_keepalive_timeout(Some(KEEPALIVE_TIMEOUT));
    if let (Some(cert), Some(key)) = (&args.tls_cert, &args.tls_key) {
        let read = |p: &PathBuf| std::fs::read(p).with_context(|| format!("reading {}", p.display()));
        let identity = tonic::transport::Identity::from_pem(read(cert)?, read(key)?);
        builder = builder.tls_config(tonic::transport::ServerTlsConfig::new().identity(identity)).context("TLS config")?;
    }
    let listener = tokio::net::TcpListener::bind(args.listen).await.with_context(|| format!("binding {}", args.listen))?;
    let grpc = listener.local_addr()?;
    if let Some(path) = &args.address_file {
        bound::BoundAddresses { grpc, metrics: http }.write(path)?;
    }
    tracing::info!(grpc = %grpc, metrics = %http, dashboard = %format!("http://{http}/"), tls = args.tls_cert.is_some(), auth = auth.is_required(), eval_token = auth.has_evaluator(), "learner serving");

    let stop_shared = shared.clone();
    let (hard_tx, hard_rx) = tokio::sync::oneshot::channel::<()>();
    let shutdown = async move {
        tokio::select! {
            signal = stop_signal() => tracing::info!(%signal, "stopping"),
            _ = async { while !stop_shared.is_stopping() { tokio::time::sleep(Duration::from_millis(200)).await } } => {}
        }
        stop_shared.begin_stop();
        // Not ready for chunks from now on (the readiness probe checks this service) ...
        health.set_not_serving::<LearnerServer<LearnerApi>>().await;
        // The trainer may be mid-update with a full queue; it checks the stop flag after each item.
        let _ = stop_shared.queue().try_send(Work::Stop);
        let _ = done_rx.await;
        health.set_not_serving::<EvaluationServer<EvaluationApi>>().await;
        // The whole-server status that probes check ("").
        health.set_service_status("", tonic_health::ServingStatus::NotServing).await;
        // Give watchers a moment to take the final version.
        tokio::time::sleep(Duration::from_millis(300)).await;
        let _ = hard_tx.send(());
    };
    let server = builder
        .add_service(health_service)
        .add_service(InterceptedService::new(reflection_v1, auth.clone()))
        .add_service(InterceptedService::new(reflection_v1alpha, auth.clone()))
        .add_service(InterceptedService::new(learner, auth.clone()))
        .add_service(InterceptedService::new(evaluation, auth))
        .serve_with_incoming_shutdown(limits::limited_incoming(listener, args.max_connections), shutdown);
    // Graceful shutdown waits for open calls; a client that never reads its stream must not
    // hold the learner up for long.
    tokio::select! {
        r = server => r.context("gRPC server")?,
        _ = async { if hard_rx.await.is_ok() { tokio::time::sleep(HARD_STOP_AFTER).await } else { std::future::pending::<()>().await } } => {
            tracing::warn!("open calls did not end in time; closing them");
        }
    }
    match trainer_thread.join() {
        Ok(result) => result,
        Err(_) => anyhow::bail!("the training thread panicked"),
    }
}
