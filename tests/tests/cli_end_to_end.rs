//! End to end through the real binaries: rendering a real plan, the default report job, the
//! actor's env loop, determinism across processes, and clear failures on bad input.

use mantm_tests::{run, shared_floorplans, stderr};
use std::path::Path;

#[test]
fn render_writes_a_picture_with_map_trajectories_and_plot() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("map.png");
    let plan = shared_floorplans()
        .map(|p| p.join("train/9179523af98c9b99d054dcc8cb08e678.png").display().to_string())
        .unwrap_or_else(|| "9179523a".to_string());
    let o = run("mantm", &["render", "--plan", &plan, "--agents", "3", "--seed", "4", "--steps", "200", "--out", out.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(&out).expect("PNG decodes").to_rgb8();
    assert!(img.width() >= 900 && img.height() > 400);
    let count = |rgb: [u8; 3]| img.pixels().filter(|p| p.0 == rgb).count();
    // Agent colours (trajectories), explored free space, mapped walls all appear.
    for colour in [[220, 40, 40], [30, 150, 50], [40, 90, 220]] {
        assert!(count(colour) > 50, "agent colour {colour:?} missing");
    }
    assert!(count([190, 215, 245]) > 5_000, "explored area missing");
    assert!(count([25, 25, 25]) > 500, "mapped walls missing");
}

#[test]
fn report_job_writes_markdown_json_and_pictures() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("report");
    let o = run("mantm", &["report", "--maps", "61b1d655", "06bc4317", "--episodes", "2", "--planners", "nearest", "walker", "--out", out.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(md.contains("| nearest |") && md.contains("| walker |"), "{md}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("episodes.json")).expect("json")).expect("valid JSON");
    let policies = json["policies"].as_array().expect("policies");
    assert_eq!(policies.len(), 2);
    for p in policies {
        let episodes = p["episodes"].as_array().expect("episodes");
        assert_eq!(episodes.len(), 4);
        for e in episodes {
            let c = e["coverage"].as_f64().expect("coverage");
            assert!((0.0..=1.0).contains(&c));
            assert!(e["steps"].as_u64().expect("steps") <= 300);
        }
    }
    for id in ["61b1d6555f6ba6281deed0bd6fc33571", "06bc431757c382d508e2559e868c05c6"] {
        assert!(Path::new(&out.join(format!("{id}.png"))).is_file());
    }
}

#[test]
fn actor_runs_parallel_envs_reproducibly() {
    let args = ["--maps", "448e9d32", "--episodes", "3", "--envs", "2", "--seed", "9", "--horizon", "120"];
    let a = run("mantm-actor", &args);
    assert!(a.status.success(), "{}", stderr(&a));
    let b = run("mantm-actor", &["--maps", "448e9d32", "--episodes", "3", "--envs", "1", "--seed", "9", "--horizon", "120"]);
    assert!(b.status.success(), "{}", stderr(&b));
    let parse = |o: &std::process::Output| -> serde_json::Value { serde_json::from_slice(&o.stdout).expect("JSON on stdout") };
    let (ja, jb) = (parse(&a), parse(&b));
    // Same seeds give the same episodes whatever the thread count.
    assert_eq!(ja["episodes"], jb["episodes"]);
    assert_eq!(ja["episodes"].as_array().expect("episodes").len(), 3);
    assert!(ja["agent_steps_per_s"].as_f64().expect("throughput") > 0.0);
}

#[test]
fn bad_input_fails_with_a_clear_message() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("broken.png");
    std::fs::write(&bad, b"\x89PNG\r\n\x1a\nnot really").expect("write");
    let o = run("mantm", &["render", "--plan", bad.to_str().expect("utf8"), "--out", dir.path().join("x.png").to_str().expect("utf8")]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(err.contains("broken.png") && err.contains("not a readable image"), "{err}");

    let o = run("mantm", &["render", "--plan", "no-such-plan"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown floor plan `no-such-plan`"), "{}", stderr(&o));

    let o = run("mantm", &["render", "--plan", "06bc4317", "--agents", "9", "--out", dir.path().join("y.png").to_str().expect("utf8")]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("n_agents must be 1..=8"), "{}", stderr(&o));

    let o = run("mantm-actor", &["--policy", "teleport", "--episodes", "1"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown planner `teleport`"), "{}", stderr(&o));
}
