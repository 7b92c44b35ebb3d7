//! Faults with real processes on loopback: an actor killed with SIGKILL and started again picks
//! up its sequence; a learner killed with SIGKILL leaves a whole checkpoint behind, and the
//! actor that kept running reconnects by itself to the restarted learner, which resumed. A
//! learner stopped with SIGTERM trains on every episode it accepted; a `--restart` beside an
//! older run's checkpoints resumes its own; an unwritable run folder and a dead training
//! thread are survived or reported.

use mantm_proto::v1;
use mantm_proto::v1::learner_client::LearnerClient;
use mantm_tests::{Learner, binary, synthetic_chunk};
use nix::sys::signal::Signal;
use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(180);

/// The version in a checkpoint folder name (`ckpt-<version>-r<run>`).
fn version_of(name: &str) -> u64 {
    name.trim().trim_start_matches("ckpt-").split('-').next().and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("checkpoint name {name}"))
}

fn actor(url: &str, log: &Path) -> Child {
    let file = std::fs::OpenOptions::new().create(true).append(true).open(log).expect("log");
    let err = file.try_clone().expect("log");
    Command::new(binary("mantm-actor"))
        .args(["--learner", url, "--actor-id", "faulty", "--envs", "1", "--agents", "2", "--horizon", "40", "--maps", "61b1d655", "--max-backoff-s", "1"])
        .stdout(file)
        .stderr(err)
        .spawn()
        .expect("start actor")
}

async fn status(channel: &tonic::transport::Channel) -> v1::StatusResponse {
    LearnerClient::new(channel.clone()).status(v1::StatusRequest {}).await.expect("status").into_inner()
}

/// Polls the learner until `done` holds for its status.
async fn until(channel: &tonic::transport::Channel, what: &str, log: &Path, done: impl Fn(&v1::StatusResponse) -> bool) -> v1::StatusResponse {
    let start = Instant::now();
    loop {
        let s = status(channel).await;
        if done(&s) {
            return s;
        }
        assert!(start.elapsed() < WAIT, "{what}: still {s:?}\nactor log:\n{}", std::fs::read_to_string(log).unwrap_or_default());
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// A learner started in `dir` with `flags`, once healthy, and one actor training it (its log
/// in `dir/actor.log`).
async fn learner_with_actor(dir: &Path, flags: &[&str]) -> (Learner, tonic::transport::Channel, std::path::PathBuf, Child) {
    let mut learner = Learner::start(dir, flags);
    let channel = learner.wait_healthy(WAIT).await;
    let log = dir.join("actor.log");
    let a = actor(&learner.url(), &log);
    (learner, channel, log, a)
}

fn kill(child: &mut Child) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), Signal::SIGKILL).expect("kill");
    child.wait().expect("reap");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_actors_and_learners_recover_without_losing_their_place() {
    let dir = tempfile::tempdir().expect("tempdir");
    let flags = ["--fresh", "--eval-every", "0", "--episodes-per-update", "2", "--checkpoint-every", "1"];
    let (mut learner, channel, log, mut a) = learner_with_actor(dir.path(), &flags).await;
    until(&channel, "first chunks", &log, |s| s.accepted_chunks >= 2).await;
    kill(&mut a);
    let after_kill = status(&channel).await;
    let mut a = actor(&learner.url(), &log);
    until(&channel, "chunks from the restarted actor", &log, |s| s.accepted_chunks >= after_kill.accepted_chunks + 2 && s.updates >= 2).await;
    let text = std::fs::read_to_string(&log).expect("log");
    let resumed_at: Vec<u64> = text
        .lines()
        .filter(|l| l.contains("registered with the learner"))
        .filter_map(|l| l.split("next_sequence=").nth(1)?.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok())
        .collect();
    assert_eq!(resumed_at.len(), 2, "{text}");
    assert!(resumed_at[1] >= after_kill.accepted_chunks, "the second actor continues the sequence: {resumed_at:?}");
    assert_eq!(status(&channel).await.duplicate_chunks, 0);

    learner.signal(Signal::SIGKILL);
    learner.wait_exit(Duration::from_secs(10)).expect("killed");
    let root = dir.path().join("checkpoints");
    let latest = std::fs::read_to_string(root.join("latest")).expect("a latest checkpoint");
    for f in ["model.bpk", "optim-actor.bpk", "optim-critic.bpk", "state.json"] {
        assert!(root.join(latest.trim()).join(f).is_file(), "{latest}: {f} missing after SIGKILL");
    }
    let kept: u64 = version_of(&latest);

    let mut second = Learner::start_on(dir.path(), learner.port, learner.metrics_port, &flags);
    let channel = second.wait_healthy(WAIT).await;
    let s = status(&channel).await;
    assert!(s.policy_version >= kept, "resumed from checkpoint {kept}, at {}", s.policy_version);
    assert!(second.log_text().contains("resuming from checkpoint"), "{}", second.log_text());
    let resumed = s.policy_version;
    until(&channel, "the running actor reconnects and training goes on", &log, |s| s.accepted_chunks >= 2 && s.policy_version > resumed).await;
    let text = std::fs::read_to_string(&log).expect("log");
    assert!(text.contains("learner connection lost") || text.contains("learner not reachable"), "{text}");

    // Kill the learner again at moments spread over its update/checkpoint cycle: the latest
    // checkpoint is whole every time and the resumed version never goes back.
    let mut current = second;
    let mut kept_before = kept;
    for cycle in 0..3u64 {
        let channel = current.wait_healthy(WAIT).await;
        let seen = status(&channel).await.policy_version;
        until(&channel, "progress before the next kill", &log, |s| s.policy_version > seen).await;
        tokio::time::sleep(Duration::from_millis(5 + 61 * cycle)).await;
        current.signal(Signal::SIGKILL);
        current.wait_exit(Duration::from_secs(10)).expect("killed");
        let latest = std::fs::read_to_string(root.join("latest")).expect("latest");
        for f in ["model.bpk", "optim-actor.bpk", "optim-critic.bpk", "state.json"] {
            assert!(root.join(latest.trim()).join(f).is_file(), "cycle {cycle}: {latest}: {f} missing");
        }
        let kept: u64 = version_of(&latest);
        assert!(kept >= kept_before, "cycle {cycle}: checkpoint went back from {kept_before} to {kept}");
        kept_before = kept;
        current = Learner::start_on(dir.path(), learner.port, learner.metrics_port, &flags);
        let channel = current.wait_healthy(WAIT).await;
        assert!(status(&channel).await.policy_version >= kept, "cycle {cycle}: resumed below {kept}");
    }
    kill(&mut a);
}

/// A run folder that cannot be written (here its parent is a file, so every write fails as on
/// a full or read-only disk) is logged and counted; training, checkpoints and a clean stop go on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_folder_that_cannot_be_written_does_not_stop_training() {
    let dir = tempfile::tempdir().expect("tempdir");
    let blocker = dir.path().join("not-a-folder");
    std::fs::write(&blocker, b"a file where the run folder's parent should be").expect("write");
    let run_dir = blocker.join("run");
    let run_dir = run_dir.to_str().expect("utf-8 path");
    let flags = ["--fresh", "--eval-every", "0", "--episodes-per-update", "2", "--checkpoint-every", "1", "--run-dir", run_dir];
    let (mut learner, channel, log, mut a) = learner_with_actor(dir.path(), &flags).await;
    until(&channel, "updates while every run-folder write fails", &log, |s| s.updates >= 2).await;
    kill(&mut a);
    let failures: f64 = learner
        .metrics()
        .lines()
        .find(|l| l.starts_with("mantm_run_folder_failures_total"))
        .and_then(|l| l.split_whitespace().last()?.parse().ok())
        .unwrap_or(0.0);
    assert!(failures >= 2.0, "config, CSV and row writes are counted as failures: {failures}\n{}", learner.log_text());
    assert!(dir.path().join("checkpoints").join("latest").is_file(), "checkpoints are written as before");
    learner.signal(Signal::SIGTERM);
    let exit = learner.wait_exit(Duration::from_secs(60)).expect("stops on SIGTERM");
    assert!(exit.success(), "a clean stop despite the run folder: {exit}\n{}", learner.log_text());
    assert!(learner.log_text().contains("not written; training goes on"), "{}", learner.log_text());
}

/// A training thread that dies (a panic injected after update 1 through a switch that only
/// debug builds read) stops the learner: health is no longer SERVING, and the process exits
/// non-zero instead of serving on with nobody training.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dead_training_thread_stops_the_learner_with_a_failure() {
    let dir = tempfile::tempdir().expect("tempdir");
    let flags = ["--fresh", "--eval-every", "0", "--episodes-per-update", "2"];
    let env = [("MANTM_TEST_PANIC_AFTER_UPDATE", "1")];
    let mut learner = Learner::start_with_env(dir.path(), 0, 0, &flags, &env);
    let channel = learner.wait_healthy(WAIT).await;
    let log = dir.path().join("actor.log");
    let mut a = actor(&learner.url(), &log);
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let start = Instant::now();
    let exit = loop {
        if let Some(exit) = learner.wait_exit(Duration::from_millis(200)) {
            break exit;
        }
        assert!(start.elapsed() < WAIT, "the learner still runs:\n{}", learner.log_text());
    };
    kill(&mut a);
    assert!(!exit.success(), "a dead trainer is a failure: {exit}\n{}", learner.log_text());
    let text = learner.log_text();
    assert!(text.contains("the training thread panicked"), "{text}");
    let after = health.check(tonic_health::pb::HealthCheckRequest { service: String::new() }).await;
    assert!(
        after.map_or(true, |r| r.into_inner().status != tonic_health::pb::health_check_response::ServingStatus::Serving as i32),
        "no SERVING after the trainer died"
    );
}

/// The `key=<number>` field of a log line.
fn field(line: &str, key: &str) -> u64 {
    line.split(&format!("{key}=")).nth(1).and_then(|v| v.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()).unwrap_or_else(|| panic!("no {key} in {line}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stopped_learner_trains_on_every_episode_it_accepted() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Updates wait for 5 episodes of one team size, so these 3 + 2 + 1 stay in partly filled groups.
    let mut learner = Learner::start(dir.path(), &["--fresh", "--eval-every", "0", "--episodes-per-update", "5", "--checkpoint-every", "1000"]);
    let channel = learner.wait_healthy(WAIT).await;
    let mut client = LearnerClient::new(channel.clone());
    let reg = client.register(v1::RegisterRequest { actor_id: "a".into(), envs: 1, ..Default::default() }).await.expect("register").into_inner();
    let mut acknowledged = 0;
    for (sequence, agents) in [2, 2, 2, 3, 3, 4].into_iter().enumerate() {
        let ack = client.push_chunk(synthetic_chunk(&reg, "a", sequence as u64, agents)).await.expect("accepted").into_inner();
        acknowledged += ack.accepted_transitions;
    }
    let before = status(&channel).await;
    assert_eq!((before.accepted_transitions, before.trained_transitions, before.updates), (acknowledged, 0, 0), "nothing trained yet");

    learner.signal(Signal::SIGTERM);
    let exit = learner.wait_exit(Duration::from_secs(120)).expect("stopped");
    assert!(exit.success(), "{exit}\n{}", learner.log_text());
    let log = learner.log_text();
    let stopped = log.lines().find(|l| l.contains("training stopped")).unwrap_or_else(|| panic!("no stop line:\n{log}"));
    assert_eq!(field(stopped, "accepted_transitions"), acknowledged, "{stopped}");
    assert_eq!(field(stopped, "trained_transitions"), acknowledged, "every acknowledged transition was trained on: {stopped}");
    assert_eq!(field(stopped, "version"), 3, "one update per team size: {stopped}");
    let kept = std::fs::read_dir(dir.path().join("checkpoints")).expect("checkpoints").count();
    assert!(kept >= 1, "the final checkpoint holds them");
}

/// Pushes `n` one-episode chunks from a fresh actor (each is one update with
/// `--episodes-per-update 1`) and waits until the learner has made them all.
async fn updates(channel: &tonic::transport::Channel, actor_id: &str, n: u64) {
    let mut client = LearnerClient::new(channel.clone());
    let reg = client.register(v1::RegisterRequest { actor_id: actor_id.into(), envs: 1, ..Default::default() }).await.expect("register").into_inner();
    let target = status(channel).await.updates + n;
    for sequence in 0..n {
        client.push_chunk(synthetic_chunk(&reg, actor_id, sequence, 2)).await.expect("accepted");
    }
    let start = Instant::now();
    while status(channel).await.updates < target {
        assert!(start.elapsed() < WAIT, "updates did not come");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_run_beside_an_older_runs_checkpoints_resumes_its_own() {
    let dir = tempfile::tempdir().expect("tempdir");
    let flags = ["--fresh", "--eval-every", "0", "--episodes-per-update", "1", "--checkpoint-every", "1", "--keep-checkpoints", "3"];
    // The old run reaches version 4 (checkpoints 2, 3 and 4 kept).
    let mut old = Learner::start(dir.path(), &flags);
    let channel = old.wait_healthy(WAIT).await;
    updates(&channel, "old", 4).await;
    old.signal(Signal::SIGTERM);
    assert!(old.wait_exit(Duration::from_secs(60)).expect("stopped").success());
    // `--restart`: a new run whose version 1 sorts below the old run's 2, 3, 4.
    let restart: Vec<&str> = flags.iter().copied().chain(["--restart"]).collect();
    let mut new = Learner::start(dir.path(), &restart);
    let channel = new.wait_healthy(WAIT).await;
    updates(&channel, "new", 1).await;
    new.signal(Signal::SIGTERM);
    assert!(new.wait_exit(Duration::from_secs(60)).expect("stopped").success(), "{}", new.log_text());
    // Started again without --restart, it resumes the new run, not a crash loop.
    let mut again = Learner::start(dir.path(), &flags);
    let channel = again.wait_healthy(WAIT).await;
    assert_eq!(status(&channel).await.policy_version, 1, "resumed the new run's checkpoint");
    let mut client = LearnerClient::new(channel.clone());
    let e = client.get_weights(v1::GetWeightsRequest { version: Some(4) }).await.expect_err("version 4 is the old run's");
    assert_eq!(e.code(), tonic::Code::NotFound, "{e:?}");
    let kept: Vec<String> = std::fs::read_dir(dir.path().join("checkpoints")).expect("dir").filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).filter(|n| n.starts_with("ckpt-")).collect();
    assert_eq!(kept.len(), 3, "the old run's oldest went first: {kept:?}");
}
