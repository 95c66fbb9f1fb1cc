//! Golden files in CI: a fresh native quick run of the Couette ramp (seed 1)
//! reproduces its golden record to round-off (the engine is deterministic;
//! src/compare/golden.rs), and with `lmp` present so does the LAMMPS run of
//! the same scene (same deck, same binary). `cargo xtask golden --check`
//! runs the whole quick set; `cargo xtask golden --bless` rewrites it.

mod common;

use std::path::Path;

use granflow::compare::golden::{diff_records, NATIVE_REL_TOL};
use granflow::compare::suite::{self, load_golden, Tier};

fn check(engine: &str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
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
