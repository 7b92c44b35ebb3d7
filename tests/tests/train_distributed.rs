//! `mantm train` without `--local`: the real learner and two real actor processes on loopback;
//! the policy version advances, the learner stops cleanly on SIGTERM and leaves the run report.

use mantm_tests::{run, stderr};

#[test]
fn learner_and_two_actors_train_and_write_the_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let runs = dir.path().to_str().expect("utf8");
    let o = run(
        "mantm",
        &[
            "train", "--actors", "2", "--name", "d", "--runs-dir", runs, "--maps", "61b1d655", "--agents", "2", "--horizon", "40",
            "--episodes-per-update", "2", "--max-updates", "3", "--eval-every", "2", "--eval-episodes", "1", "--minutes", "10",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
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
    }
    let learner = std::fs::read_to_string(run_dir.join("learner.log")).expect("learner log");
    assert!(learner.contains("SIGTERM") && learner.contains("training stopped"), "{learner}");
}
