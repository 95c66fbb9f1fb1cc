//! Checkpoint/restart and killed runs through the binary (docs/stability.md):
//! a run interrupted (abort or SIGKILL) and resumed with `--resume` writes
//! byte-identical dumps, thermo and protocol to an uninterrupted run.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::common::granflow;
use predicates::prelude::*;

/// A small sheared cell: settle 500 steps, then two ramp stops of
/// 300 settle + 300 record steps (segments end at 500, 800, 1100, 1400, 1700).
const SMALL: &str = r#"
name = "restart-small"
dt = 1e-4
seed = 7
p_ext = 20.0
[box]
lx = 16.0
ly = 10.0
[grains]
count = 60
velocity = 0.5
[[plates]]
name = "bottom"
y = 0.5
diameter = 1.0
drive_x = { mode = "force", shear = -1.0 }
drive_y = { mode = "fixed" }
[[plates]]
name = "top"
y = 9.4
diameter = 1.0
drive_x = { mode = "force", shear = 1.0 }
drive_y = { mode = "force", pressure = -1.0 }
[[protocol]]
kind = "settle"
duration = 0.05
thermo_every = 100
[[protocol]]
kind = "ramp"
deltas = [0.1, 0.3]
settle = 0.03
record = 0.03
dump_every = 50
thermo_every = 100
"#;

fn write_scene(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write scene");
    p
}

fn run(scene: &Path, out: &Path, extra: &[&str]) -> assert_cmd::assert::Assert {
    granflow()
        .args(["run", "--quiet"])
        .arg(scene)
        .arg("--out")
        .arg(out)
        .args(extra)
        .assert()
}

const COMPARED: [&str; 5] = [
    "grains.dump",
    "contacts.dump",
    "thermo.txt",
    "frames.idx",
    "protocol.json",
];

fn assert_identical(a: &Path, b: &Path) {
    for f in COMPARED {
        let x = std::fs::read(a.join(f)).unwrap_or_else(|e| panic!("{f} in {}: {e}", a.display()));
        let y = std::fs::read(b.join(f)).unwrap_or_else(|e| panic!("{f} in {}: {e}", b.display()));
        assert!(!x.is_empty(), "{f} empty");
        assert!(
            x == y,
            "{f} differs between the uninterrupted and the resumed run"
        );
    }
}

#[test]
fn resume_after_abort_mid_segment_and_at_segment_end_is_byte_identical() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = write_scene(dir.path(), "small.toml", SMALL);
    let reference = dir.path().join("reference");
    run(&scene, &reference, &[]).success();
    // the same run with checkpoints is unchanged by them
    let with_cp = dir.path().join("with-checkpoints");
    run(&scene, &with_cp, &["--checkpoint-every", "250"]).success();
    assert_identical(&reference, &with_cp);
    assert!(
        !with_cp.join("checkpoint.json").exists(),
        "a finished run keeps no checkpoint"
    );

    // (abort step, last checkpoint): 1050 → 1000, 200 steps into a record
    // segment with frames after the checkpoint that must be cut; 520 → 500,
    // the end of the first segment (the next one starts with its setup).
    for abort in ["1050", "520"] {
        let out = dir.path().join(format!("aborted-{abort}"));
        run(
            &scene,
            &out,
            &["--checkpoint-every", "250", "--abort-at-step", abort],
        )
        .failure();
        assert!(out.join("checkpoint.json").exists());
        assert!(
            !out.join("grains.dump").exists(),
            "an aborted run leaves no file under its final name"
        );
        assert!(out.join("grains.dump.partial").exists());
        run(&scene, &out, &["--resume", "--checkpoint-every", "250"]).success();
        assert_identical(&reference, &out);
        for e in std::fs::read_dir(&out).expect("dir") {
            let name = e.expect("entry").file_name();
            assert!(
                !name.to_string_lossy().ends_with(".partial"),
                "{name:?} left behind"
            );
        }
    }
}

#[test]
fn resume_with_steps_limit_at_a_segment_end_is_byte_identical() {
    // --steps 800 ends exactly at the end of the second segment, where the
    // checkpoint is taken
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = write_scene(dir.path(), "small.toml", SMALL);
    let reference = dir.path().join("reference");
    run(&scene, &reference, &["--steps", "800"]).success();
    let out = dir.path().join("aborted");
    run(
        &scene,
        &out,
        &[
            "--steps",
            "800",
            "--checkpoint-every",
            "400",
            "--abort-at-step",
            "800",
        ],
    )
    .failure();
    run(&scene, &out, &["--steps", "800", "--resume"]).success();
    assert_identical(&reference, &out);
}

#[test]
fn resume_refuses_another_scene_a_missing_checkpoint_and_a_finished_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = write_scene(dir.path(), "small.toml", SMALL);
    let out = dir.path().join("run");
    run(
        &scene,
        &out,
        &["--checkpoint-every", "250", "--abort-at-step", "600"],
    )
    .failure();
    let other = write_scene(
        dir.path(),
        "other.toml",
        &SMALL.replace("p_ext = 20.0", "p_ext = 30.0"),
    );
    run(&other, &out, &["--resume"])
        .failure()
        .stderr(predicate::str::contains("checkpoint.json"))
        .stderr(predicate::str::contains("hash"))
        .stderr(predicate::str::contains("other.toml"));
    // nothing was lost by the refusal: the right scene still resumes
    run(&scene, &out, &["--resume"]).success();
    run(&scene, &out, &["--resume"])
        .failure()
        .stderr(predicate::str::contains("completed"));
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).expect("mkdir");
    run(&scene, &empty, &["--resume"])
        .failure()
        .stderr(predicate::str::contains("--checkpoint-every"));
}

/// Frames of a LAMMPS-format dump in `bytes` that are complete: returns the
/// number of whole frames and the byte offset where the last one ends.
fn whole_frames(bytes: &[u8], header_items: &str) -> (usize, usize) {
    let text = std::str::from_utf8(bytes).expect("utf8");
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    let (mut k, mut off, mut frames) = (0, 0, 0);
    loop {
        if k + 4 > lines.len() || lines[k] != "ITEM: TIMESTEP\n" {
            return (frames, off);
        }
        let n: usize = match lines[k + 3].trim().parse() {
            Ok(n) => n,
            Err(_) => return (frames, off),
        };
        let end = k + 9 + n;
        if end > lines.len()
            || !lines[k + 8].starts_with(header_items)
            || !lines[end - 1].ends_with('\n')
        {
            return (frames, off);
        }
        off += lines[k..end].iter().map(|l| l.len()).sum::<usize>();
        k = end;
        frames += 1;
    }
}

#[test]
fn sigkilled_run_leaves_complete_indexed_frames_and_resumes_identically() {
    let dir = tempfile::tempdir().expect("tempdir");
    // long enough (≈ 1 s) that the kill lands mid-run
    let long = SMALL
        .replace("duration = 0.05", "duration = 2.0")
        .replace("settle = 0.03\nrecord = 0.03", "settle = 1.0\nrecord = 4.0")
        .replace("dump_every = 50", "dump_every = 200");
    let scene = write_scene(dir.path(), "long.toml", &long);
    let out = dir.path().join("killed");
    let bin = crate::common::bin();
    let mut child = std::process::Command::new(&bin)
        .args(["run", "--quiet"])
        .arg(&scene)
        .arg("--out")
        .arg(&out)
        .args(["--checkpoint-every", "2000"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    let t0 = Instant::now();
    let idx = out.join("frames.idx.partial");
    // kill once a checkpoint exists and frames have been written after it
    loop {
        let lines = std::fs::read_to_string(&idx)
            .map(|s| s.lines().count())
            .unwrap_or(0);
        if out.join("checkpoint.json").exists() && lines > 5 {
            break;
        }
        assert!(
            child.try_wait().expect("wait").is_none(),
            "the run ended before it could be killed"
        );
        assert!(t0.elapsed() < Duration::from_secs(60), "no checkpoint");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().expect("SIGKILL");
    let status = child.wait().expect("wait");
    assert!(!status.success());
    assert!(!out.join("grains.dump").exists());
    // every frame the index names is complete in the partial dumps
    let index = std::fs::read_to_string(&idx).expect("index");
    let grains = std::fs::read(out.join("grains.dump.partial")).expect("grains");
    let contacts = std::fs::read(out.join("contacts.dump.partial")).expect("contacts");
    let rows: Vec<Vec<u64>> = index
        .lines()
        .skip(1)
        .map(|l| {
            l.split_whitespace()
                .map(|t| t.parse().expect("index number"))
                .collect()
        })
        .collect();
    assert!(!rows.is_empty());
    let last = rows.last().expect("row");
    let (gf, goff) = whole_frames(&grains[..last[1] as usize], "ITEM: ATOMS");
    let (cf, coff) = whole_frames(&contacts[..last[2] as usize], "ITEM: ENTRIES");
    assert_eq!(gf, rows.len(), "indexed grain frames are whole");
    assert_eq!(cf, rows.len(), "indexed contact frames are whole");
    assert_eq!(goff as u64, last[1]);
    assert_eq!(coff as u64, last[2]);

    // salvage (a copy without its checkpoint): complete frames under the
    // final names, a torn frame after the index cut away
    let copy = dir.path().join("salvaged");
    copy_files(&out, &copy);
    granflow()
        .arg("salvage")
        .arg(&copy)
        .assert()
        .failure()
        .stderr(predicate::str::contains("--resume"));
    std::fs::remove_file(copy.join("checkpoint.json")).expect("rm");
    let mut torn = std::fs::read(copy.join("grains.dump.partial")).expect("read");
    torn.truncate(last[1] as usize);
    torn.extend_from_slice(b"ITEM: TIMESTEP\n999999\nITEM: NUMBER OF ATOMS\n92\n1 1 0.5");
    std::fs::write(copy.join("grains.dump.partial"), &torn).expect("write");
    let half = dir.path().join("half-salvaged");
    copy_files(&copy, &half);
    granflow()
        .arg("salvage")
        .arg(&copy)
        .assert()
        .success()
        .stdout(predicate::str::contains(format!(
            "kept {} complete frames",
            rows.len()
        )));
    // a salvage killed after its cuts and two of its moves (the index
    // moves last) still shows as interrupted; running it again completes
    // it to the same files
    for name in ["grains.dump", "contacts.dump"] {
        std::fs::copy(copy.join(name), half.join(name)).expect("copy");
        std::fs::remove_file(half.join(format!("{name}.partial"))).expect("rm");
    }
    run(&scene, &half, &[])
        .failure()
        .stderr(predicate::str::contains("granflow salvage"));
    granflow().arg("salvage").arg(&half).assert().success();
    for name in ["grains.dump", "contacts.dump", "thermo.txt", "frames.idx"] {
        let read = |d: &Path| std::fs::read(d.join(name)).expect(name);
        assert!(read(&copy) == read(&half), "{name} differs");
    }
    let kept = std::fs::read(copy.join("grains.dump")).expect("salvaged dump");
    assert_eq!(whole_frames(&kept, "ITEM: ATOMS"), (rows.len(), kept.len()));
    let kept = std::fs::read(copy.join("contacts.dump")).expect("salvaged dump");
    assert_eq!(
        whole_frames(&kept, "ITEM: ENTRIES"),
        (rows.len(), kept.len())
    );
    let thermo = std::fs::read_to_string(copy.join("thermo.txt")).expect("thermo");
    assert!(thermo.ends_with('\n'));
    for e in std::fs::read_dir(&copy).expect("dir") {
        let name = e.expect("entry").file_name();
        assert!(!name.to_string_lossy().ends_with(".partial"), "{name:?}");
    }

    run(&scene, &out, &["--resume", "--checkpoint-every", "2000"]).success();
    let reference = dir.path().join("reference");
    run(&scene, &reference, &[]).success();
    assert_identical(&reference, &out);
}

/// A new directory `to` with a copy of every file in `from`.
fn copy_files(from: &Path, to: &Path) {
    std::fs::create_dir(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("dir") {
        let p = e.expect("entry").path();
        std::fs::copy(&p, to.join(p.file_name().expect("name"))).expect("copy");
    }
}

/// `granflow --threads N run ...`.
fn run_threads(
    threads: &str,
    scene: &Path,
    out: &Path,
    extra: &[&str],
) -> assert_cmd::assert::Assert {
    granflow()
        .args(["--threads", threads, "run", "--quiet"])
        .arg(scene)
        .arg("--out")
        .arg(out)
        .args(extra)
        .assert()
}

/// With two threads a small system steps on one and its frames are written
/// on a writer thread while it steps on: the same files as with one thread,
/// also across an abort (frames handed over but not written are cut like
/// any frame after the checkpoint) and a resume.
#[test]
fn frames_written_in_the_background_are_the_frames_written_in_place() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = write_scene(dir.path(), "small.toml", SMALL);
    let one = dir.path().join("one-thread");
    run_threads("1", &scene, &one, &[]).success();
    let two = dir.path().join("two-threads");
    run_threads("2", &scene, &two, &[]).success();
    assert_identical(&one, &two);
    let out = dir.path().join("aborted");
    run_threads(
        "2",
        &scene,
        &out,
        &["--checkpoint-every", "250", "--abort-at-step", "1180"],
    )
    .failure();
    run_threads("2", &scene, &out, &["--resume"]).success();
    assert_identical(&one, &out);
}
