//! `mantm train --local` through the real binary: a short run with a warm start (cloning and a
//! DAgger round) writes its report, curves, CSVs and weights (which `eval` loads), and a second
//! call resumes from its checkpoint and ends with the very bytes of an uninterrupted run.

use mantm_tests::{run, stderr};

fn train(runs: &std::path::Path, max_updates: &str, extra: &[&str]) -> std::process::Output {
    let runs = runs.to_str().expect("utf8");
    let mut args = vec![
        "train", "--local", "--name", "t", "--runs-dir", runs, "--maps", "61b1d655", "--agents", "2", "--horizon", "40",
        "--episodes-per-update", "2", "--max-updates", max_updates, "--eval-every", "1", "--eval-episodes", "1", "--minutes", "20",
    ];
    args.extend_from_slice(extra);
    run("mantm", &args)
}

#[test]
fn a_short_run_writes_its_report_and_resumes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let warm = ["--teacher", "nearest", "--bc-episodes", "2", "--bc-epochs", "1", "--dagger-rounds", "1", "--dagger-episodes", "2", "--dagger-epochs", "1"];
    let o = train(dir.path(), "2", &warm);
    assert!(o.status.success(), "{}", stderr(&o));
    let run_dir = dir.path().join("t");
    for f in ["report.md", "curves.png", "metrics.csv", "htp.safetensors", "htp-cloned.safetensors", "htp-dagger-1.safetensors", "warm-start.png", "config.json", "checkpoints/latest"] {
        assert!(run_dir.join(f).exists(), "{f} missing");
    }
    let rounds = std::fs::read_to_string(run_dir.join("warm-start.csv")).expect("warm-start csv");
    assert_eq!(rounds.lines().map(|l| l.split(',').next().expect("round")).collect::<Vec<_>>(), ["round", "0", "1"], "{rounds}");
    assert!(std::fs::read_to_string(run_dir.join("report.md")).expect("report").contains("warm-start.png"));
    let csv = std::fs::read_to_string(run_dir.join("metrics.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 3, "header + 2 updates:\n{csv}");
    assert!(csv.lines().next().expect("header").contains("r_proximity"));
    assert!(image::open(run_dir.join("curves.png")).expect("png").width() >= 1000);
    let config: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run_dir.join("config.json")).expect("config")).expect("json");
    assert_eq!(config["replan"], "spent", "the run records its replan rule, the default");
    let weights = format!("htp:{}", run_dir.join("htp.safetensors").display());
    let o = run("mantm", &["eval", "--planner", &weights, "--maps", "61b1d655", "--agents", "2", "--episodes", "1", "--horizon", "60"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = train(dir.path(), "3", &["--replan", "reached"]);
    assert!(!o.status.success() && stderr(&o).contains("another config"), "a run resumes only under its own rule: {}", stderr(&o));
    let o = train(dir.path(), "3", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("resuming from checkpoint"), "{}", stderr(&o));
    let csv = std::fs::read_to_string(run_dir.join("metrics.csv")).expect("csv");
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let column = header.iter().position(|h| *h == "update").expect("update column");
    let updates: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').nth(column).expect("cell")).collect();
    assert_eq!(updates, ["1", "2", "3"], "one more update after resume, appended:\n{csv}");
    let report = std::fs::read_to_string(run_dir.join("report.md")).expect("report");
    assert!(report.contains(": 3 updates,"), "the report covers the whole run, not the resumed part:\n{report}");
    let latest = std::fs::read_to_string(run_dir.join("checkpoints/latest")).expect("latest");
    assert!(latest.starts_with("ckpt-00000003-r"), "{latest}");
    let straight = tempfile::tempdir().expect("tempdir");
    let o = train(straight.path(), "3", &warm);
    assert!(o.status.success(), "{}", stderr(&o));
    let weights = |runs: &std::path::Path| std::fs::read(runs.join("t/htp.safetensors")).expect("weights");
    assert!(weights(dir.path()) == weights(straight.path()), "the same seed makes the same weight file, resumed or not");
}

#[test]
fn bad_training_requests_fail_clearly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("bad.yaml");
    std::fs::write(&cfg, "ppo:\n  epochs: [oops]\n").expect("write");
    let o = train(dir.path(), "1", &["--config", cfg.to_str().expect("utf8")]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("bad.yaml"), "{}", stderr(&o));
    let runs = dir.path().to_str().expect("utf8");
    let o = run("mantm", &["train", "--maps", "61b1d655", "--runs-dir", runs, "--teacher", "coscan"]);
    assert!(!o.status.success() && stderr(&o).contains("--local"), "behaviour cloning is local only: {}", stderr(&o));
    let o = train(dir.path(), "1", &["--dagger-rounds", "2"]);
    assert!(!o.status.success() && stderr(&o).contains("--teacher"), "{}", stderr(&o));
    let o = train(dir.path(), "1", &["--teacher", "nobody"]);
    assert!(!o.status.success() && stderr(&o).contains("nobody"), "{}", stderr(&o));
    let o = train(dir.path(), "1", &["--replan", "soon"]);
    assert!(!o.status.success() && stderr(&o).contains("unknown replan rule `soon`; known: reached, spent"), "{}", stderr(&o));
    std::fs::write(&cfg, "replan: soon\n").expect("write");
    let o = train(dir.path(), "1", &["--config", cfg.to_str().expect("utf8")]);
    assert!(!o.status.success() && stderr(&o).contains("bad.yaml") && stderr(&o).contains("soon"), "{}", stderr(&o));
}
