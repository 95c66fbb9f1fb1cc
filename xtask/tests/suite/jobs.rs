//! The statistical tier as independent jobs, end to end on a tiny set: emit
//! the jobs, run them with a plain shell loop through the emitted command,
//! collect and report. Needs `lmp` (skips with a reason when it is missing,
//! fails instead with GRANFLOW_REQUIRE_LAMMPS=1).

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

fn lmp_on_path() -> bool {
    std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join("lmp").is_file()))
}

fn xtask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .current_dir(root())
        .args(args)
        .output()
        .expect("xtask")
}

#[test]
fn emitted_jobs_run_by_a_shell_loop_are_collected_into_a_report() {
    if !lmp_on_path() {
        assert!(
            std::env::var("GRANFLOW_REQUIRE_LAMMPS").as_deref() != Ok("1"),
            "lmp not found on PATH and GRANFLOW_REQUIRE_LAMMPS=1; install it with `apt-get install -y lammps liggghts`"
        );
        eprintln!("skipped: lmp not found on PATH (emitted jobs round trip)");
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let set = tmp.path().join("set.toml");
    let scene = root().join("tests/scenes/tiny-ramp.toml");
    std::fs::write(
        &set,
        format!(
            "[[scene]]\nname = \"tiny-ramp\"\npath = {:?}\nkind = \"ramp\"\nseeds = [1, 2]\n",
            scene.display().to_string()
        ),
    )
    .expect("set");
    let (set, jobs, out) = (
        set.to_string_lossy().to_string(),
        tmp.path().join("jobs"),
        tmp.path().join("report"),
    );
    let (jobs_s, out_s) = (
        jobs.to_string_lossy().to_string(),
        out.to_string_lossy().to_string(),
    );
    let emit = xtask(&["validate", "--full", "--set", &set, "--emit-jobs", &jobs_s]);
    assert!(
        emit.status.success(),
        "{}",
        String::from_utf8_lossy(&emit.stderr)
    );
    let list = std::fs::read_to_string(jobs.join("jobs.tsv")).expect("jobs.tsv");
    let lines: Vec<&str> = list.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(lines.len(), 4, "2 seeds × 2 engines:\n{list}");
    let slurm = std::fs::read_to_string(jobs.join("slurm.sh")).expect("slurm.sh");
    assert!(
        slurm.contains("#SBATCH --array=0-3") && slurm.contains("--run-job"),
        "{slurm}"
    );

    // before the jobs ran there is nothing to collect
    let early = xtask(&[
        "validate",
        "--collect",
        &jobs_s,
        "--out",
        &out_s,
        "--scene",
        "tiny",
    ]);
    assert!(!early.status.success());
    assert!(String::from_utf8_lossy(&early.stderr).contains("no record"));

    let lp = Command::new("sh")
        .current_dir(root())
        .arg("-c")
        .arg(r#"for k in 0 1 2 3; do "$X" validate --run-job "$D" "$k" || exit 1; done"#)
        .env("X", env!("CARGO_BIN_EXE_xtask"))
        .env("D", &jobs_s)
        .output()
        .expect("shell loop");
    assert!(
        lp.status.success(),
        "{}",
        String::from_utf8_lossy(&lp.stderr)
    );
    for seed in [1, 2] {
        for e in ["native", "lammps"] {
            let r = jobs.join(format!("runs/tiny-ramp/s{seed}/{e}/record.json"));
            assert!(r.is_file(), "{}", r.display());
        }
    }

    // a failing check exits non-zero after the report: the report is what counts
    let _ = xtask(&[
        "validate",
        "--collect",
        &jobs_s,
        "--out",
        &out_s,
        "--scene",
        "tiny",
    ]);
    let summary = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    let v: serde_json::Value = serde_json::from_str(&summary).expect("json");
    let checks = v
        .as_array()
        .or_else(|| v.get("checks").and_then(|c| c.as_array()))
        .expect("checks");
    let tiny = checks
        .iter()
        .filter(|c| c.get("scene").and_then(|s| s.as_str()) == Some("tiny-ramp"))
        .count();
    assert!(
        tiny >= 3 * 5,
        "every stop's quantities checked: {tiny} checks"
    );
}
