//! `mantm train` without `--local`: the real learner and real actor processes on loopback; the
//! policy version advances, the actors run the learner's replan and sampling rules, the learner
//! stops cleanly on SIGTERM and leaves the run report, and a SIGTERM to the launcher stops the
//! learner and the actors with it. The NCM and ANS-Merge baselines train through the same
//! service.

use mantm_htp::config::Architecture;
use mantm_tests::{run, stderr, wait_bound, wait_for};

/// Runs `mantm train` with `actors` actor processes for `updates` updates (plus `extra`
/// arguments) into `dir/d`, checks it succeeded, and returns its stdout.
fn train_remote(dir: &std::path::Path, actors: usize, updates: u64, extra: &[&str]) -> String {
    let runs = dir.to_str().expect("utf8");
    let (actors, updates) = (actors.to_string(), updates.to_string());
    let mut args = vec![
        "train", "--actors", &actors, "--name", "d", "--runs-dir", runs, "--maps", "61b1d655", "--agents", "2", "--horizon", "40",
        "--episodes-per-update", "2", "--max-updates", &updates, "--eval-every", "2", "--eval-episodes", "1", "--minutes", "10",
    ];
    args.extend_from_slice(extra);
    let o = run("mantm", &args);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn learner_and_two_actors_train_and_write_the_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Team draws in distinct regions travel over the wire and pass the learner's checks; so
    // does the critic's unseen area, which the actors fill as the learner says.
    let config = dir.path().join("joint.yaml");
    std::fs::write(&config, "sampling: joint\njoint_from_agents: 2\ncritic_global: unseen_area\n").expect("write");
    let out = train_remote(dir.path(), 2, 3, &["--replan", "reached", "--config", config.to_str().expect("utf8")]);
    let version: u64 = out
        .split("policy version ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no version in `{out}`"));
    assert!(version >= 3, "the policy advanced to {version}");
    let run_dir = dir.path().join("d");
    for f in ["report.md", "curves.png", "metrics.csv", "htp.safetensors", "config.json", "checkpoints/latest", "learner.log", "actor-0.log", "actor-1.log"] {
        assert!(run_dir.join(f).exists(), "{f} missing");
    }
    let report = std::fs::read_to_string(run_dir.join("report.md")).expect("report");
    assert!(report.contains("learner server with remote actors"), "{report}");
    let csv = std::fs::read_to_string(run_dir.join("metrics.csv")).expect("csv");
    assert!(csv.lines().count() >= 4, "header + at least 3 updates:\n{csv}");
    for i in 0..2 {
        let log = std::fs::read_to_string(run_dir.join(format!("actor-{i}.log"))).expect("actor log");
        assert!(log.contains("registered with the learner") && log.contains("batch done"), "actor {i}:\n{log}");
        assert!(log.contains("replan=reached") && log.contains("sampling=joint") && log.contains("joint_from_agents=2") && log.contains("critic_global=unseen_area"), "actor {i} runs the learner's rules, not its own defaults:\n{log}");
    }
    let config: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run_dir.join("config.json")).expect("config")).expect("json");
    assert_eq!((&config["replan"], &config["sampling"]), (&serde_json::json!("reached"), &serde_json::json!("joint")));
    let learner = std::fs::read_to_string(run_dir.join("learner.log")).expect("learner log");
    assert!(learner.contains("SIGTERM") && learner.contains("training stopped"), "{learner}");
}

#[test]
fn the_learned_baselines_train_with_a_remote_actor() {
    for (file, architecture) in [("ncm.yaml", Architecture::Ncm), ("ans-merge.yaml", Architecture::AnsMerge), ("maans.yaml", Architecture::Maans)] {
        let dir = tempfile::tempdir().expect("tempdir");
        let config = format!("{}/../models/{file}", env!("CARGO_MANIFEST_DIR"));
        let out = train_remote(dir.path(), 1, 2, &["--config", &config]);
        assert!(out.contains("policy version"), "{file}: {out}");
        let (model, network) = mantm_htp::checkpoint::load(&dir.path().join("d/htp.safetensors"), &burn::tensor::Device::flex()).expect("the run's weights");
        assert_eq!((network.architecture, model.actor.architecture()), (architecture, architecture));
        let csv = std::fs::read_to_string(dir.path().join("d/metrics.csv")).expect("csv");
        assert!(csv.lines().count() >= 3, "{file}: header + 2 updates:\n{csv}");
        // MAANS's overlap penalty reaches the remote actor with the learner's reward settings.
        let column = csv.lines().next().and_then(|h| h.split(',').position(|c| c == "r_overlap")).expect("an r_overlap column");
        let overlap: Vec<f64> = csv.lines().skip(1).map(|l| l.split(',').nth(column).and_then(|v| v.parse().ok()).expect("a number")).collect();
        assert_eq!(overlap.iter().any(|&v| v < 0.0), architecture == Architecture::Maans, "{file}: {overlap:?}");
    }
}

/// A SIGTERM to the launcher alone (what a job scheduler or `timeout` sends) stops the run as
/// Ctrl-C does: the learner checkpoints and writes the report, the actors exit, and none of them
/// is left running without the launcher.
#[test]
fn a_sigterm_to_the_launcher_stops_the_learner_and_its_actors() {
    use std::time::Duration;
    let dir = tempfile::tempdir().expect("tempdir");
    let launcher_log = dir.path().join("launcher.log");
    let mut train = std::process::Command::new(mantm_tests::binary("mantm"))
        .args(["train", "--actors", "1", "--name", "t", "--runs-dir", dir.path().to_str().expect("utf8"), "--maps", "61b1d655", "--agents", "2"])
        .args(["--horizon", "40", "--episodes-per-update", "2", "--eval-every", "0", "--eval-episodes", "0", "--minutes", "10"])
        .stdout(std::fs::File::create(dir.path().join("launcher.out")).expect("out"))
        .stderr(std::fs::File::create(&launcher_log).expect("log"))
        .spawn()
        .expect("mantm train");
    let run_dir = dir.path().join("t");
    // One update trained: the learner and the actor are both up and working.
    wait_for("a first update", Duration::from_secs(300), || std::fs::read_to_string(run_dir.join("metrics.csv")).is_ok_and(|c| c.lines().count() >= 2).then_some(()));
    let (grpc_port, _) = wait_bound(&mut train, &run_dir.join("learner.addr"), &launcher_log);
    let grpc = std::net::SocketAddr::from(([127, 0, 0, 1], grpc_port));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(train.id() as i32), nix::sys::signal::Signal::SIGTERM).expect("SIGTERM");
    let status = wait_for("the launcher to stop", Duration::from_secs(240), || train.try_wait().expect("try_wait"));
    let launcher = std::fs::read_to_string(&launcher_log).expect("launcher log");
    assert!(status.success(), "mantm train exited with {status}:\n{launcher}");
    assert!(launcher.contains("SIGTERM"), "the launcher says what stopped it:\n{launcher}");
    let out = std::fs::read_to_string(dir.path().join("launcher.out")).expect("launcher out");
    assert!(out.contains("trained to policy version"), "the run's summary: {out}");
    let learner = std::fs::read_to_string(run_dir.join("learner.log")).expect("learner log");
    assert!(learner.contains("SIGTERM") && learner.contains("training stopped"), "the learner stopped in order:\n{learner}");
    let actor = std::fs::read_to_string(run_dir.join("actor-0.log")).expect("actor log");
    assert!(actor.contains("SIGTERM"), "the actor was stopped:\n{actor}");
    for f in ["report.md", "htp.safetensors", "checkpoints/latest"] {
        assert!(run_dir.join(f).exists(), "{f} missing");
    }
    assert!(std::net::TcpStream::connect_timeout(&grpc, Duration::from_secs(2)).is_err(), "the learner still answers on {grpc}");
}
