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
    stops_of_few_frames_have_null_errors(500);
}

/// Two frames: blocking them would give |x1 − x2|/2, an error without a
/// scatter behind it; it is null as for one frame.
#[test]
fn a_stop_of_two_frames_has_null_errors_too() {
    stops_of_few_frames_have_null_errors(250);
}

fn stops_of_few_frames_have_null_errors(dump_every: u64) {
    let dir = tempfile::tempdir().expect("tmp");
    let head = &COUETTE[..COUETTE.find("[[protocol]]").expect("protocol")];
    let scene = head.replace("count = 450", "count = 100")
        + &format!(
            "[[protocol]]\nkind = \"settle\"\nduration = 0.02\n\n\
             [[protocol]]\nkind = \"hold\"\nduration = 0.05\ndelta = 0.2\ndump_every = {dump_every}\n"
        );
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
            frames < 4 && (dump_every > 250 || frames == 2),
            "the scene records {frames} frames: adjust the hold"
        );
        for s in [a, b] {
            assert!(s["height"]["mean"].is_number(), "the means stay: {s}");
            for q in ["rho", "z", "q", "delta", "gamma_dot", "nu", "height"] {
                assert!(s[q]["err"].is_null(), "{q}: {s}");
            }
            for k in 0..4 {
                assert!(s["sigma"][k]["err"].is_null(), "sigma {k}: {s}");
            }
            for bin in s["profile"].as_array().expect("profile") {
                for q in ["rho", "vx", "nu"] {
                    assert!(bin[q]["err"].is_null(), "profile {q}: {bin}");
                }
                assert!(bin["rho_drift"].is_null(), "{bin}");
            }
            assert_eq!(s["stationary"], false, "{s}");
            let why = s["unestimated"].as_str().expect("a reason");
            assert!(why.contains("frame"), "{why}");
        }
    }
}
