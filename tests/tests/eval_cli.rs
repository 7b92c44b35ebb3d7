//! `mantm eval` through the real binary: the JSON layout, the all-planner comparison with its
//! chart, reproducibility, the replan rule, and the errors for unknown planners, replan rules,
//! unknown maps and plans with no explorable area.

use mantm_tests::{run, stderr};

#[test]
fn single_planner_json_has_the_documented_shape() {
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("nearest.json");
    let o = run("mantm", &["eval", "--planner", "nearest", "--maps", "61b1d655", "--agents", "2", "--episodes", "2", "--seed", "5", "--horizon", "200", "--json", json.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("nearest") && table.contains("Steps"), "{table}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).expect("json")).expect("valid");
    assert_eq!(v["planner"], "nearest");
    assert_eq!(v["agents"], 2);
    assert_eq!(v["horizon"], 200);
    let episodes = v["episodes"].as_array().expect("episodes");
    assert_eq!(episodes.len(), 2);
    assert_eq!(episodes[0]["seed"], 5);
    assert_eq!(episodes[1]["seed"], 6);
    for e in episodes {
        assert!(e["map"].as_str().expect("map").starts_with("61b1d655"));
        assert!(e["steps"].as_u64().expect("steps") <= 200);
        let c = e["coverage"].as_f64().expect("coverage");
        assert!(c > 0.5 && c <= 1.0, "a frontier planner covers most of a 73 m² home: {c}");
        assert!((0.0..=1.0).contains(&e["mutual_overlap"].as_f64().expect("overlap")));
    }
    for key in ["steps", "coverage", "mutual_overlap"] {
        assert!(v["summary"][key]["mean"].is_f64() && v["summary"][key]["ci95"].is_f64(), "{key}");
    }
    // Same seeds, same episodes.
    let again = dir.path().join("again.json");
    let o = run("mantm", &["eval", "--planner", "nearest", "--maps", "61b1d655", "--agents", "2", "--episodes", "2", "--seed", "5", "--horizon", "200", "--json", again.to_str().expect("utf8")]);
    assert!(o.status.success());
    let w: serde_json::Value = serde_json::from_slice(&std::fs::read(&again).expect("json")).expect("valid");
    assert_eq!(v["episodes"], w["episodes"]);
    // The same episodes with goals kept until reached: the rule is recorded, and it changes them.
    assert_eq!(v["replan"], "spent");
    let reached = dir.path().join("reached.json");
    let o = run("mantm", &["eval", "--planner", "nearest", "--maps", "61b1d655", "--agents", "2", "--episodes", "2", "--seed", "5", "--horizon", "200", "--replan", "reached", "--json", reached.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&reached).expect("json")).expect("valid");
    assert_eq!(r["replan"], "reached");
    assert_ne!(v["episodes"], r["episodes"], "replanning spent goals changes the episodes");
}

#[test]
fn all_planners_share_episodes_and_draw_a_chart() {
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("all.json");
    let o = run("mantm", &["eval", "--planner", "all", "--maps", "61b1d655", "--agents", "2", "--episodes", "1", "--horizon", "120", "--json", json.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).expect("json")).expect("valid");
    let planners = v["planners"].as_array().expect("planners");
    let names: Vec<&str> = planners.iter().map(|p| p["planner"].as_str().expect("name")).collect();
    assert_eq!(names, ["nearest", "utility", "coscan", "voronoi", "tf", "random", "htp", "ncm", "ans-merge", "maans"]);
    for p in planners {
        assert_eq!(p["episodes"][0]["seed"], 0);
        assert_eq!(p["episodes"][0]["map"], planners[0]["episodes"][0]["map"]);
    }
    let chart = image::open(dir.path().join("all.png")).expect("chart PNG").to_rgb8();
    assert!(chart.width() >= 900);
}

#[test]
fn bad_requests_fail_clearly() {
    let o = run("mantm", &["eval", "--planner", "teleport", "--maps", "61b1d655"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown planner `teleport`"), "{}", stderr(&o));
    let o = run("mantm", &["eval", "--planner", "nearest", "--maps", "61b1d655", "--replan", "soon"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown replan rule `soon`; known: reached, spent"), "{}", stderr(&o));

    let o = run("mantm", &["eval", "--planner", "nearest", "--maps", "no-such-map"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown floor plan `no-such-map`"), "{}", stderr(&o));

    // A plan whose free space is too narrow for the robot anywhere.
    let dir = tempfile::tempdir().expect("tempdir");
    let png = dir.path().join("closet.png");
    let mut img = image::GrayImage::new(200, 200);
    for y in 90..100 {
        for x in 50..150 {
            img.put_pixel(x, y, image::Luma([255]));
        }
    }
    img.save(&png).expect("save");
    let o = run("mantm", &["eval", "--planner", "nearest", "--maps", png.to_str().expect("utf8")]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no explorable area"), "{}", stderr(&o));
}
