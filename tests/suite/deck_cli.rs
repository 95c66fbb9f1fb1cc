//! `granflow deck`: files written, a missing reference binary named with its
//! install command, and the engine's own ERROR line surfaced on failure.

use crate::common::*;
use granflow::reference::{run_deck, Engine};

#[test]
fn deck_writes_deck_and_data_file() {
    let tmp = tempfile::tempdir().expect("tempdir");
    granflow()
        .arg("deck")
        .arg(scene("verify/head-on.toml"))
        .args(["--engine", "lammps", "--out"])
        .arg(tmp.path())
        .assert()
        .success();
    let deck = std::fs::read_to_string(tmp.path().join("in.deck")).expect("deck");
    assert!(deck.contains("pair_style gran/hooke/history"));
    assert!(deck.contains("read_data data.grains"));
    assert!(tmp.path().join("data.grains").is_file());
}

#[test]
fn missing_binary_is_named_with_install_command() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let empty = tmp.path().join("empty-path");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let out = granflow()
        .env("PATH", &empty)
        .arg("deck")
        .arg(scene("verify/head-on.toml"))
        .args(["--engine", "lammps", "--run", "--out"])
        .arg(tmp.path().join("deck"))
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("`lmp` not found on PATH"), "{err}");
    assert!(err.contains("apt-get install -y lammps liggghts"), "{err}");
}

#[test]
fn wrong_engine_for_contact_model_is_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = granflow()
        .arg("deck")
        .arg(scene("verify/head-on.toml"))
        .args(["--engine", "liggghts", "--out"])
        .arg(tmp.path())
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("liggghts-hooke"));
}

#[test]
fn engine_error_line_and_status_are_surfaced() {
    if !require("lmp", "engine failure") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    std::fs::write(tmp.path().join("in.deck"), "units lj\nbogus_command 1 2\n").expect("deck");
    let err = run_deck(Engine::Lammps, tmp.path(), |_| {}).expect_err("must fail");
    let m = err.to_string();
    assert!(m.contains("ERROR: Unknown command"), "{m}");
    assert!(m.contains("exit status"), "{m}");
}
