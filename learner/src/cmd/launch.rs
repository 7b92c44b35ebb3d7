//! `mantm train` without `--local`: one learner (`mantm serve`) and `--actors` actor processes
//! (`mantm-actor`) on loopback, a progress bar fed by the learner's `Status`, and a clean stop
//! when the time or update budget is spent or on Ctrl-C or SIGTERM (to the launcher alone, as a
//! job scheduler sends it): SIGTERM to the learner (it finishes its update, checkpoints and
//! writes `runs/<name>/`), then to the actors, so none is left running without the launcher.

use super::train_args::TrainArgs;
use crate::serve::bound::BoundAddresses;
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use mantm_proto::auth::BearerToken;
use mantm_proto::stop_signal::{StopSignal, stop_signal};
use mantm_proto::v1;
use mantm_proto::v1::learner_client::LearnerClient;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long the learner may take to start answering.
const START_TIMEOUT: Duration = Duration::from_secs(120);
/// How long the learner may take to finish its update and checkpoint after SIGTERM, at least
/// (it first trains on every queued episode: [`stop_timeout`]).
const STOP_TIMEOUT: Duration = Duration::from_secs(180);
/// Updates' worth of episodes the learner's queue holds: enough that the next update is always
/// ready, few enough that a queued episode is trained on within a few versions of the policy
/// that acted and the drain on stop is short.
const QUEUED_UPDATES: u64 = 2;

/// Time for the learner to drain and stop: twice the updates its queue holds at the observed
/// seconds per update, and never less than [`STOP_TIMEOUT`].
fn stop_timeout(last: &v1::StatusResponse, episodes_per_update: u64, run_secs: f64) -> Duration {
    let secs_per_update = run_secs / last.updates.max(1) as f64;
    let updates_left = u64::from(last.queue_depth).div_ceil(episodes_per_update.max(1)) + 2;
    STOP_TIMEOUT.max(Duration::from_secs_f64(2.0 * updates_left as f64 * secs_per_update))
}

/// The sibling binary `name` of this executable.
fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let path = exe.with_file_name(name);
    anyhow::ensure!(path.exists(), "{} not found next to {} (build it: cargo build --release -p mantm-actor)", path.display(), exe.display());
    Ok(path)
}

fn log_file(path: &Path) -> anyhow::Result<Stdio> {
    let f = std::fs::OpenOptions::new().create(true).append(true).open(path).with_context(|| format!("opening {}", path.display()))?;
    Ok(Stdio::from(f))
}

/// A token for this run only, 128 bits from the OS's random source: the processes talk over
/// loopback, but other local users must not push into the learner.
fn run_token() -> anyhow::Result<String> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes).map_err(|e| anyhow::anyhow!("the OS random source: {e}"))?;
    Ok(mantm_proto::auth::hex(&bytes))
}

/// Writes `text` to `path`, readable and writable by this user only.
fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new().create_new(true).write(true).mode(0o600).open(path).with_context(|| format!("creating {}", path.display()))?;
    f.write_all(text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

fn terminate(child: &Child) {
    if let Ok(pid) = i32::try_from(child.id()) {
        let _ = kill(Pid::from_raw(pid), Signal::SIGTERM);
    }
}

/// Waits up to `timeout` for `child` to exit; kills it after that.
fn reap(child: &mut Child, timeout: Duration, what: &str) -> Option<std::process::ExitStatus> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    tracing::warn!(what, "did not stop in time; killing it");
    let _ = child.kill();
    child.wait().ok()
}

/// Runs the learner and actors until the budget is spent.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.teacher.is_none(), "--teacher (behaviour cloning) runs only with --local");
    anyhow::ensure!(args.actors >= 1 && args.envs_per_actor >= 1, "--actors and --envs-per-actor must be at least 1");
    let dir = args.runs_dir.join(&args.name);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let maps = args.plan_names();
    let token = run_token()?;
    // Port 0: the OS picks free ports as the learner binds them, and it writes them to this file.
    let metrics = args.dashboard_listen.map_or_else(|| "127.0.0.1:0".to_string(), |a| a.to_string());
    let address_file = dir.join("learner.addr");
    match std::fs::remove_file(&address_file) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e).with_context(|| format!("removing {}", address_file.display())),
        _ => {}
    }
    let mut serve = Command::new(std::env::current_exe()?);
    serve
        .arg("serve")
        .args(["--listen", "127.0.0.1:0", "--metrics-listen", &metrics, "--name", &args.name])
        .arg("--address-file")
        .arg(&address_file)
        .arg("--checkpoint-dir")
        .arg(dir.join("checkpoints"))
        .arg("--run-dir")
        .arg(&dir)
        .args(["--episodes-per-update", &args.episodes_per_update.to_string()])
        .args(["--queue-capacity", &(QUEUED_UPDATES * args.episodes_per_update).max(4).to_string()])
        .args(["--eval-every", &args.eval_every.to_string(), "--eval-episodes", &args.eval_episodes.to_string()])
        .args(["--eval-horizon", &(if args.horizon == 0 { 300 } else { args.horizon }).to_string()])
        .args(["--keep-checkpoints", &args.keep_checkpoints.to_string(), "--seed", &args.seed.to_string()])
        .args(["--device", args.device.backend.name()])
        .arg("--eval-maps")
        .args(&maps)
        .env("MANTM_AUTH_TOKEN", &token);
    if let Some(c) = &args.config {
        serve.arg("--config").arg(c);
    }
    if let Some(r) = args.replan {
        serve.args(["--replan", r.name()]);
    }
    match &args.init {
        Some(p) => serve.arg("--init").arg(p),
        None => serve.arg("--fresh"),
    };
    if args.fresh {
        serve.arg("--restart");
    }
    let learner_log = dir.join("learner.log");
    let mut learner = serve.stdout(log_file(&learner_log)?).stderr(log_file(&learner_log)?).spawn().context("starting the learner")?;
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    // One wait for the stop signals from here to the end, so a stop while the learner starts
    // ends it too.
    let mut stop = std::pin::pin!(stop_signal());
    let ready = runtime.block_on(async {
        tokio::select! {
            ready = wait_ready(&address_file, &token, &mut learner) => ready,
            signal = &mut stop => Err(anyhow::anyhow!("stopped by {signal}")),
        }
    });
    let (client, bound) = match ready {
        Ok(ready) => ready,
        Err(e) => {
            let _ = learner.kill();
            return Err(e.context(format!("the learner did not start; see {}", learner_log.display())));
        }
    };
    let url = format!("http://{}", bound.grpc);
    let metrics = bound.metrics;
    let actor_exe = sibling("mantm-actor")?;
    let agents: Vec<String> = args.agents.iter().map(usize::to_string).collect();
    let mut actors = Vec::new();
    for i in 0..args.actors {
        let log = dir.join(format!("actor-{i}.log"));
        let mut cmd = Command::new(&actor_exe);
        // Actors stay on the CPU whatever the learner's device: their decisions are batch-1.
        cmd.args(["--learner", &url, "--actor-id", &format!("{}-actor-{i}", args.name), "--device", "flex"])
            .args(["--envs", &args.envs_per_actor.to_string(), "--agents", &agents.join(",")])
            .args(["--seed", &(args.seed.wrapping_mul(7919).wrapping_add(i as u64 + 1)).to_string()])
            .arg("--maps")
            .arg(maps.join(","))
            .env("MANTM_AUTH_TOKEN", &token);
        if args.horizon > 0 {
            cmd.args(["--horizon", &args.horizon.to_string()]);
        }
        actors.push(cmd.stdout(log_file(&log)?).stderr(log_file(&log)?).spawn().context("starting an actor")?);
    }
    // The dashboard opens with the run's token once (it then lives in a cookie); the file is
    // readable by this user only, like the token it holds.
    let dashboard = format!("http://{metrics}/?token={token}");
    write_private(&dir.join("dashboard.url"), &format!("{dashboard}\n"))?;
    tracing::info!(learner = url, actors = args.actors, run = %dir.display(), dashboard, "training started");
    let started = Instant::now();
    let outcome = runtime.block_on(watch(args, client, &mut learner, stop));
    terminate(&learner);
    let timeout = outcome.as_ref().map_or(STOP_TIMEOUT, |last| stop_timeout(last, args.episodes_per_update, started.elapsed().as_secs_f64()));
    let learner_status = reap(&mut learner, timeout, "learner");
    for a in &actors {
        terminate(a);
    }
    for a in &mut actors {
        reap(a, Duration::from_secs(10), "actor");
    }
    let last = outcome?;
    anyhow::ensure!(learner_status.is_some_and(|s| s.success()), "the learner exited with {learner_status:?}; see {}", learner_log.display());
    println!(
        "trained to policy version {} ({} transitions, {} env steps from {} actors) → {}",
        last.policy_version,
        last.accepted_transitions,
        last.env_steps,
        args.actors,
        dir.display()
    );
    Ok(())
}

type Client = LearnerClient<tonic::service::interceptor::InterceptedService<tonic::transport::Channel, BearerToken>>;

/// Waits until the learner has written its bound ports to `address_file` and answers `Status`.
async fn wait_ready(address_file: &Path, token: &str, learner: &mut Child) -> anyhow::Result<(Client, BoundAddresses)> {
    let start = Instant::now();
    let interceptor = BearerToken::new(Some(token)).map_err(|e| anyhow::anyhow!("{}", e.message()))?;
    loop {
        if let Some(status) = learner.try_wait()? {
            anyhow::bail!("the learner exited with {status}");
        }
        if let Some(bound) = BoundAddresses::read(address_file)? {
            if let Ok(channel) = tonic::transport::Endpoint::from_shared(format!("http://{}", bound.grpc))?.connect().await {
                let mut client = LearnerClient::with_interceptor(channel, interceptor.clone());
                if client.status(v1::StatusRequest {}).await.is_ok() {
                    return Ok((client, bound));
                }
            }
        }
        anyhow::ensure!(start.elapsed() < START_TIMEOUT, "the learner did not answer in {} s", START_TIMEOUT.as_secs());
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

/// Shows progress until the budget is spent, Ctrl-C or SIGTERM, or the learner exits; returns the
/// last status.
async fn watch(args: &TrainArgs, mut client: Client, learner: &mut Child, mut stop: Pin<&mut impl Future<Output = StopSignal>>) -> anyhow::Result<v1::StatusResponse> {
    let budget = Duration::from_secs_f64(args.minutes * 60.0);
    let start = Instant::now();
    let bar = ProgressBar::new(budget.as_secs()).with_style(
        ProgressStyle::with_template("{bar:30} {elapsed}/{len}s {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut last = v1::StatusResponse::default();
    loop {
        tokio::select! {
            signal = &mut stop => {
                tracing::info!(%signal, "stopping the learner and actors");
                break;
            }
            _ = tokio::time::sleep(Duration::from_secs(1)) => {}
        }
        if let Some(status) = learner.try_wait()? {
            bar.finish_and_clear();
            // Stopped from outside (a SIGTERM to the learner alone): it trained on everything it
            // accepted and checkpointed, so the run ends as if its budget were spent.
            anyhow::ensure!(status.success(), "the learner exited early with {status}");
            tracing::warn!("the learner stopped by itself; stopping the actors");
            break;
        }
        if let Ok(s) = client.status(v1::StatusRequest {}).await {
            last = s.into_inner();
        }
        let secs = start.elapsed().as_secs_f64();
        bar.set_position(start.elapsed().as_secs().min(budget.as_secs()));
        bar.set_message(format!(
            "version {} · {:.0} env steps/s · {} actors · queue {}",
            last.policy_version,
            last.env_steps as f64 / secs.max(1e-3),
            last.connected_actors,
            last.queue_depth
        ));
        if start.elapsed() >= budget || args.max_updates.is_some_and(|m| last.updates >= m) {
            bar.finish_and_clear();
            crate::training::warn_if_budget_cut(budget, last.updates, args.max_updates);
            break;
        }
    }
    bar.finish_and_clear();
    Ok(last)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stop_timeout_covers_the_drain_of_the_queue() {
        let status = |updates, queue_depth| v1::StatusResponse { updates, queue_depth, ..Default::default() };
        // 10 updates in 300 s: 30 s each; 8 queued episodes at 4 per update → 4 updates to go.
        assert_eq!(stop_timeout(&status(10, 8), 4, 300.0), Duration::from_secs(240));
        assert_eq!(stop_timeout(&status(100, 0), 4, 300.0), STOP_TIMEOUT, "never below the floor");
        assert_eq!(stop_timeout(&status(0, 0), 4, 10.0), STOP_TIMEOUT);
    }
}
