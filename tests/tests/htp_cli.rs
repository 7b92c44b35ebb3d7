//! The HTP as a planner through the real binary: untrained weights work end to end, a weight
//! file on disk gives exactly the episodes of the same weights built in memory, rendering
//! draws its graph, and a bad weight file fails clearly.

use mantm_htp::checkpoint;
use mantm_htp::planner::fresh_model;
use mantm_htp::HtpConfig;
use mantm_tests::{run, stderr};

fn eval_json(planner: &str, dir: &std::path::Path, name: &str) -> serde_json::Value {
    let json = dir.join(name);
    let o = run("mantm", &["eval", "--planner", planner, "--maps", "61b1d655", "--agents", "2", "--episodes", "2", "--seed", "3", "--horizon", "150", "--json", json.to_str().expect("utf8")]);
    assert!(o.status.success(), "{planner}: {}", stderr(&o));
    serde_json::from_slice(&std::fs::read(&json).expect("json")).expect("valid JSON")
}

#[test]
fn untrained_htp_explores_and_a_weight_file_reproduces_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fresh = eval_json("htp:fresh", dir.path(), "fresh.json");
    for e in fresh["episodes"].as_array().expect("episodes") {
        let c = e["coverage"].as_f64().expect("coverage");
        assert!(c > 0.2 && c <= 1.0, "even untrained, ghost goals move the team: {c}");
    }
    let weights = dir.path().join("fresh.safetensors");
    checkpoint::save(&weights, fresh_model(), &HtpConfig::default()).expect("save");
    let planner = format!("htp:{}", weights.display());
    let loaded = eval_json(&planner, dir.path(), "loaded.json");
    assert_eq!(fresh["episodes"], loaded["episodes"], "the file holds the same network");
}

#[test]
fn the_shipped_weights_load_under_the_name_htp() {
    let dir = tempfile::tempdir().expect("tempdir");
    let v = eval_json("htp", dir.path(), "shipped.json");
    assert_eq!(v["planner"], "htp");
    for e in v["episodes"].as_array().expect("episodes") {
        assert!(e["coverage"].as_f64().expect("coverage") > 0.5, "trained weights explore a 73 m² home: {e}");
    }
}

#[test]
fn render_draws_the_htp_graph() {
    let dir = tempfile::tempdir().expect("tempdir");
    let png = dir.path().join("htp.png");
    let o = run("mantm", &["render", "--plan", "61b1d655", "--agents", "2", "--seed", "1", "--steps", "60", "--policy", "htp:fresh", "--out", png.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(image::open(&png).expect("PNG").width() > 100);
}

#[test]
fn bad_weight_files_fail_with_their_path() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.safetensors");
    std::fs::write(&bad, b"\x08\x00\x00\x00\x00\x00\x00\x00{broken}").expect("write");
    for path in [bad.clone(), dir.path().join("missing.safetensors")] {
        let o = run("mantm", &["eval", "--planner", &format!("htp:{}", path.display()), "--maps", "61b1d655", "--episodes", "1"]);
        assert!(!o.status.success());
        let err = stderr(&o);
        assert!(err.contains(&path.display().to_string()), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
