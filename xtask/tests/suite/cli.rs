//! The xtask's own command line: `--help` answers with the usage and exit 0;
//! a usage error is a message and exit 1, never a backtrace, whether or not
//! `RUST_BACKTRACE=1` is set in the user's shell.

use std::process::Command;

fn xtask(args: &[&str], backtrace: bool) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_xtask"));
    c.args(args);
    if backtrace {
        c.env("RUST_BACKTRACE", "1");
    } else {
        c.env_remove("RUST_BACKTRACE");
    }
    c.output().expect("xtask")
}

#[test]
fn help_prints_the_usage_of_every_task_or_of_one() {
    let all = xtask(&["--help"], false);
    assert!(all.status.success());
    let text = String::from_utf8_lossy(&all.stdout);
    for task in [
        "validate",
        "golden",
        "reference",
        "decks",
        "bench",
        "calibrate",
    ] {
        assert!(
            text.contains(&format!("cargo xtask {task} ")),
            "{task} missing: {text}"
        );
    }
    let one = xtask(&["calibrate", "--help"], true);
    assert!(one.status.success());
    let text = String::from_utf8_lossy(&one.stdout);
    assert!(
        text.contains("calibrate [--records DIR]") && !text.contains("validate"),
        "{text}"
    );
}

#[test]
fn a_usage_error_is_one_message_without_a_backtrace() {
    for backtrace in [false, true] {
        for args in [&["validate", "--bogus"][..], &["no-such-task"][..], &[][..]] {
            let out = xtask(args, backtrace);
            assert_eq!(out.status.code(), Some(1), "{args:?}");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(err.starts_with("Error: "), "{args:?}: {err}");
            assert!(err.contains("usage"), "{args:?}: {err}");
            assert!(
                !err.contains("backtrace"),
                "{args:?} RUST_BACKTRACE={backtrace}: {err}"
            );
        }
    }
}

/// A `--scene` that selects nothing, or a golden `--engine` that is not
/// one, is refused naming what it can be, instead of an empty validation
/// or blessing that passes.
#[test]
fn a_scene_filter_that_selects_nothing_and_an_unknown_engine_are_refused() {
    for args in [
        &["validate", "--scene", "couete", "--from-golden"][..],
        &["golden", "--bless", "--scene", "couete"][..],
    ] {
        let out = xtask(args, false);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--scene \"couete\" matches no scene of the quick tier")
                && err.contains("couette-p20-quick, couette-p30-quick"),
            "{args:?}: {err}"
        );
    }
    let out = xtask(&["golden", "--bless", "--engine", "lamps"], false);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--engine \"lamps\": expected native or lammps"),
        "{err}"
    );
}

/// `validate --from-golden` reports the committed records without running
/// them: the relaxation scene's checks come out of golden/quick in seconds,
/// and the report says where the records came from.
#[test]
fn from_golden_reports_the_committed_records_without_running_them() {
    let out = tempfile::tempdir().expect("tempdir");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let r = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .current_dir(&root)
        .args([
            "validate",
            "--from-golden",
            "--scene",
            "relax-p20-quick",
            "--out",
        ])
        .arg(out.path())
        .output()
        .expect("xtask");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let report = std::fs::read_to_string(out.path().join("report.md")).expect("report");
    assert!(report.contains("committed golden records of both engines"));
    let summary = std::fs::read_to_string(out.path().join("summary.json")).expect("summary");
    let checks: Vec<serde_json::Value> = serde_json::from_str(&summary).expect("json");
    assert!(!checks.is_empty(), "no checks");
    assert!(checks.iter().all(|c| c["scene"] == "relax-p20-quick"));
    assert!(
        !out.path().join("runs/relax-p20-quick").exists(),
        "nothing runs"
    );
}
