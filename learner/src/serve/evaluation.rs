//! The `mantm.v1.Evaluation` service: seeded episodes of a baseline planner, the shipped HTP
//! (`htp`) or learned baselines (`ncm`, `ans-merge`, `maans`), the learner's current network
//! (`htp@latest`), a kept checkpoint (`htp@<version>`), or the untrained networks (`htp:fresh`,
//! `ncm:fresh`, `ans-merge:fresh`, `maans:fresh`) on named maps, answered with every episode's metrics and their summary
//! (`EvaluateStream`: one message per finished episode, then the whole answer). Requests are
//! checked before anything runs (agents, map names, an episode cap), and at most `concurrency`
//! evaluations run at once; the rest wait their turn.
//!
//! The cap holds however clients behave: the slot is taken before any weights are read, and
//! it is held by the blocking work itself, so a cancelled call keeps its slot until that work
//! has stopped (it starts no further episodes once the caller has gone). Progress messages of
//! `EvaluateStream` are never waited for: the channel has room for all of them, so a client
//! that does not read cannot stall the shared worker pool that training evaluates on too.

use super::state::Shared;
use burn::tensor::Device;
use mantm_common::episodes::{EpisodeOutcome, EpisodeSpec, Summary, run_episodes};
use mantm_htp::registry::{FRESH, LearnedWeights, NamedPolicy, SHIPPED_LEARNED, learned_name, policy_on};
use mantm_htp::{ActionMode, Htp, HtpPlanner, checkpoint};
use mantm_common::planners::{Explorer, PLANNER_NAMES, Replan};
use mantm_common::episodes::EpisodesError;
use mantm_common::policy::ActionPolicy;
use mantm_common::sim::{EnvConfig, PlanSpace};
use mantm_proto::v1;
use mantm_proto::v1::evaluation_server::Evaluation;
use mantm_proto::EpisodeRecord;
use std::collections::BTreeMap;
use std::sync::Arc;
use tonic::{Request, Response, Status};

/// Longest episode a request may ask for, env steps.
pub const MAX_EVAL_HORIZON_STEPS: u32 = 2000;

/// The maps evaluations run on, by name.
pub struct MapCatalog {
    spaces: BTreeMap<String, Arc<PlanSpace>>,
}

impl MapCatalog {
    /// A catalog of prepared plans (names must be unique).
    pub fn new(spaces: Vec<Arc<PlanSpace>>) -> anyhow::Result<Self> {
        let mut by_name = BTreeMap::new();
        for s in spaces {
            let name = s.plan().name().to_string();
            anyhow::ensure!(by_name.insert(name.clone(), s).is_none(), "two evaluation maps are named `{name}`");
        }
        Ok(Self { spaces: by_name })
    }

    /// Every plan, sorted by name.
    pub fn spaces(&self) -> Vec<Arc<PlanSpace>> {
        self.spaces.values().cloned().collect()
    }
}

/// The planner name of the learner's current weights. `htp` means the shipped weights here as
/// on the command line; `htp@<version>` a kept checkpoint.
pub const LATEST: &str = "htp@latest";

/// Which policy an evaluation runs.
enum Choice {
    Baseline(String),
    Htp(Box<Htp>),
}

/// The Evaluation service.
#[derive(Clone)]
pub struct EvaluationApi {
    shared: Arc<Shared>,
    maps: Arc<MapCatalog>,
    permits: Arc<tokio::sync::Semaphore>,
    max_episodes: u32,
}

impl EvaluationApi {
    /// The service over `maps`, capping each request at `max_episodes` episodes.
    pub fn new(shared: Arc<Shared>, maps: Arc<MapCatalog>, concurrency: usize, max_episodes: u32) -> Self {
        Self { shared, maps, permits: Arc::new(tokio::sync::Semaphore::new(concurrency.max(1))), max_episodes }
    }

    async fn choose(&self, name: &str) -> Result<Choice, Status> {
        if PLANNER_NAMES.contains(&name) {
            return Ok(Choice::Baseline(name.to_string()));
        }
        let learned = learned_name(name);
        if let Some((architecture, LearnedWeights::Fresh)) = learned {
            return Ok(Choice::Htp(Box::new(mantm_htp::planner::fresh_model_of(architecture).actor.clone())));
        }
        let bytes = if name == LATEST {
            self.shared.weights().bytes.to_vec()
        } else if let Some((architecture, LearnedWeights::Shipped)) = learned {
            mantm_htp::planner::shipped_weights_of(architecture).map_err(|e| Status::internal(e.to_string()))?.1
        } else {
            // A client names no files here (`NAME:PATH` is unknown to the service).
            let version: u64 = name
                .strip_prefix("htp@")
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| Status::not_found(format!("unknown planner `{name}`: ListPlanners lists the names")))?;
            let (dir, run) = (self.shared.checkpoint_dir.clone(), self.shared.run);
            tokio::task::spawn_blocking(move || super::learner_api::kept_weights(&dir, run, version))
                .await
                .map_err(|e| Status::internal(e.to_string()))??
        };
        let (model, _) = checkpoint::from_bytes(std::path::Path::new(name), bytes, &Device::flex()).map_err(|e| Status::internal(e.to_string()))?;
        Ok(Choice::Htp(Box::new(model.actor)))
    }
}

fn policy_of(choice: &Choice, replan: Replan, seed: u64) -> Result<Box<dyn ActionPolicy + Send>, EpisodesError> {
    match choice {
        Choice::Baseline(name) => policy_on(&NamedPolicy { name, device: &Device::flex(), replan }, seed).map_err(|e| EpisodesError::Policy(Box::new(e))),
        Choice::Htp(actor) => Ok(Box::new(Explorer::with_replan(Box::new(HtpPlanner::new(actor.as_ref().clone(), Device::flex(), ActionMode::EVALUATION)), replan))),
    }
}

/// A checked request, ready to run, holding its evaluation slot.
struct Job {
    request: v1::EvaluateRequest,
    spaces: Vec<Arc<PlanSpace>>,
    choice: Choice,
    replan: Replan,
    slot: tokio::sync::OwnedSemaphorePermit,
}

/// Sets its flag when dropped: the call that ran the evaluation has gone (or finished).
struct CancelOnDrop(Arc<std::sync::atomic::AtomicBool>);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

/// Decrements `gauge` when dropped, however the work it counts ends.
fn scopeguard_decrement(gauge: metrics::Gauge) -> impl Drop {
    struct Decrement(metrics::Gauge);
    impl Drop for Decrement {
        fn drop(&mut self) {
            self.0.decrement(1.0);
        }
    }
    Decrement(gauge)
}

/// The episode error of an evaluation whose caller went away.
#[derive(Debug, thiserror::Error)]
#[error("the caller cancelled the evaluation")]
struct Cancelled;

impl EvaluationApi {
    /// Checks a request and loads what it runs, before anything is spent on it.
    async fn prepare(&self, r: v1::EvaluateRequest) -> Result<Job, Status> {
        let max_agents = mantm_htp::observation::MAX_AGENTS as u32;
        if r.agents == 0 || r.agents > max_agents {
            return Err(Status::invalid_argument(format!("agents must be 1..={max_agents}, got {}", r.agents)));
        }
        if r.episodes == 0 {
            return Err(Status::invalid_argument("episodes must be at least 1"));
        }
        if r.maps.is_empty() {
            return Err(Status::invalid_argument("maps is empty: ListMaps lists the names"));
        }
        if r.horizon > MAX_EVAL_HORIZON_STEPS {
            return Err(Status::invalid_argument(format!("horizon must be at most {MAX_EVAL_HORIZON_STEPS} env steps (0: per map), got {}", r.horizon)));
        }
        let replan = if r.replan.is_empty() { Replan::default() } else { r.replan.parse().map_err(Status::invalid_argument)? };
        let total = u64::from(r.episodes) * r.maps.len() as u64;
        if total > u64::from(self.max_episodes) {
            return Err(Status::invalid_argument(format!(
                "the request asks for {total} episodes ({} maps × {}); at most {} per request",
                r.maps.len(),
                r.episodes,
                self.max_episodes
            )));
        }
        let mut spaces = Vec::with_capacity(r.maps.len());
        for name in &r.maps {
            let space = self.maps.spaces.get(name).ok_or_else(|| Status::not_found(format!("unknown map `{name}`: ListMaps lists the names")))?;
            spaces.push(space.clone());
        }
        // The slot comes before any checkpoint is read.
        let slot = self.permits.clone().acquire_owned().await.map_err(|_| Status::unavailable("the learner is shutting down"))?;
        let choice = self.choose(&r.planner).await?;
        Ok(Job { request: r, spaces, choice, replan, slot })
    }

    /// Runs a checked request when a slot is free; `on_done` sees each episode as it ends.
    async fn execute(&self, job: Job, on_done: impl Fn(&EpisodeOutcome) + Send + Sync + 'static) -> Result<v1::EvaluateResponse, Status> {
        let Job { request: r, spaces, choice, replan, slot } = job;
        let specs: Vec<EpisodeSpec> = (0..spaces.len())
            .flat_map(|plan| (0..u64::from(r.episodes)).map(move |k| EpisodeSpec { plan, seed: r.seed.wrapping_add(k) }))
            .collect();
        let base = EnvConfig { n_agents: r.agents as usize, ..EnvConfig::default() };
        let horizon = (r.horizon > 0).then_some(r.horizon);
        let started = std::time::Instant::now();
        let cancelled = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let _cancel_on_drop = CancelOnDrop(cancelled.clone());
        let outcomes = tokio::task::spawn_blocking(move || {
            // The slot is given back when this work ends, not when the caller goes.
            let _slot = slot;
            let running = metrics::gauge!("mantm_evaluations_running");
            running.increment(1.0);
            let _running = scopeguard_decrement(running);
            let make = |seed| {
                if cancelled.load(std::sync::atomic::Ordering::Relaxed) {
                    return Err(EpisodesError::Policy(Box::new(Cancelled)));
                }
                policy_of(&choice, replan, seed)
            };
            run_episodes(&spaces, &specs, &make, base, horizon, &on_done)
        })
        .await
            .map_err(|e| Status::internal(format!("evaluation task: {e}")))?
            .map_err(|e| Status::internal(format!("evaluation failed: {e}")))?;
        metrics::counter!("mantm_evaluations_total", "planner" => planner_label(&r.planner)).increment(1);
        metrics::histogram!("mantm_evaluation_seconds").record(started.elapsed().as_secs_f64());
        tracing::info!(planner = r.planner, maps = r.maps.len(), episodes = outcomes.len(), secs = started.elapsed().as_secs_f64(), "evaluation done");
        let summary = Summary::of(&outcomes);
        let result = super::board::ServiceResult { summary, episodes: outcomes.len(), t_s: self.shared.board.uptime_s() };
        self.shared.board.service_result(planner_label(&r.planner), r.agents, result);
        Ok(v1::EvaluateResponse {
            planner: r.planner,
            agents: r.agents,
            horizon: outcomes.iter().map(|o| o.horizon).max().unwrap_or(0),
            episodes: outcomes.iter().map(episode_result).collect(),
            summary: Some(v1::Summary {
                steps: Some(summary.steps.into()),
                coverage: Some(summary.coverage.into()),
                mutual_overlap: Some(summary.mutual_overlap.into()),
            }),
            replan: replan.to_string(),
        })
    }
}

fn episode_result(o: &EpisodeOutcome) -> v1::EpisodeResult {
    v1::EpisodeResult::from(&EpisodeRecord { map: o.map.clone(), seed: o.seed, metrics: o.metrics })
}

type ProgressStream = std::pin::Pin<Box<dyn tokio_stream::Stream<Item = Result<v1::EvaluateProgress, Status>> + Send>>;

#[tonic::async_trait]
impl Evaluation for EvaluationApi {
    async fn evaluate(&self, request: Request<v1::EvaluateRequest>) -> Result<Response<v1::EvaluateResponse>, Status> {
        let job = self.prepare(request.into_inner()).await?;
        self.execute(job, |_| {}).await.map(Response::new)
    }

    type EvaluateStreamStream = ProgressStream;

    async fn evaluate_stream(&self, request: Request<v1::EvaluateRequest>) -> Result<Response<Self::EvaluateStreamStream>, Status> {
        let job = self.prepare(request.into_inner()).await?;
        let total = job.request.episodes * job.request.maps.len() as u32;
        // Room for every progress message and the result, so sending never waits.
        let (tx, rx) = tokio::sync::mpsc::channel(total as usize + 1);
        let api = self.clone();
        tokio::spawn(async move {
            let done = Arc::new(std::sync::atomic::AtomicU32::new(0));
            let progress = tx.clone();
            let on_done = move |o: &EpisodeOutcome| {
                let done = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                // Never blocks a worker: there is room for all. A client that went away only
                // stops getting progress.
                let _ = progress.try_send(Ok(v1::EvaluateProgress { done, total, episode: Some(episode_result(o)), result: None }));
            };
            let last = tokio::select! {
                r = api.execute(job, on_done) => r.map(|result| v1::EvaluateProgress { done: total, total, episode: None, result: Some(result) }),
                // The client went away: dropping the evaluation stops it starting episodes.
                () = tx.closed() => return,
            };
            let _ = tx.send(last).await;
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn list_maps(&self, _request: Request<v1::ListMapsRequest>) -> Result<Response<v1::ListMapsResponse>, Status> {
        let maps = self
            .maps
            .spaces
            .values()
            .map(|s| {
                let (width_m, height_m) = s.plan().size_m();
                v1::MapInfo { name: s.plan().name().to_string(), free_area_m2: s.plan().free_area_m2(), width_m, height_m }
            })
            .collect();
        Ok(Response::new(v1::ListMapsResponse { maps }))
    }

    async fn list_planners(&self, _request: Request<v1::ListPlannersRequest>) -> Result<Response<v1::ListPlannersResponse>, Status> {
        let mut planners: Vec<String> = PLANNER_NAMES.iter().map(|s| s.to_string()).collect();
        planners.extend(SHIPPED_LEARNED.iter().map(|s| s.to_string()));
        planners.push(LATEST.into());
        planners.extend(SHIPPED_LEARNED.iter().map(|s| format!("{s}:{FRESH}")));
        planners.extend(crate::mappo::checkpoint::kept_versions(&self.shared.checkpoint_dir, self.shared.run).into_iter().map(|v| format!("htp@{v}")));
        Ok(Response::new(v1::ListPlannersResponse { planners }))
    }
}

/// A bounded label for the planner metric (versions folded into one).
fn planner_label(name: &str) -> String {
    if name.starts_with("htp@") && name != LATEST { "htp@version".to_string() } else { name.to_string() }
}
