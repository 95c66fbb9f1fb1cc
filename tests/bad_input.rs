//! Bad input through the binary (issue 8): each is a clear error naming the
//! file and the line or field with a hint, a non-zero exit, and nothing
//! already written is lost.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use predicates::prelude::*;

fn granflow() -> Command {
    Command::cargo_bin("granflow").expect("binary built")
}

const HEAD_ON: &str = "scenes/verify/head-on.toml";

fn variant(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(HEAD_ON).expect("scene");
    assert!(text.contains(from), "{from:?} not in the head-on scene");
    let p = dir.join(name);
    std::fs::write(&p, text.replacen(from, to, 1)).expect("write");
    p
}

/// `granflow check` and `granflow run` both refuse; stderr names the file
/// and every needle.
fn refused(scene: &Path, needles: &[&str]) {
    let file = scene
        .file_name()
        .expect("name")
        .to_string_lossy()
        .to_string();
    let dir = tempfile::tempdir().expect("tempdir");
    for args in [vec!["check"], vec!["run", "--quiet", "--out"]] {
        let mut cmd = granflow();
        cmd.args(&args);
        if args[0] == "run" {
            cmd.arg(dir.path().join("out"));
        }
        let mut a = cmd.arg(scene).assert().failure();
        a = a.stderr(predicate::str::contains(file.as_str()));
        for n in needles {
            a = a.stderr(predicate::str::contains(*n));
        }
    }
    assert!(
        !dir.path().join("out").exists(),
        "a refused scene creates no output directory"
    );
}

#[test]
fn malformed_toml_names_file_line_and_column() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = variant(dir.path(), "broken.toml", "dt = 1e-4", "dt = 1e-4 +");
    refused(&p, &["line", "column", "hint"]);
    let p = variant(dir.path(), "unclosed.toml", "[box]", "[box");
    refused(&p, &["line"]);
    let p = variant(dir.path(), "typed.toml", "lx = 10.0", "lx = \"ten\"");
    refused(&p, &["lx", "line"]);
}

#[test]
fn unknown_fields_are_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = variant(dir.path(), "unknown.toml", "[box]", "[box]\nlz = 3.0");
    refused(&p, &["lz", "hint"]);
    let p = variant(
        dir.path(),
        "unknown-list.toml",
        "vx = 1.0",
        "vx = 1.0\nvz = 2.0",
    );
    refused(&p, &["vz"]);
}

#[test]
fn impossible_values_name_the_field_and_a_fix() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cases: &[(&str, &str, &str, &[&str])] = &[
        (
            "vx = 1.0\n",
            "vx = 1.0\ndiameter = -1.0\n",
            "negative-radius.toml",
            &["grains.list[0].diameter", "> 0"],
        ),
        (
            "vx = 1.0\n",
            "vx = 1.0\ndiameter = 0.0\n",
            "zero-radius.toml",
            &["grains.list[0].diameter"],
        ),
        (
            "dt = 1e-4",
            "dt = 1e-4\np_ext = -5.0",
            "negative-pressure.toml",
            &["`p_ext`", "≥ 0"],
        ),
        (
            "[contact]\nmu = 0.0",
            "[contact]\nmu = 0.5\nkt = 2e6",
            "stiff-tangential.toml",
            &["`dt`", "tangential", "contact.kt"],
        ),
        (
            "[contact]",
            "[gravity]\n[contact]",
            "gravity-without-floor.toml",
            &["`gravity`", "walls.ylo"],
        ),
        (
            "x = 5.6",
            "x = 4.6",
            "deep-initial-overlap.toml",
            &["`grains.list[1]`", "overlaps grains.list[0]"],
        ),
    ];
    for (from, to, name, needles) in cases {
        let p = variant(dir.path(), name, from, to);
        refused(&p, needles);
    }
}

#[test]
fn box_smaller_than_a_grain_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = dir.path().join("tiny-box.toml");
    let text = |lx: f64, ly: f64| {
        format!(
            "dt = 1e-4\n[box]\nlx = {lx:?}\nly = {ly:?}\n[grains]\ncount = 1\n[walls]\nylo = 0.0\n\
             [[protocol]]\nkind = \"hold\"\nduration = 0.01\n"
        )
    };
    std::fs::write(&p, text(0.8, 10.0)).expect("write");
    refused(&p, &["`box.lx`", "minimum image"]);
    // the neighbour reach: 2·(2 r_max + skin) = 2.8 for r_max = 0.55
    // (Δr = 0.2), skin 0.3
    std::fs::write(&p, text(2.75, 10.0)).expect("write");
    refused(&p, &["`box.lx`", "2.8000", "neighbor.skin"]);
    std::fs::write(&p, text(2.85, 10.0)).expect("write");
    granflow().arg("check").arg(&p).assert().success();
    std::fs::write(&p, text(10.0, 0.8)).expect("write");
    refused(&p, &["`grains.region_y`", "thinner than one grain"]);
}

#[test]
fn overlapping_plates_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = dir.path().join("plates.toml");
    let text = std::fs::read_to_string("scenes/couette.toml")
        .expect("scene")
        .replace("y = 17.4", "y = 1.0");
    std::fs::write(&p, text).expect("write");
    refused(&p, &["`plates[1].y`", "overlaps plate"]);
}

#[test]
fn run_warns_about_dt_above_t_c_over_50() {
    let dir = tempfile::tempdir().expect("tempdir");
    granflow()
        .args(["run", "--quiet", HEAD_ON, "--steps", "10", "--out"])
        .arg(dir.path().join("out"))
        .assert()
        .success()
        .stderr(predicate::str::contains("warning: grain–grain"))
        .stderr(predicate::str::contains("49.7 steps per contact time"));
}

#[test]
fn bad_output_paths_are_clear_errors_and_lose_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    // missing parents are created (the README's `--out out/couette`)
    granflow()
        .args(["run", "--quiet", HEAD_ON, "--steps", "5", "--out"])
        .arg(dir.path().join("missing/parent/out"))
        .assert()
        .success();
    // a parent that is a file cannot be created
    let blocker = dir.path().join("blocker");
    std::fs::write(&blocker, b"keep").expect("write");
    granflow()
        .args(["run", "--quiet", HEAD_ON, "--out"])
        .arg(blocker.join("out"))
        .assert()
        .failure()
        .stderr(predicate::str::contains(
            "cannot create the output directory",
        ))
        .stderr(predicate::str::contains("hint"));
    assert_eq!(std::fs::read(&blocker).expect("file"), b"keep");
    // --out is a file
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"keep me").expect("write");
    granflow()
        .args(["run", "--quiet", HEAD_ON, "--out"])
        .arg(&file)
        .assert()
        .failure()
        .stderr(predicate::str::contains("not a directory"));
    assert_eq!(std::fs::read(&file).expect("file"), b"keep me");

    // a finished run, then: a bad scene, and a run whose dump cannot be
    // created; the finished run's files stay byte for byte
    let out = dir.path().join("done");
    granflow()
        .args(["run", "--quiet", HEAD_ON, "--out"])
        .arg(&out)
        .assert()
        .success();
    let snapshot = |d: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(d)
            .expect("dir")
            .map(|e| e.expect("entry").path())
            .filter(|p| p.is_file())
            .map(|p| {
                (
                    p.file_name().expect("name").to_string_lossy().to_string(),
                    std::fs::read(&p).expect("read"),
                )
            })
            .collect();
        v.sort();
        v
    };
    let before = snapshot(&out);
    let bad = variant(dir.path(), "bad.toml", "lx = 10.0", "lx = -1.0");
    granflow()
        .args(["run", "--quiet"])
        .arg(&bad)
        .arg("--out")
        .arg(&out)
        .assert()
        .failure()
        .stderr(predicate::str::contains("`box.lx`"));
    assert_eq!(before, snapshot(&out));
    // a directory where the dump's temporary file must go
    std::fs::create_dir(out.join("grains.dump.partial")).expect("mkdir");
    granflow()
        .args(["run", "--quiet", HEAD_ON, "--out"])
        .arg(&out)
        .assert()
        .failure()
        .stderr(predicate::str::contains("grains.dump.partial"));
    let after: Vec<(String, Vec<u8>)> = snapshot(&out)
        .into_iter()
        .filter(|(n, _)| !n.ends_with(".partial"))
        .collect();
    assert_eq!(before, after, "the finished run's files are intact");
}
