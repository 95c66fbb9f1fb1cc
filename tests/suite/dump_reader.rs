//! The dump reader on real output of both engines, and on truncated or
//! corrupted files (an error naming the file and line, never a panic).

use crate::common::*;
use granflow::dump::reader::{read_all, DumpReader, FrameKind};
use granflow::reference::dump_steps;
use granflow::scene::Scene;

fn check_run(dir: &std::path::Path, sc: &Scene) {
    let steps = dump_steps(sc);
    let g = read_all(&dir.join("grains.dump")).expect("grains");
    let c = read_all(&dir.join("contacts.dump")).expect("contacts");
    assert_eq!(g.iter().map(|f| f.step).collect::<Vec<_>>(), steps);
    assert_eq!(c.iter().map(|f| f.step).collect::<Vec<_>>(), steps);
    for name in granflow::dump::GRAIN_COLUMNS {
        assert!(g[0].col(name).is_some(), "grain column {name}");
    }
    assert!(g.iter().all(|f| f.kind == FrameKind::Atoms && f.rows == 2));
    // LAMMPS can provide these contact columns (not age / sliding)
    for name in ["id1", "id2", "dist", "fn", "ftx", "fty", "ft"] {
        assert!(c[0].col(name).is_some(), "contact column {name}");
    }
    assert!(c.iter().any(|f| f.rows == 1));
}

#[test]
fn reads_native_and_lammps_dumps_by_column_name() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = scene("verify/oblique.toml");
    let sc = Scene::load(&path).expect("scene");
    run_native(&path, &tmp.path().join("native"));
    check_run(&tmp.path().join("native"), &sc);
    if require("lmp", "reader on LAMMPS output") {
        run_reference(&path, "lammps", &tmp.path().join("lammps"));
        check_run(&tmp.path().join("lammps"), &sc);
    }
}

#[test]
fn truncated_and_corrupted_dumps_fail_with_file_and_line() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = scene("verify/head-on.toml");
    run_native(&path, &tmp.path().join("run"));
    let text = std::fs::read_to_string(tmp.path().join("run/grains.dump")).expect("dump");
    let bad = tmp.path().join("bad.dump");
    // cut at many places: inside a header, inside a row, between lines
    for cut in (100..text.len()).step_by(997) {
        std::fs::write(&bad, &text[..cut]).expect("write");
        let res: Result<Vec<_>, _> = DumpReader::open(&bad).expect("open").collect();
        let at_frame_end = text[..cut].ends_with('\n') && text[cut..].starts_with("ITEM: TIMESTEP");
        match res {
            Ok(_) => assert!(at_frame_end, "cut at byte {cut} was accepted"),
            Err(e) => {
                let m = e.to_string();
                assert!(m.starts_with(&format!("{}:", bad.display())), "{m}");
            }
        }
    }
    // a corrupted number names its line and column
    let lines: Vec<&str> = text.lines().collect();
    let mut corrupted: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    corrupted[31] = corrupted[31].replacen('.', "#", 1);
    std::fs::write(&bad, corrupted.join("\n")).expect("write");
    let err = DumpReader::open(&bad)
        .expect("open")
        .find_map(|f| f.err())
        .expect("an error");
    let m = err.to_string();
    assert!(m.contains(":32:"), "{m}");
    assert!(m.contains("not a number"), "{m}");
}
