//! The `granflow` binary end to end (assert_cmd + tempfile).

use std::path::Path;

use assert_cmd::Command;
use predicates::prelude::*;

fn granflow() -> Command {
    Command::cargo_bin("granflow").expect("binary built")
}

/// A 1000-grain cell between two plates, compressed and sheared: dense
/// enough (> 2048 candidate pairs) to take the parallel force path.
const SHEARED_1000: &str = r#"
name = "sheared-1000"
dt = 1e-4
seed = 42
[box]
lx = 40.0
ly = 31.0
[grains]
count = 1000
velocity = 0.5
[[plates]]
name = "bottom"
y = 0.5
diameter = 1.0
drive_x = { mode = "force", per_delta = -800.0 }
drive_y = { mode = "fixed" }
[[plates]]
name = "top"
y = 30.4
diameter = 1.0
drive_x = { mode = "force", per_delta = 800.0 }
drive_y = { mode = "force", force = -800.0 }
[[protocol]]
kind = "hold"
duration = 0.2
delta = 0.3
dump_every = 500
"#;

#[test]
fn check_prints_contact_times() {
    granflow()
        .args(["check", "scenes/verify/head-on.toml"])
        .assert()
        .success()
        .stdout(predicate::str::contains("grain–grain"))
        .stdout(predicate::str::contains("4.971179e-3"))
        .stdout(predicate::str::contains("0.883133"));
}

#[test]
fn every_shipped_scene_validates() {
    for entry in [
        "scenes",
        "scenes/verify",
        "scenes/bench",
        "scenes/letter",
        "scenes/letter/quick",
    ] {
        for f in std::fs::read_dir(entry).expect("scenes dir") {
            let p = f.expect("entry").path();
            if p.extension().is_some_and(|e| e == "toml") {
                granflow().arg("check").arg(&p).assert().success();
            }
        }
    }
}

#[test]
fn unknown_key_names_the_key_and_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("typo.toml");
    let text = std::fs::read_to_string("scenes/verify/head-on.toml")
        .expect("scene")
        .replace("[contact]", "[contact]\nkn_typo = 3.0");
    std::fs::write(&path, text).expect("write");
    granflow()
        .arg("check")
        .arg(&path)
        .assert()
        .failure()
        .stderr(predicate::str::contains("typo.toml"))
        .stderr(predicate::str::contains("kn_typo"));
}

#[test]
fn impossible_values_name_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cases = [
        ("[contact]", "[contact]\nkn = -1.0", "contact.kn"),
        ("dt = 1e-4", "dt = 1e-2", "dt"),
        ("[contact]", "[contact]\nkt = 0.0", "contact.kt"),
        ("diameter = 1.0\n", "diameter = 0.0\n", "grains.diameter"),
    ];
    for (from, to, field) in cases {
        let path = dir.path().join("bad.toml");
        let text = std::fs::read_to_string("scenes/verify/head-on.toml")
            .expect("scene")
            .replacen(from, to, 1);
        std::fs::write(&path, text).expect("write");
        granflow()
            .arg("check")
            .arg(&path)
            .assert()
            .failure()
            .stderr(predicate::str::contains(format!("`{field}`")));
    }
}

#[test]
fn run_with_steps_writes_complete_output_with_final_frame() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");
    granflow()
        .args([
            "run",
            "scenes/couette.toml",
            "--steps",
            "150",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .assert()
        .success()
        .stdout(predicate::str::contains("stopped early"));
    for f in [
        "grains.dump",
        "contacts.dump",
        "thermo.txt",
        "summary.json",
        "protocol.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let dump = std::fs::read_to_string(out.join("grains.dump")).expect("dump");
    assert!(
        dump.contains("ITEM: TIMESTEP\n150\n"),
        "final frame at step 150 missing"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert_eq!(summary["steps"], 150);
    assert_eq!(summary["truncated"], true);
    // no temporary files left behind
    for e in std::fs::read_dir(&out).expect("dir") {
        let name = e.expect("entry").file_name();
        assert!(!name.to_string_lossy().ends_with(".partial"));
    }
}

fn run_threads(scene: &Path, threads: usize, out: &Path) {
    run_with(scene, threads, out, false);
}

/// `granflow run` with `threads`; `scalar`: with GRANFLOW_SCALAR (no vector
/// kernels).
fn run_with(scene: &Path, threads: usize, out: &Path, scalar: bool) {
    let mut cmd = granflow();
    if scalar {
        cmd.env("GRANFLOW_SCALAR", "1");
    }
    cmd.args(["--threads", &threads.to_string(), "run", "--quiet"])
        .arg(scene)
        .arg("--out")
        .arg(out)
        .assert()
        .success();
}

#[test]
fn output_is_byte_identical_for_one_and_two_threads_and_scalar_kernels() {
    let dir = tempfile::tempdir().expect("tempdir");
    // also with gravity: the parallel gather adds it (the serial path after
    // the pair sums)
    let with_gravity = SHEARED_1000.replacen("[[plates]]", "[gravity]\ng = 0.5\n\n[[plates]]", 1);
    // and with walls instead of plates: the parallel gather adds the wall
    // forces grain by grain before the final half kick (grains fall onto
    // the floor under strong gravity)
    let plates = SHEARED_1000.find("[[plates]]").expect("plates");
    let protocol = SHEARED_1000.find("[[protocol]]").expect("protocol");
    let with_walls = format!(
        "{}[gravity]\ng = 200.0\n[walls]\nylo = 0.0\nyhi = 31.0\n{}",
        &SHEARED_1000[..plates],
        &SHEARED_1000[protocol..]
    );
    for (name, text) in [
        ("sheared", SHEARED_1000),
        ("gravity", with_gravity.as_str()),
        ("walls", with_walls.as_str()),
    ] {
        let scene = dir.path().join(format!("{name}.toml"));
        std::fs::write(&scene, text).expect("write");
        let (a, b) = (
            dir.path().join(format!("{name}-t1")),
            dir.path().join(format!("{name}-t2")),
        );
        run_threads(&scene, 1, &a);
        run_threads(&scene, 2, &b);
        // and the scalar code throughout (the vector kernels claim its bits)
        let c = dir.path().join(format!("{name}-scalar"));
        run_with(&scene, 1, &c, true);
        for f in ["grains.dump", "contacts.dump", "thermo.txt"] {
            let x = std::fs::read(a.join(f)).expect("read");
            let y = std::fs::read(b.join(f)).expect("read");
            let z = std::fs::read(c.join(f)).expect("read");
            assert!(!x.is_empty());
            assert!(x == y, "{name}: {f} differs between 1 and 2 threads");
            assert!(
                x == z,
                "{name}: {f} differs between the vector and the scalar kernels"
            );
        }
    }
    let summary_of = |d: &std::path::Path| -> granflow::run::RunSummary {
        serde_json::from_slice(&std::fs::read(d.join("summary.json")).expect("summary"))
            .expect("summary.json is a RunSummary")
    };
    let one = summary_of(&dir.path().join("sheared-t1"));
    let pairs = one.final_pairs;
    assert!(
        pairs >= granflow::engine::PARALLEL_PAIRS,
        "scene too sparse to exercise the parallel force path ({pairs} pairs)"
    );
    // neighbour builds after the first run in parallel too
    let rebuilds = one.rebuilds;
    assert!(rebuilds >= 3, "only {rebuilds} neighbour builds");
    // summary.json says how many steps took the team's paths: none on one
    // thread; on two, all of them unless the host was busy (the governor
    // then picks one thread; engine::tests force both paths)
    let two = summary_of(&dir.path().join("sheared-t2"));
    assert_eq!(one.team_steps, 0, "a run on one thread has no team");
    assert!(two.team_steps <= two.steps, "{} team steps", two.team_steps);
    if two.team_steps == 0 {
        eprintln!("note: the 2-thread run took the serial paths (a busy host)");
    }
}

#[test]
fn dumps_round_trip_f64_exactly() {
    use granflow::engine::System;
    use granflow::scene::Scene;
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");
    granflow()
        .args([
            "run",
            "scenes/verify/oblique.toml",
            "--steps",
            "1234",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .assert()
        .success();
    let sc = Scene::load(Path::new("scenes/verify/oblique.toml")).expect("scene");
    let mut sys = System::new(&sc).expect("state");
    sys.setup(0.0);
    for _ in 0..1234 {
        sys.step();
    }
    let dump = std::fs::read_to_string(out.join("grains.dump")).expect("dump");
    let last = dump.rsplit("ITEM: ATOMS").next().expect("frame");
    let rows: Vec<Vec<f64>> = last
        .lines()
        .skip(1)
        .map(|l| {
            l.split_whitespace()
                .map(|t| t.parse().expect("number"))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 2);
    for (i, row) in rows.iter().enumerate() {
        let g = &sys.grains;
        let expect = [
            g.x[i].x,
            g.x[i].y,
            g.v[i].x,
            g.v[i].y,
            g.omega[i],
            g.f[i].x,
            g.f[i].y,
            g.torque[i],
        ];
        let got = [
            row[2], row[3], row[4], row[5], row[6], row[9], row[10], row[11],
        ];
        for (e, r) in expect.iter().zip(got) {
            assert_eq!(e.to_bits(), r.to_bits(), "grain {i}: {e} vs {r}");
        }
    }
}

#[test]
fn theory_layer_case_a_and_bifurcation_write_results() {
    let dir = tempfile::tempdir().expect("tempdir");
    granflow()
        .args([
            "theory", "layer", "--p-ext", "50", "--v", "5", "--d", "5", "--out",
        ])
        .arg(dir.path())
        .assert()
        .success();
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("layer.json")).expect("json"),
    )
    .expect("valid json");
    let tau = v["solutions"][0]["tau"].as_f64().expect("tau");
    // a regression value, not an independent reference: this code's case (a)
    // with the Letter's F and D = 5 gave τ = 15.44 (docs/theory.md); the
    // solver itself is tested against a manufactured solution and its
    // refinement order (src/theory/convergence.rs), the transient's long-time
    // limit (src/theory/transient.rs) and the closed-form thresholds
    // (src/theory/homogeneous.rs). This test is the CLI's plumbing: the
    // command writes the solution the library computes
    assert!((tau - 15.44).abs() < 0.01, "tau = {tau}");
    granflow()
        .args(["theory", "bifurcation", "--out"])
        .arg(dir.path())
        .assert()
        .success();
    assert!(dir.path().join("branches.csv").exists());
    // the plots are complete PNGs (signature, IHDR of 800 × 560), no
    // temporary file is left behind
    for name in ["bifurcation.png", "layer_rho.png", "layer_vx.png"] {
        let bytes = std::fs::read(dir.path().join(name)).expect(name);
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name} is not a PNG");
        assert_eq!(
            u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]),
            800
        );
        assert_eq!(
            u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]),
            560
        );
        assert_eq!(
            &bytes[bytes.len() - 8..bytes.len() - 4],
            b"IEND",
            "{name} truncated"
        );
    }
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .expect("dir")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}
