//! Bad input through the binary (docs/stability.md): each is a clear error naming the
//! file and the line or field with a hint, a non-zero exit, and nothing
//! already written is lost.

use std::path::{Path, PathBuf};

use crate::common::granflow;
use predicates::prelude::*;

const HEAD_ON: &str = "scenes/verify/head-on.toml";

fn variant(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(crate::common::repo(HEAD_ON)).expect("scene");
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
            &["`p_ext`", "> 0"],
        ),
        // P_ext is the unit of the plates' `pressure` and δ's denominator
        (
            "dt = 1e-4",
            "dt = 1e-4\np_ext = 0.0",
            "zero-pressure.toml",
            &["`p_ext`", "> 0"],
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
    let text = std::fs::read_to_string(crate::common::repo("scenes/couette.toml"))
        .expect("scene")
        .replace("y = 17.4", "y = 1.0");
    std::fs::write(&p, text).expect("write");
    refused(&p, &["`plates[1].y`", "overlaps plate"]);
}

/// Inputs the validation let through until 2026-12-24 (a read-only audit):
/// two plate names that become one deck group, a placement band that is not
/// finite or leaves a periodic box, ramp keys on a hold, a burst whose span
/// overflows.
#[test]
fn colliding_names_bad_bands_stray_ramp_keys_and_huge_bursts_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let couette =
        std::fs::read_to_string(crate::common::repo("scenes/couette.toml")).expect("scene");
    let write = |name: &str, text: String| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).expect("write");
        p
    };
    let names = couette
        .replace("name = \"bottom\"", "name = \"plate-a\"")
        .replace("name = \"top\"", "name = \"plate.a\"");
    refused(
        &write("names.toml", names),
        &["`plates[1].name`", "plate_plate_a", "rename one"],
    );
    let hold = |extra: &str| {
        format!(
            "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[grains]\ncount = 4\n{extra}\n[walls]\nylo = 0.0\n\
             [[protocol]]\nkind = \"hold\"\nduration = 0.01\n"
        )
    };
    refused(
        &write("nan-band.toml", hold("region_y = [1.0, nan]")),
        &["`grains.region_y`", "finite"],
    );
    let periodic = hold("region_y = [2.0, 40.0]")
        .replace("ly = 10.0\n", "ly = 10.0\nperiodic_y = true\n")
        .replace("[walls]\nylo = 0.0\n", "");
    refused(
        &write("band.toml", periodic),
        &["`grains.region_y`", "leaves the box"],
    );
    let to = hold("").replace("duration = 0.01\n", "duration = 0.01\nto = 0.3\n");
    refused(&write("to.toml", to), &["`protocol[0]`", "ramp keys"]);
    let burst = hold("").replace(
        "duration = 0.01\n",
        "duration = 0.01\ndump_every = 10\nburst = [3, 9223372036854775807]\n",
    );
    refused(&write("burst.toml", burst), &["`protocol[0].burst`"]);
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

// ---- silent wrong results, vague messages and panics: unknown or misspelt
// keys and choices, placement and listed grains, step and count values,
// backtraces, output paths that are not regular files, measuring against
// another scene or protocol, non-finite dump values ----

const COUETTE: &str = "scenes/couette.toml";

/// A 100-grain Couette cell with one short recorded hold (700 steps, 11
/// frames): fast enough to run in every test that needs a run directory.
fn small_couette(dir: &Path, name: &str, p_ext: &str) -> PathBuf {
    let text = std::fs::read_to_string(crate::common::repo(COUETTE)).expect("scene");
    let head = &text[..text.find("[[protocol]]").expect("protocol")];
    let scene = head
        .replace("count = 450", "count = 100")
        .replace("p_ext = 20.0", &format!("p_ext = {p_ext}"))
        + "[[protocol]]\nkind = \"settle\"\nduration = 0.02\n\n\
           [[protocol]]\nkind = \"hold\"\nduration = 0.05\ndelta = 0.2\ndump_every = 50\n";
    let p = dir.join(name);
    std::fs::write(&p, scene).expect("write");
    p
}

fn run_into(scene: &Path, out: &Path) {
    granflow()
        .args(["run", "--quiet"])
        .arg(scene)
        .arg("--out")
        .arg(out)
        .assert()
        .success();
}

fn couette_variant(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(crate::common::repo(COUETTE)).expect("scene");
    assert!(text.contains(from), "{from:?} not in the Couette scene");
    let p = dir.join(name);
    std::fs::write(&p, text.replacen(from, to, 1)).expect("write");
    p
}

#[test]
fn fixed_drive_with_an_unknown_key_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = couette_variant(
        dir.path(),
        "fixed.toml",
        "drive_y = { mode = \"fixed\" }",
        "drive_y = { mode = \"fixed\", value = 3.0 }",
    );
    refused(&p, &["unknown field `value`", "line 30"]);
}

#[test]
fn misspelt_choices_name_the_field_and_the_accepted_values() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = couette_variant(
        dir.path(),
        "place.toml",
        "width = 0.2",
        "width = 0.2\nplacement = \"rand\"",
    );
    refused(&p, &["placement", "`lattice` or `random`"]);
    let p = couette_variant(dir.path(), "kind.toml", "kind = \"ramp\"", "kind = \"rmp\"");
    refused(&p, &["kind", "`settle`, `hold`"]);
    let p = variant(
        dir.path(),
        "values.toml",
        "[contact]",
        "[output]\ncontact_values = \"singel\"\n[contact]",
    );
    refused(&p, &["contact_values", "`applied` or `single`"]);
    let p = variant(
        dir.path(),
        "model.toml",
        "[contact]",
        "[contact]\nmodel = \"hooke\"",
    );
    refused(&p, &["model", "`lammps-hooke` or `liggghts-hooke`"]);
}

#[test]
fn check_runs_the_placement_that_run_does() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = couette_variant(dir.path(), "crowded.toml", "count = 450", "count = 100000");
    refused(&p, &["grains.count", "do not fit"]);
    let p = couette_variant(
        dir.path(),
        "random.toml",
        "count = 450",
        "count = 1200\nplacement = \"random\"",
    );
    refused(&p, &["random placement could not place"]);
}

#[test]
fn listed_grains_must_fit_the_box_with_their_radius() {
    let dir = tempfile::tempdir().expect("tempdir");
    let text = std::fs::read_to_string(crate::common::repo(HEAD_ON)).expect("scene");
    let p = dir.path().join("flat.toml");
    std::fs::write(
        &p,
        text.replace("ly = 10.0", "ly = 0.5")
            .replace("y = 5.0", "y = 0.25"),
    )
    .expect("write");
    refused(&p, &["grains.list[0].y", "radius 0.5", "leaves the box"]);
    // the centre outside the box names the centre, not a radius of 0
    let p = variant(dir.path(), "centre.toml", "ly = 10.0", "ly = 0.5");
    refused(&p, &["grains.list[0].y", "the centre y = 5"]);
}

#[test]
fn listed_grain_deep_in_a_wall_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    // radius 0.5 at y = 0.2 above a floor at 0: 0.3 = 0.6 r into the wall
    let p = variant(
        dir.path(),
        "deep.toml",
        "[contact]",
        "[walls]\nylo = 0.0\n[contact]",
    );
    let text = std::fs::read_to_string(&p)
        .expect("scene")
        .replacen("y = 5.0", "y = 0.2", 1);
    std::fs::write(&p, text).expect("write");
    refused(&p, &["grains.list[0]", "0.60 r into the wall walls.ylo"]);
}

#[test]
fn missing_extends_target_names_extends_and_the_referring_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = dir.path().join("child.toml");
    std::fs::write(&p, "extends = \"nope.toml\"\n").expect("write");
    refused(
        &p,
        &["`extends = \"nope.toml\"`", "child.toml", "cannot read"],
    );
}

#[test]
fn huge_step_counts_print_short() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = variant(dir.path(), "tiny-dt.toml", "dt = 1e-4", "dt = 1e-300");
    let out = granflow()
        .arg("check")
        .arg(&p)
        .assert()
        .failure()
        .get_output()
        .clone();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(err.contains("2.000e299 steps"), "{err}");
    assert!(err.len() < 400, "{err}");
}

#[test]
fn negative_or_zero_counts_say_positive_integer() {
    for (flag, v) in [
        ("--steps", "-1"),
        ("--steps", "0"),
        ("--checkpoint-every", "-5"),
    ] {
        granflow()
            .args([
                "run",
                "--quiet",
                HEAD_ON,
                "--out",
                "/nonexistent/never",
                flag,
                v,
            ])
            .assert()
            .failure()
            .stderr(predicate::str::contains("must be a positive integer"))
            .stderr(predicate::str::contains("-- -1").not());
    }
}

#[test]
fn user_errors_print_no_backtrace_and_panics_keep_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = variant(dir.path(), "bad.toml", "lx = 10.0", "lx = -1.0");
    for backtrace in [Some("1"), Some("full"), None] {
        let mut cmd = granflow();
        match backtrace {
            Some(v) => cmd.env("RUST_BACKTRACE", v),
            None => cmd.env_remove("RUST_BACKTRACE"),
        };
        cmd.arg("check")
            .arg(&bad)
            .assert()
            .code(1)
            .stderr(predicate::str::contains("`box.lx`"))
            .stderr(predicate::str::contains("backtrace").not());
    }
    granflow()
        .env("RUST_BACKTRACE", "1")
        .args(["--panic-for-test", "check", HEAD_ON])
        .assert()
        .code(101)
        .stderr(predicate::str::contains("stack backtrace"));
    granflow()
        .env_remove("RUST_BACKTRACE")
        .args(["--panic-for-test", "check", HEAD_ON])
        .assert()
        .code(101)
        .stderr(predicate::str::contains("panicked"))
        .stderr(predicate::str::contains("RUST_BACKTRACE=1"));
}

#[test]
fn refused_placement_creates_no_output_directory() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = couette_variant(dir.path(), "crowded.toml", "count = 450", "count = 100000");
    let out = dir.path().join("out");
    granflow()
        .args(["run", "--quiet"])
        .arg(&p)
        .arg("--out")
        .arg(&out)
        .assert()
        .failure()
        .stderr(predicate::str::contains("do not fit"));
    assert!(!out.exists(), "a refused run creates no --out directory");
}

#[test]
fn new_run_refuses_a_directory_holding_an_interrupted_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    granflow()
        .args([
            "run",
            "--quiet",
            HEAD_ON,
            "--checkpoint-every",
            "100",
            "--abort-at-step",
            "300",
            "--out",
        ])
        .arg(&out)
        .assert()
        .failure();
    let checkpoint = std::fs::read(out.join("checkpoint.json")).expect("checkpoint");
    granflow()
        .args(["run", "--quiet", HEAD_ON, "--out"])
        .arg(&out)
        .assert()
        .failure()
        .stderr(predicate::str::contains("interrupted run"))
        .stderr(predicate::str::contains("--resume"))
        .stderr(predicate::str::contains("--force"));
    assert_eq!(
        std::fs::read(out.join("checkpoint.json")).expect("kept"),
        checkpoint
    );
    assert!(
        out.join("grains.dump.partial").exists(),
        "partial dumps kept"
    );
    granflow()
        .args(["run", "--quiet", HEAD_ON, "--force", "--out"])
        .arg(&out)
        .assert()
        .success();
    assert!(!out.join("checkpoint.json").exists());
    assert!(out.join("grains.dump").exists());
}

#[test]
fn named_outputs_refuse_devices_symlinks_and_directories() {
    let dir = tempfile::tempdir().expect("tempdir");
    let target = dir.path().join("target.txt");
    std::fs::write(&target, b"keep").expect("write");
    let link = dir.path().join("link");
    std::os::unix::fs::symlink(&target, &link).expect("symlink");
    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).expect("mkdir");
    for (path, what) in [
        (PathBuf::from("/dev/null"), "a character device"),
        (link.clone(), "a symbolic link"),
        (sub.clone(), "a directory"),
    ] {
        granflow()
            .args(["data", HEAD_ON, "--out"])
            .arg(&path)
            .assert()
            .failure()
            .stderr(predicate::str::contains(what))
            .stderr(predicate::str::contains("not a regular file"));
    }
    assert!(std::fs::symlink_metadata(&link)
        .expect("link")
        .file_type()
        .is_symlink());
    assert_eq!(std::fs::read(&target).expect("target"), b"keep");
    assert!(std::fs::metadata("/dev/null")
        .expect("null")
        .file_type()
        .is_char_device_like());
    // measure --out and deck --out onto such paths are refused alike
    let run = dir.path().join("run");
    run_into(&small_couette(dir.path(), "small.toml", "20.0"), &run);
    granflow()
        .arg("measure")
        .arg(&run)
        .arg("--out")
        .arg(&link)
        .assert()
        .failure()
        .stderr(predicate::str::contains("a symbolic link"));
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"keep me").expect("write");
    granflow()
        .args(["deck", HEAD_ON, "--out"])
        .arg(&file)
        .assert()
        .failure()
        .stderr(predicate::str::contains("exists and is not a directory"));
    assert_eq!(std::fs::read(&file).expect("file"), b"keep me");
}

/// `is_char_device` without importing the unix trait at every call.
trait CharDevice {
    fn is_char_device_like(&self) -> bool;
}

impl CharDevice for std::fs::FileType {
    fn is_char_device_like(&self) -> bool {
        use std::os::unix::fs::FileTypeExt;
        self.is_char_device()
    }
}

#[test]
fn measure_refuses_a_scene_that_differs_from_the_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    run_into(&small_couette(dir.path(), "small.toml", "20.0"), &run);
    let p40 = small_couette(dir.path(), "p40.toml", "40.0");
    granflow()
        .arg("measure")
        .arg(&run)
        .arg("--scene")
        .arg(&p40)
        .assert()
        .failure()
        .stderr(predicate::str::contains("p_ext"))
        .stderr(predicate::str::contains(
            "differs from the scene the run recorded",
        ));
    granflow()
        .arg("measure")
        .arg(&run)
        .args(["--scene", HEAD_ON])
        .assert()
        .failure()
        .stderr(predicate::str::contains("segments"));
    // without the run's own record, the dumps are checked against the scene
    std::fs::remove_file(run.join("scene.toml")).expect("rm");
    std::fs::remove_file(run.join("protocol.json")).expect("rm");
    granflow()
        .arg("measure")
        .arg(&run)
        .args(["--scene", HEAD_ON])
        .assert()
        .failure()
        .stderr(predicate::str::contains("grains.dump"))
        .stderr(predicate::str::contains("200 grains"));
    let thick = couette_variant(dir.path(), "other-box.toml", "ly = 18.0", "ly = 19.0");
    let thick_small = {
        let t = std::fs::read_to_string(small_couette(dir.path(), "s.toml", "20.0")).expect("s");
        let p = dir.path().join("taller.toml");
        std::fs::write(&p, t.replace("ly = 18.0", "ly = 19.0")).expect("write");
        let _ = thick;
        p
    };
    granflow()
        .arg("measure")
        .arg(&run)
        .arg("--scene")
        .arg(&thick_small)
        .assert()
        .failure()
        .stderr(predicate::str::contains("box y"));
}

#[test]
fn measure_refuses_the_protocol_record_of_another_protocol() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    let scene = small_couette(dir.path(), "small.toml", "20.0");
    run_into(&scene, &run);
    std::fs::remove_file(run.join("scene.toml")).expect("rm");
    let other = dir.path().join("other.toml");
    let text = std::fs::read_to_string(&scene).expect("scene");
    std::fs::write(&other, text.replace("duration = 0.05", "duration = 0.06")).expect("write");
    granflow()
        .arg("measure")
        .arg(&run)
        .arg("--scene")
        .arg(&other)
        .assert()
        .failure()
        .stderr(predicate::str::contains("protocol.json"))
        .stderr(predicate::str::contains("segment 1 differs"));
}

#[test]
fn measure_says_there_are_no_dumps_or_how_to_finish_an_interrupted_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).expect("mkdir");
    granflow()
        .arg("measure")
        .arg(&empty)
        .assert()
        .failure()
        .stderr(predicate::str::contains("no dumps here"))
        .stderr(predicate::str::contains("pass --scene").not());
    let out = dir.path().join("cut");
    granflow()
        .args([
            "run",
            "--quiet",
            HEAD_ON,
            "--checkpoint-every",
            "100",
            "--abort-at-step",
            "300",
            "--out",
        ])
        .arg(&out)
        .assert()
        .failure();
    granflow()
        .arg("measure")
        .arg(&out)
        .assert()
        .failure()
        .stderr(predicate::str::contains("--resume"));
    std::fs::remove_file(out.join("checkpoint.json")).expect("rm");
    granflow()
        .arg("measure")
        .arg(&out)
        .assert()
        .failure()
        .stderr(predicate::str::contains("granflow salvage"));
}

/// A copy of a run directory's dump with one line edited.
fn edit_dump(run: &Path, name: &str, edit: impl Fn(&mut Vec<String>)) {
    let p = run.join(name);
    let mut lines: Vec<String> = std::fs::read_to_string(&p)
        .expect("dump")
        .lines()
        .map(String::from)
        .collect();
    edit(&mut lines);
    std::fs::write(&p, lines.join("\n") + "\n").expect("write");
}

/// `measure` of `run` with field `col` of the first grain row (line 10 of
/// grains.dump) replaced by `value(old)` fails, stderr holding `needles`.
fn measure_refuses_row_edit(
    run: &Path,
    col: usize,
    value: &dyn Fn(&str) -> String,
    needles: &[&str],
) {
    edit_dump(run, "grains.dump", |l| {
        let mut v: Vec<String> = l[9].split(' ').map(String::from).collect();
        v[col] = value(&v[col]);
        l[9] = v.join(" ");
    });
    let mut a = granflow().arg("measure").arg(run).assert().failure();
    for n in needles {
        a = a.stderr(predicate::str::contains(*n));
    }
}

/// A dump that lost its last frame is named, with the other dump's frame
/// that has no partner and the fix.
#[test]
fn dumps_of_different_lengths_name_the_shorter_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    run_into(&small_couette(dir.path(), "small.toml", "20.0"), &run);
    for (short, long) in [
        ("contacts.dump", "grains.dump"),
        ("grains.dump", "contacts.dump"),
    ] {
        let cut = dir.path().join(format!("cut-{short}"));
        std::fs::create_dir(&cut).expect("mkdir");
        for e in std::fs::read_dir(&run).expect("dir") {
            let p = e.expect("entry").path();
            std::fs::copy(&p, cut.join(p.file_name().expect("name"))).expect("copy");
        }
        let last = std::fs::read_to_string(run.join(long)).expect("dump");
        let line = last.lines().count()
            - last
                .lines()
                .rev()
                .position(|l| l == "ITEM: TIMESTEP")
                .expect("frame");
        let step: String = last.lines().nth(line).expect("step").to_string();
        edit_dump(&cut, short, |l| {
            let k = l
                .iter()
                .rposition(|l| l == "ITEM: TIMESTEP")
                .expect("frame");
            l.truncate(k);
        });
        let needles = [
            format!("{short}: ends after 10 frames (the last at step "),
            format!("{long} has a frame at step {step}, line {line}"),
            "granflow salvage".to_string(),
        ];
        let mut a = granflow().arg("measure").arg(&cut).assert().failure();
        for n in &needles {
            a = a.stderr(predicate::str::contains(n.as_str()));
        }
    }
}

#[test]
fn non_finite_dump_values_are_refused_naming_file_line_and_column() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    run_into(&small_couette(dir.path(), "small.toml", "20.0"), &run);
    for bad in ["nan", "inf", "-nan"] {
        let needles = ["grains.dump:10", "column 3 (`x`)", "non-finite"];
        measure_refuses_row_edit(&run, 2, &|_| bad.to_string(), &needles);
    }
}

/// A fractional id (a corrupted id column) would truncate onto a valid id.
#[test]
fn fractional_dump_ids_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    run_into(&small_couette(dir.path(), "small.toml", "20.0"), &run);
    let needles = ["grains.dump", "not a whole number"];
    measure_refuses_row_edit(&run, 0, &|id| format!("{id}.5"), &needles);
}

#[test]
fn header_only_column_swap_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    run_into(&small_couette(dir.path(), "small.toml", "20.0"), &run);
    for (a, b) in [("x", "vx"), ("radius", "mass"), ("y", "vy"), ("x", "y")] {
        let fresh = dir.path().join(format!("swap-{a}-{b}"));
        std::fs::create_dir(&fresh).expect("mkdir");
        for f in [
            "grains.dump",
            "contacts.dump",
            "scene.toml",
            "protocol.json",
        ] {
            std::fs::copy(run.join(f), fresh.join(f)).expect("copy");
        }
        edit_dump(&fresh, "grains.dump", |l| {
            for line in l.iter_mut().filter(|s| s.starts_with("ITEM: ATOMS")) {
                let swapped: Vec<&str> = line
                    .split(' ')
                    .map(|c| {
                        if c == a {
                            b
                        } else if c == b {
                            a
                        } else {
                            c
                        }
                    })
                    .collect();
                *line = swapped.join(" ");
            }
        });
        granflow()
            .arg("measure")
            .arg(&fresh)
            .assert()
            .failure()
            .stderr(predicate::str::contains("grains.dump"))
            .stderr(predicate::str::contains("columns swapped"));
    }
}

#[test]
fn frame_missing_a_row_says_fewer_rows_than_its_header() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    run_into(&small_couette(dir.path(), "small.toml", "20.0"), &run);
    // the first frame's last row (line 9 + 200)
    edit_dump(&run, "grains.dump", |l| {
        l.remove(208);
    });
    granflow()
        .arg("measure")
        .arg(&run)
        .assert()
        .failure()
        .stderr(predicate::str::contains("grains.dump:209"))
        .stderr(predicate::str::contains(
            "199 rows, fewer than the 200 its header announces",
        ));
}

#[test]
fn theory_layer_refuses_bad_parameters_before_making_its_directory() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("layer");
    for (args, needle) in [
        (
            vec!["--d", "inf"],
            "--d must be a finite number > 0, got inf",
        ),
        (vec!["--d", "1e-12"], "above the limit of 200000"),
        (vec!["--d", "0.002"], "use --n"),
        (
            vec!["--d", "5", "--n", "3000000000"],
            "exceed the limit of 200000",
        ),
        (
            vec!["--d", "5", "--n", "10000000"],
            "exceed the limit of 200000",
        ),
        (
            vec!["--d", "5", "--p-ext", "nan"],
            "--p-ext must be a finite number",
        ),
    ] {
        let mut cmd = granflow();
        cmd.args(["theory", "layer", "--v", "5"]);
        if !args.contains(&"--p-ext") {
            cmd.args(["--p-ext", "50"]);
        }
        let start = std::time::Instant::now();
        cmd.args(&args)
            .arg("--out")
            .arg(&out)
            .assert()
            .failure()
            .stderr(predicate::str::contains(needle));
        assert!(
            start.elapsed().as_secs_f64() < 10.0,
            "{args:?} refused at once"
        );
        assert!(!out.exists(), "{args:?}: no output directory");
    }
    // the drive: positive and finite, and one of the three given
    for (args, needle) in [
        (vec!["--v", "0"], "--v must be a finite number > 0"),
        (vec!["--v=-5"], "--v must be a finite number > 0"),
        (vec!["--force=-750"], "--force must be a finite number > 0"),
        (vec!["--tau", "inf"], "--tau must be a finite number > 0"),
        (vec![], "required arguments were not provided"),
    ] {
        granflow()
            .args(["theory", "layer", "--d", "5", "--p-ext", "50"])
            .args(&args)
            .arg("--out")
            .arg(&out)
            .assert()
            .failure()
            .stderr(predicate::str::contains(needle));
        assert!(!out.exists(), "{args:?}: no output directory");
    }
}

#[test]
fn scene_too_large_for_the_memory_is_refused_before_allocation() {
    let dir = tempfile::tempdir().expect("tempdir");
    // 3e6 grains (≈ 1.1 GiB of state) under a 700 MB address-space limit
    let p = couette_variant(dir.path(), "huge.toml", "count = 450", "count = 3000000");
    let text = std::fs::read_to_string(&p)
        .expect("scene")
        .replace("lx = 50.0", "lx = 3000.0")
        .replace("ly = 18.0", "ly = 2000.0");
    std::fs::write(&p, text).expect("write");
    let bin = crate::common::bin();
    let out = dir.path().join("out");
    for cmd in ["run --quiet", "check", "data"] {
        let target = match cmd {
            "run --quiet" => format!(" --out {}", out.display()),
            "data" => format!(" --out {}", out.display()),
            _ => String::new(),
        };
        let script = format!(
            "ulimit -v 700000; exec {} {cmd} {}{target}",
            bin.display(),
            p.display()
        );
        let o = std::process::Command::new("sh")
            .args(["-c", &script])
            .output()
            .expect("sh");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{cmd}: {err}");
        assert!(err.contains("huge.toml"), "{err}");
        assert!(err.contains("MiB of engine state, more than"), "{err}");
        assert!(!out.exists(), "{cmd}: nothing written");
    }
}
