//! Property tests of the floor-plan parsers: random and mutated PNG, JSON and ROS inputs never
//! panic, and every rejection names the file it came from (for a ROS map, the YAML or its image).

use mantm_common::floorplan::{LoadOptions, houseexpo, ros};
use proptest::prelude::*;
use std::path::Path;

const PNG: &[u8] = include_bytes!("../../data/floorplans/61b1d6555f6ba6281deed0bd6fc33571.png");
const JSON: &str = r#"{"verts": [[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [3.0, 5.5], [0.0, 4.0]]}"#;
const YAML: &str = "image: map.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";

fn check(result: Result<mantm_common::floorplan::FloorPlan, mantm_common::floorplan::FloorPlanError>, path: &Path) {
    if let Err(e) = result {
        let text = e.to_string();
        assert!(text.contains(&path.display().to_string()), "the error names the file: {text}");
    }
}

/// `bytes` with the byte at each `(position, value)` replaced.
fn mutate(bytes: &[u8], edits: &[(usize, u8)]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for &(i, v) in edits {
        if !out.is_empty() {
            let n = out.len();
            out[i % n] = v;
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
        let path = Path::new("random.bin");
        check(houseexpo::from_png_bytes("r", &bytes, path, &LoadOptions::default()), path);
        check(houseexpo::from_json_bytes("r", &bytes, path, &LoadOptions::default()), path);
    }

    #[test]
    fn mutated_pngs_never_panic(edits in proptest::collection::vec((0usize..PNG.len(), any::<u8>()), 1..12), cut in 0usize..PNG.len()) {
        let path = Path::new("mutated.png");
        let bytes = mutate(PNG, &edits);
        check(houseexpo::from_png_bytes("m", &bytes, path, &LoadOptions::default()), path);
        check(houseexpo::from_png_bytes("m", &PNG[..cut], path, &LoadOptions::default()), path);
    }

    #[test]
    fn mutated_json_never_panics(edits in proptest::collection::vec((0usize..JSON.len(), 32u8..127), 1..6)) {
        let path = Path::new("mutated.json");
        check(houseexpo::from_json_bytes("m", &mutate(JSON.as_bytes(), &edits), path, &LoadOptions::default()), path);
    }

    #[test]
    fn arbitrary_polygons_never_panic(verts in proptest::collection::vec((prop_oneof![any::<f64>(), -50.0f64..50.0], prop_oneof![any::<f64>(), -50.0f64..50.0]), 0..40)) {
        let path = Path::new("poly.json");
        let json = serde_json::json!({"verts": verts.iter().map(|(x, y)| [x, y]).collect::<Vec<_>>()}).to_string();
        check(houseexpo::from_json_bytes("p", json.as_bytes(), path, &LoadOptions::default()), path);
    }

    #[test]
    fn mutated_ros_maps_never_panic(edits in proptest::collection::vec((0usize..YAML.len(), 32u8..127), 0..6), pixels in proptest::collection::vec(any::<u8>(), 0..64)) {
        let dir = tempfile::tempdir().expect("tempdir");
        let yaml = dir.path().join("map.yaml");
        std::fs::write(&yaml, mutate(YAML.as_bytes(), &edits)).expect("write");
        let mut pgm = b"P5\n8 8\n255\n".to_vec();
        pgm.extend_from_slice(&pixels);
        std::fs::write(dir.path().join("map.pgm"), pgm).expect("write");
        check(ros::load(&yaml, &LoadOptions::default()), dir.path());
    }
}
