//! Loading: bundled plans against their manifest, HouseExpo JSON polygons, ROS round trips,
//! procedural plans, and bad files that must fail with a clear error.

use mantm_common::floorplan::houseexpo::{rasterise_polygon, shoelace_area_m2, validate_polygon};
use mantm_common::floorplan::procedural::{ProceduralConfig, generate};
use mantm_common::floorplan::{FloorPlanError, LoadOptions, bundled, load_path, ros};
use std::path::{Path, PathBuf};

fn shared_floorplans() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/floorplans");
    p.is_dir().then_some(p)
}

#[test]
fn bundled_plans_match_manifest_area_within_3_percent() {
    let options = LoadOptions::default();
    for entry in bundled::BUNDLED {
        let plan = entry.load(&options).expect("bundled plan loads");
        let area = plan.free_area_m2();
        let rel = (area - entry.manifest_free_area_m2).abs() / entry.manifest_free_area_m2;
        assert!(rel <= 0.03, "{}: {area:.2} m² vs manifest {:.2} m² ({:.2} %)", entry.id, entry.manifest_free_area_m2, rel * 100.0);
    }
}

#[test]
fn every_shared_plan_matches_its_manifest() {
    let Some(root) = shared_floorplans() else {
        eprintln!("../shared/floorplans not present; bundled plans are checked by the other test");
        return;
    };
    let manifest = std::fs::read_to_string(root.join("manifest.csv")).expect("manifest");
    let mut checked = 0;
    for line in manifest.lines().skip(1) {
        let cols: Vec<&str> = line.split(',').collect();
        let expected: f64 = cols[4].parse().expect("area");
        let plans = load_path(&root.join(cols[0]), &LoadOptions::default()).expect("loads");
        let area = plans[0].free_area_m2();
        let rel = (area - expected).abs() / expected;
        assert!(rel <= 0.03, "{}: {area:.2} vs {expected:.2}", cols[0]);
        checked += 1;
    }
    assert_eq!(checked, 69);
}

#[test]
fn json_polygon_area_matches_shoelace() {
    // An L-shaped flat with a 10 cm interior wall notched in from the bottom edge (a door gap
    // above it), vertices off the 1 cm lattice.
    let verts = vec![
        [0.003, 0.007], [2.95, 0.007], [2.95, 3.0], [3.05, 3.0], [3.05, 0.007], [6.004, 0.007],
        [6.004, 4.002], [3.0, 4.002], [3.0, 7.013], [0.003, 7.013],
    ];
    let ring = validate_polygon(&verts).expect("valid");
    let shoelace = shoelace_area_m2(&ring);
    let raster_m2 = rasterise_polygon(&ring).count_true() as f64 * 1e-4;
    assert!((raster_m2 - shoelace).abs() / shoelace < 0.02, "{raster_m2} vs {shoelace}");

    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("flat.json");
    let json = serde_json::json!({"verts": ring, "id": "flat"});
    std::fs::write(&path, json.to_string()).expect("write");
    let plan = &load_path(&path, &LoadOptions::default()).expect("loads")[0];
    assert_eq!(plan.name(), "flat");
    let grid_m2 = plan.free_area_m2();
    assert!((grid_m2 - shoelace).abs() / shoelace < 0.05, "{grid_m2} vs {shoelace}");
    // The 10 cm notch stays a wall on the 5 cm grid; the room beside it is free. Cell of (x, y):
    // col = ⌊(100·x + 25) / 5⌋ + margin, as the raster puts x_min at pixel 25.
    let cell_of = |x: f64, y: f64| {
        mantm_common::grid::Cell::new(((100.0 * y + 25.0) / 5.0) as i32 + 10, ((100.0 * x + 25.0) / 5.0) as i32 + 10)
    };
    assert!(!plan.free().is_set(cell_of(3.0, 1.5)));
    assert!(plan.free().is_set(cell_of(2.5, 1.5)));
    assert!(plan.free().is_set(cell_of(3.0, 3.5)), "door gap above the notch");
}

#[test]
fn ros_map_round_trips_exactly() {
    let plan = generate(11, &ProceduralConfig::default()).expect("plan");
    let dir = tempfile::tempdir().expect("tempdir");
    let yaml = dir.path().join("map.yaml");
    ros::save(&plan, &yaml).expect("save");
    let options = LoadOptions { margin_cells: 0, ..LoadOptions::default() };
    let back = &load_path(&yaml, &options).expect("load")[0];
    assert_eq!(back.free(), plan.free());
    // A folder holding the map loads it once (the .pgm is claimed by the .yaml).
    let from_dir = load_path(dir.path(), &options).expect("load dir");
    assert_eq!(from_dir.len(), 1);
}

#[test]
fn ros_map_at_10cm_with_negate_and_unknown() {
    let dir = tempfile::tempdir().expect("tempdir");
    // 4×2 px at 10 cm, negate 1: 0 = free, 255 = occupied, 128 = unknown.
    let mut pgm = b"P5\n4 2\n255\n".to_vec();
    pgm.extend_from_slice(&[0, 0, 128, 255, 0, 0, 0, 0]);
    std::fs::write(dir.path().join("m.pgm"), pgm).expect("write");
    std::fs::write(
        dir.path().join("m.yaml"),
        "image: m.pgm\nresolution: 0.1\norigin: [1.0, -2.0, 0.0]\nnegate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .expect("write");
    let options = LoadOptions { margin_cells: 0, ..LoadOptions::default() };
    let plan = &load_path(&dir.path().join("m.yaml"), &options).expect("load")[0];
    assert_eq!((plan.free().width(), plan.free().height()), (8, 4));
    // 6 free pixels of 2×2 cells each; unknown and occupied are not free.
    assert_eq!(plan.free().count_true(), 24);
}

fn expect_error(path: &Path, needle: &str) {
    let err = load_path(path, &LoadOptions::default()).expect_err("must fail");
    let msg = err.to_string();
    assert!(msg.contains(&path.display().to_string()) || matches!(err, FloorPlanError::Io { .. }), "{msg}");
    assert!(msg.contains(needle), "expected `{needle}` in: {msg}");
}

#[test]
fn bad_files_fail_with_a_named_reason() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    std::fs::write(d.join("text.png"), b"this is not an image").expect("write");
    expect_error(&d.join("text.png"), "not a readable image");

    let good = bundled::BUNDLED[0];
    let png = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../data/floorplans/{}.png", good.id))).expect("read");
    std::fs::write(d.join("truncated.png"), &png[..png.len() / 2]).expect("write");
    expect_error(&d.join("truncated.png"), "not a readable image");

    std::fs::write(d.join("black.pgm"), b"P5\n2 2\n255\n\0\0\0\0").expect("write");
    std::fs::write(d.join("nokey.yaml"), "image: black.pgm\norigin: [0, 0, 0]\n").expect("write");
    expect_error(&d.join("nokey.yaml"), "resolution");
    std::fs::write(d.join("zero.yaml"), "image: black.pgm\nresolution: 0\norigin: [0, 0, 0]\n").expect("write");
    expect_error(&d.join("zero.yaml"), "resolution must be a positive number");
    std::fs::write(d.join("black.yaml"), "image: black.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n").expect("write");
    expect_error(&d.join("black.yaml"), "no free cell");
    std::fs::write(d.join("missing.yaml"), "image: nothere.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n").expect("write");
    expect_error(&d.join("missing.yaml"), "nothere.pgm");
    expect_error(&d.join("black.pgm"), "needs the ROS map .yaml");

    std::fs::write(d.join("bowtie.json"), r#"{"verts": [[0,0],[2,2],[2,0],[0,2]]}"#).expect("write");
    expect_error(&d.join("bowtie.json"), "self-intersecting");
    std::fs::write(d.join("flat.json"), r#"{"verts": [[0,0],[1,0],[2,0]]}"#).expect("write");
    expect_error(&d.join("flat.json"), "degenerate");
    std::fs::write(d.join("broken.json"), r#"{"verts": [[0,0],"#).expect("write");
    expect_error(&d.join("broken.json"), "invalid JSON");

    std::fs::write(d.join("huge.json"), r#"{"verts": [[0,0],[500,0],[500,500],[0,500]]}"#).expect("write");
    expect_error(&d.join("huge.json"), "over the 100.0 m limit");

    std::fs::write(d.join("plan.txt"), b"x").expect("write");
    expect_error(&d.join("plan.txt"), "unsupported");
    expect_error(&d.join("does-not-exist.png"), "cannot read");
}

#[test]
fn oversized_image_is_refused_before_decoding() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("wide.png");
    image::GrayImage::from_pixel(3000, 10, image::Luma([255])).save(&path).expect("save");
    let small = LoadOptions { max_side_m: 20.0, ..LoadOptions::default() };
    let err = load_path(&path, &small).expect_err("too large");
    assert!(err.to_string().contains("limit"), "{err}");
}
