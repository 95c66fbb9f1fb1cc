//! A stop recorded on fewer frames than errors need: its errors are null
//! with a reason and it is not called stationary, from `run --measure` and
//! from `measure` alike (docs/measurement.md).

use std::path::Path;

use crate::common::granflow;

const COUETTE: &str = include_str!("../../scenes/couette.toml");

fn stops(path: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).expect("stops.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v.as_array().expect("array of stops").clone()
}

#[test]
fn a_stop_of_one_frame_has_null_errors_with_a_reason_in_both_paths() {
    let dir = tempfile::tempdir().expect("tmp");
    let head = &COUETTE[..COUETTE.find("[[protocol]]").expect("protocol")];
    let scene = head.replace("count = 450", "count = 100")
        + "[[protocol]]\nkind = \"settle\"\nduration = 0.02\n\n\
           [[protocol]]\nkind = \"hold\"\nduration = 0.05\ndelta = 0.2\ndump_every = 500\n";
    let path = dir.path().join("one.toml");
    std::fs::write(&path, scene).expect("write");
    let out = dir.path().join("run");
    granflow()
        .args(["run", "--quiet", "--measure"])
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let from_run = stops(&out.join("stops.json"));
    let measured = dir.path().join("measured.json");
    granflow()
        .arg("measure")
        .arg(&out)
        .arg("--out")
        .arg(&measured)
        .assert()
        .success();
    let from_dumps = stops(&measured);
    assert_eq!(
        from_run.len(),
        from_dumps.len(),
        "both paths list the same stops"
    );
    assert!(!from_run.is_empty(), "the hold is measured");
    for (a, b) in from_run.iter().zip(&from_dumps) {
        assert_eq!(a["frames"], b["frames"]);
        let frames = a["frames"].as_u64().expect("frames");
        assert!(
            frames < 4,
            "the scene records {frames} frames: make the hold shorter"
        );
        for s in [a, b] {
            assert!(s["rho"]["err"].is_null() || frames > 1, "{s}");
            assert_eq!(s["stationary"], false, "{s}");
            let why = s["unestimated"].as_str().expect("a reason");
            assert!(why.contains("frame"), "{why}");
        }
    }
}
