//! Golden files in CI: a fresh native quick run of the Couette ramp (seed 1)
//! reproduces its golden record to round-off (the engine is deterministic;
//! src/compare/golden.rs), and with `lmp` present so does the LAMMPS run of
//! the same scene (same deck, same binary). `cargo xtask golden --check`
//! runs the whole quick set; `cargo xtask golden --bless` rewrites it.

use crate::common;

use std::path::Path;

use granflow::compare::golden::{diff_records, NATIVE_REL_TOL};
use granflow::compare::suite::{self, load_golden, Tier};

fn check(engine: &str) {
    let root = &crate::common::root();
    let scene = suite::statistical_set(Tier::Quick)
        .into_iter()
        .find(|s| s.name == "couette-p20-quick")
        .expect("quick Couette scene");
    let golden = load_golden(root, Tier::Quick, &scene.name, engine, 1).expect("golden record");
    let work = tempfile::tempdir().expect("tempdir");
    let fresh = suite::run_stat(root, &scene, 1, engine, work.path()).expect("run");
    let diffs = diff_records(&fresh, &golden, NATIVE_REL_TOL);
    for d in diffs.iter().take(20) {
        eprintln!("{d}");
    }
    assert!(
        diffs.is_empty(),
        "{} differences from golden/ (bless on purpose with `cargo xtask golden --bless`)",
        diffs.len()
    );
}

#[test]
fn native_quick_couette_reproduces_its_golden_record() {
    check("native");
}

#[test]
fn lammps_quick_couette_reproduces_its_golden_record() {
    if !common::require("lmp", "golden LAMMPS record") {
        return;
    }
    check("lammps");
}

/// `dir/cache.toml`: the Couette cell, `settle` τ at δ = 0, then one stop at
/// δ = 0.1 recorded for `record` τ; and its one-seed statistical scene.
fn cache_scene(dir: &Path, settle: f64, record: f64) -> granflow::compare::suite::StatScene {
    use granflow::compare::suite::{StatKind, StatScene};
    let base = crate::common::root().join("scenes/couette.toml");
    let text = format!(
        "extends = {:?}\nname = \"cache\"\n\n[[protocol]]\nkind = \"settle\"\nduration = {settle}\ndelta = 0.0\n\n[[protocol]]\nkind = \"ramp\"\nfrom = 0.1\nto = 0.1\nstep = 0.1\nsettle = 0.0\nrecord = {record}\ndump_every = 100\n",
        base.display().to_string()
    );
    std::fs::write(dir.join("cache.toml"), text).expect("write scene");
    StatScene {
        name: "cache".into(),
        path: "cache.toml".into(),
        seeds: vec![1],
        kind: StatKind::Ramp,
    }
}

/// A finished run is reused only for the same resolved scene: editing the
/// scene file reruns it (the cache once kept a record of the old protocol).
#[test]
fn a_run_record_is_reused_only_for_the_same_scene_and_build() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = cache_scene(dir.path(), 0.05, 0.1);
    let work = dir.path().join("runs");
    let first = suite::run_stat(dir.path(), &s, 1, "native", &work).expect("first run");
    let again = suite::run_stat(dir.path(), &s, 1, "native", &work).expect("cached run");
    assert_eq!(
        first.wall_s, again.wall_s,
        "the same scene reuses its record"
    );
    // a record of another build (engine, decks, measurement) is not reused
    let key = work.join("cache/s1/native/scene.hash");
    let text = std::fs::read_to_string(&key).expect("scene.hash");
    let (scene_hash, build) = text.trim().split_once(' ').expect("scene and build");
    assert_eq!(build, granflow::checkpoint::build_id());
    std::fs::write(&key, format!("{scene_hash} another-build\n")).expect("write key");
    let rebuilt = suite::run_stat(dir.path(), &s, 1, "native", &work).expect("rerun");
    assert_ne!(first.wall_s, rebuilt.wall_s, "another build reruns");
    cache_scene(dir.path(), 0.05, 0.2);
    let edited = suite::run_stat(dir.path(), &s, 1, "native", &work).expect("edited run");
    assert_ne!(first.wall_s, edited.wall_s, "an edited scene reruns");
    let frames = |r: &suite::RunRecord| r.stops[0].result.frames;
    assert!(
        frames(&edited) > frames(&first),
        "{:?} vs {:?}",
        frames(&edited),
        frames(&first)
    );
}

/// A reference engine's record is reused only by the same engine as
/// started (the `-h` text of its binary and the launcher's command line:
/// runner::engine_id), while `--collect` accepts one from any engine's host.
#[test]
fn a_lammps_record_is_reused_only_by_the_same_engine() {
    if !common::require("lmp", "reuse of a LAMMPS record") {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let s = cache_scene(dir.path(), 0.02, 0.05);
    let work = dir.path().join("runs");
    let first = suite::run_stat(dir.path(), &s, 1, "lammps", &work).expect("first run");
    let key = work.join("cache/s1/lammps/scene.hash");
    let text = std::fs::read_to_string(&key).expect("scene.hash");
    let words: Vec<&str> = text.split_whitespace().collect();
    assert_eq!(words.len(), 3, "scene, build and engine: {text:?}");
    let again = suite::run_stat(dir.path(), &s, 1, "lammps", &work).expect("cached run");
    assert_eq!(
        first.wall_s, again.wall_s,
        "the same engine reuses its record"
    );
    std::fs::write(&key, format!("{} {} another-engine\n", words[0], words[1])).expect("key");
    let collected = suite::finished_record(dir.path(), &s, 1, "lammps", &work).expect("scene");
    assert_eq!(
        collected.map(|r| r.wall_s),
        Some(first.wall_s),
        "collecting jobs accepts a record of another host's engine"
    );
    let rerun = suite::run_stat(dir.path(), &s, 1, "lammps", &work).expect("rerun");
    assert_ne!(first.wall_s, rerun.wall_s, "another engine reruns");
    assert_eq!(rerun.stops.len(), first.stops.len());
}

/// `old` is contained in `new`: every key of `old` present in `new` with an
/// equal value (numbers compared as f64, bit for bit), arrays of equal length.
fn contained(old: &serde_json::Value, new: &serde_json::Value, at: &str) -> Result<(), String> {
    use serde_json::Value;
    match (old, new) {
        (Value::Object(a), Value::Object(b)) => a.iter().try_for_each(|(k, v)| {
            let w = b.get(k).ok_or(format!("{at}/{k} lost"))?;
            contained(v, w, &format!("{at}/{k}"))
        }),
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => a
            .iter()
            .zip(b)
            .enumerate()
            .try_for_each(|(i, (v, w))| contained(v, w, &format!("{at}/{i}"))),
        (Value::Number(a), Value::Number(b)) if a.as_f64() == b.as_f64() => Ok(()),
        (a, b) if a == b => Ok(()),
        (a, b) => Err(format!("{at}: {a} became {b}")),
    }
}

/// Every committed record reads as a typed `RunRecord` and writes back
/// (`golden --bless`'s writer) with every value it held unchanged; a record
/// that already has every field of today's rows writes back byte for byte.
/// Records written before `plate_vx` and `rho_t` existed gain them as null
/// and empty on the way (their only difference).
#[test]
fn every_golden_record_round_trips_through_the_typed_record() {
    let root = crate::common::root().join("golden");
    let (mut n, mut exact) = (0, 0);
    for tier in ["quick", "full"] {
        for scene in std::fs::read_dir(root.join(tier)).expect("golden tier") {
            for file in std::fs::read_dir(scene.expect("entry").path()).expect("scene dir") {
                let path = file.expect("entry").path();
                let text = std::fs::read_to_string(&path).expect("read record");
                // the library's parse and text, and serde_json's own FromStr
                // for the values: compiled at opt-level 3, not in this
                // opt-level-0 package (docs/performance.md)
                let record = suite::RunRecord::from_json(&text)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                let mut json = record.to_json();
                json.push(b'\n');
                let old: serde_json::Value = text.parse().expect("json");
                let new: serde_json::Value = std::str::from_utf8(&json)
                    .expect("utf-8")
                    .parse()
                    .expect("json");
                if let Err(e) = contained(&old, &new, "") {
                    panic!("{}: {e}", path.display());
                }
                if contained(&new, &old, "").is_ok() {
                    assert!(json == text.as_bytes(), "{}: bytes differ", path.display());
                    exact += 1;
                }
                n += 1;
            }
        }
    }
    assert!(
        n >= 20 && exact >= 10,
        "{n} golden records, {exact} byte for byte"
    );
}

/// Momentum balance, a physical check of the measurement on both engines'
/// records: in a stationary Couette stop the bulk shear stress carries the
/// plates' imposed one, so the measured δ = −σ_yx / P_ext is δ_set (the
/// plate forces) within its error. On the full tier's stationary stops
/// (363 of 666, 2026-12-24) the largest |z| is 2.2; 4 is the statistical
/// tier's rule (src/compare/ensemble.rs). The quick tier's 2 τ stops are
/// left out: its drift test passes stops that still accelerate (|z| up to
/// 7.7 on stops it calls stationary), where the layer's momentum change
/// takes part of the plates' force.
#[test]
fn stationary_couette_stops_carry_the_imposed_shear_stress() {
    let root = crate::common::root().join("golden/full");
    let mut checked = 0;
    for scene in std::fs::read_dir(&root).expect("golden/full") {
        let dir = scene.expect("entry").path();
        if !dir
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("couette-"))
        {
            continue;
        }
        for file in std::fs::read_dir(&dir).expect("scene dir") {
            let path = file.expect("entry").path();
            let text = std::fs::read_to_string(&path).expect("record");
            let record = suite::RunRecord::from_json(&text).expect("typed record");
            for s in record.stops.iter().filter(|s| s.result.stationary) {
                let d = &s.result.delta;
                let z = (d.mean - s.delta_set) / d.err;
                assert!(
                    d.err > 0.0 && z.abs() <= 4.0,
                    "{} segment {}: δ = {} ± {} against δ_set = {} (z = {z:.2})",
                    path.display(),
                    s.segment,
                    d.mean,
                    d.err,
                    s.delta_set
                );
                checked += 1;
            }
        }
    }
    assert!(
        checked >= 300,
        "only {checked} stationary stops in golden/full"
    );
}
