//! Scene files: `extends`, P_ext-relative plate drives, error messages.

use std::path::Path;

use granflow::scene::{Drive, Scene};

#[test]
fn couette_plate_forces_follow_p_ext() {
    let sc = Scene::load(&crate::common::repo("scenes/couette.toml")).expect("scene");
    let top = sc
        .plates
        .iter()
        .find(|p| p.name == "top")
        .expect("top plate");
    // F_y = −P_ext Lx = −1000; F_x = +δ P_ext Lx
    assert_eq!(
        top.drive[1],
        Drive::Force {
            force: -1000.0,
            per_delta: 0.0
        }
    );
    assert_eq!(
        top.drive[0],
        Drive::Force {
            force: 0.0,
            per_delta: 1000.0
        }
    );
    assert_eq!(top.drive[0].applied_force(0.3), 300.0);
    assert_eq!(sc.p_ext, Some(20.0));
}

#[test]
fn extends_overrides_key_by_key() {
    let dir = tempfile::tempdir().expect("tempdir");
    let child = dir.path().join("p40.toml");
    let parent = std::fs::canonicalize(crate::common::repo("scenes/couette.toml")).expect("path");
    std::fs::write(
        &child,
        format!("extends = {:?}\nname = \"couette-p40\"\np_ext = 40.0\n[grains]\nseed_unused_key_is_an_error = 1\n", parent.display().to_string()),
    )
    .expect("write");
    let err = Scene::load(&child).expect_err("unknown key");
    let msg = err.to_string();
    assert!(
        msg.contains("p40.toml") && msg.contains("seed_unused_key_is_an_error"),
        "{msg}"
    );
    assert!(msg.contains("extends"), "{msg}");

    std::fs::write(
        &child,
        format!(
            "extends = {:?}\nname = \"couette-p40\"\np_ext = 40.0\n[grains]\ncount = 400\n",
            parent.display().to_string()
        ),
    )
    .expect("write");
    let sc = Scene::load(&child).expect("scene");
    assert_eq!(sc.name, "couette-p40");
    assert_eq!(sc.grain_count(), 400);
    let top = sc
        .plates
        .iter()
        .find(|p| p.name == "top")
        .expect("top plate");
    assert_eq!(
        top.drive[1],
        Drive::Force {
            force: -2000.0,
            per_delta: 0.0
        }
    );
    // untouched keys come from the parent
    assert_eq!(sc.dt, 1e-4);
    assert_eq!(
        sc.segments.len(),
        Scene::load(&crate::common::repo("scenes/couette.toml"))
            .expect("parent")
            .segments
            .len()
    );
}

#[test]
fn extends_cycle_is_an_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let a = dir.path().join("a.toml");
    let b = dir.path().join("b.toml");
    std::fs::write(&a, "extends = \"b.toml\"\n").expect("write");
    std::fs::write(&b, "extends = \"a.toml\"\n").expect("write");
    let msg = Scene::load(&a).expect_err("cycle").to_string();
    assert!(msg.contains("chain deeper"), "{msg}");
}

#[test]
fn pressure_without_p_ext_is_refused() {
    let text = std::fs::read_to_string(crate::common::repo("scenes/couette.toml"))
        .expect("scene")
        .replace("p_ext = 20.0\n", "");
    let msg = Scene::from_toml(&text, Path::new("no-p.toml"))
        .expect_err("refused")
        .to_string();
    assert!(msg.contains("p_ext") && msg.contains("no-p.toml"), "{msg}");
}

#[test]
fn bursts_dump_before_each_sample() {
    let text = std::fs::read_to_string(crate::common::repo("scenes/verify/head-on.toml"))
        .expect("scene")
        .replace("dump_every = 10", "dump_every = 100\nburst = [3, 10]");
    let sc = Scene::from_toml(&text, Path::new("burst.toml")).expect("scene");
    let seg = &sc.segments[0];
    let dumped: Vec<u64> = (0..=300).filter(|&s| seg.dumps_at(s)).collect();
    assert_eq!(dumped, vec![0, 80, 90, 100, 180, 190, 200, 280, 290, 300]);
    assert!(seg.samples_at(200) && !seg.samples_at(190));
    let bad = text.replace("burst = [3, 10]", "burst = [11, 10]");
    let msg = Scene::from_toml(&bad, Path::new("burst.toml"))
        .expect_err("too long")
        .to_string();
    assert!(msg.contains("burst"), "{msg}");
}

#[test]
fn grains_from_a_data_file_match_the_scene_that_wrote_it() {
    // `granflow data` of a generated scene, read back through `grains.data`:
    // the same free grains (positions, radii, velocities, spins, masses).
    let dir = tempfile::tempdir().expect("tempdir");
    let src = Scene::load(&crate::common::repo("scenes/verify/shear-200.toml")).expect("scene");
    let data = dir.path().join("state.data");
    granflow::run::write_data_file(&src, &data).expect("data file");
    let text = Scene::resolved_text(&crate::common::repo("scenes/verify/shear-200.toml"))
        .expect("resolved");
    let mut v: toml::Value = toml::from_str(&text).expect("toml");
    let g = v["grains"].as_table_mut().expect("grains");
    for k in ["count", "packing", "placement", "region_y", "velocity"] {
        g.remove(k);
    }
    g.insert("data".into(), toml::Value::String("state.data".into()));
    let path = dir.path().join("from-data.toml");
    std::fs::write(&path, toml::to_string(&v).expect("toml")).expect("write");
    let a = granflow::engine::System::new(&src).expect("system");
    let b =
        granflow::engine::System::new(&Scene::load(&path).expect("data scene")).expect("system");
    assert_eq!(a.grains.x, b.grains.x);
    assert_eq!(a.grains.v, b.grains.v);
    assert_eq!(a.grains.omega, b.grains.omega);
    assert_eq!(a.grains.radius, b.grains.radius);
    assert_eq!(a.grains.mass, b.grains.mass);
    // the resolved text names the data file absolutely (loads from anywhere)
    let resolved = Scene::resolved_text(&path).expect("resolved");
    assert!(resolved.contains(&*data.to_string_lossy()), "{resolved}");
}

/// shear-200 with `grains.state` = `state` (a sibling file of the scene).
/// `extra`: top-level keys; `grains`: more keys of `[grains]`.
fn scene_from_state(dir: &Path, state: &str, extra: &str, grains: &str) -> std::path::PathBuf {
    let path = dir.join("from-state.toml");
    let parent =
        std::path::absolute(crate::common::repo("scenes/verify/shear-200.toml")).expect("absolute");
    let text = format!(
        "extends = {:?}\n{extra}\n[grains]\nstate = {state:?}\n{grains}",
        parent.display().to_string()
    );
    std::fs::write(&path, text).expect("write");
    path
}

#[test]
fn a_scene_from_a_state_starts_where_the_state_was_written() {
    // a sheared state (plates driven by forces in x and y, so they move):
    // every atom's position, velocity and spin, the plates' included, is the
    // written system's to the bit
    let dir = tempfile::tempdir().expect("tempdir");
    let src = Scene::load(&crate::common::repo("scenes/verify/shear-200.toml")).expect("scene");
    let mut a = granflow::engine::System::new(&src).expect("system");
    a.setup(0.3);
    for _ in 0..800 {
        a.step();
    }
    let top = &a.plates[1];
    assert!(
        a.grains.v[top.range.start].norm() > 0.0,
        "the top plate moves"
    );
    granflow::reference::datafile::write_state(&src, &a, &dir.path().join("s.data"))
        .expect("state");
    let scene = Scene::load(&scene_from_state(dir.path(), "s.data", "", "")).expect("state scene");
    let b = granflow::engine::System::new(&scene).expect("system");
    assert_eq!(a.grains.x, b.grains.x);
    assert_eq!(a.grains.v, b.grains.v);
    assert_eq!(a.grains.omega, b.grains.omega);
    assert_eq!(a.grains.radius, b.grains.radius);
    assert_eq!(a.grains.mass, b.grains.mass);
    assert_eq!(a.grains.group, b.grains.group);
}

#[test]
fn a_state_of_another_scene_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let src = Scene::load(&crate::common::repo("scenes/verify/shear-200.toml")).expect("scene");
    let sys = granflow::engine::System::new(&src).expect("system");
    let state = dir.path().join("s.data");
    granflow::reference::datafile::write_state(&src, &sys, &state).expect("state");
    let text = std::fs::read_to_string(&state).expect("read");
    let refused = |file: &str, body: &str, grains: &str, want: &str| {
        std::fs::write(dir.path().join(file), body).expect("write");
        let e = match Scene::load(&scene_from_state(dir.path(), file, "", grains)) {
            Ok(_) => panic!("{file}: accepted, expected an error naming {want}"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains("grains.state") && e.contains(file), "{e}");
        assert!(e.contains(want), "{want}: {e}");
    };
    refused(
        "box.data",
        &text.replace("0.0 20.0 xlo xhi", "0.0 21.0 xlo xhi"),
        "",
        "its box along x",
    );
    refused("count.data", &text, "count = 199", "grains.count");
    // one atom of the top plate (type 3) moved to the bottom plate (type 2)
    let moved = text.replacen("\n221 3 ", "\n221 2 ", 1);
    assert_ne!(moved, text);
    refused("plate.data", &moved, "", "atoms of type 2");
    refused(
        "type.data",
        &text.replacen("\n1 1 ", "\n1 7 ", 1),
        "",
        "has type 7",
    );
    let lines: Vec<&str> = text.lines().collect();
    let head = |n: usize| {
        lines[..n]
            .iter()
            .map(|l| format!("{l}\n"))
            .collect::<String>()
    };
    refused("cut.data", &head(120), "", "grains.count");
    refused(
        "cut-v.data",
        &head(lines.len() - 5),
        "",
        "no `Velocities` line",
    );
    refused("cut-mid.data", &text[..text.len() - 7], "", "no newline");
    let e = Scene::load(&scene_from_state(dir.path(), "missing.data", "", ""))
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains("missing.data") && e.contains("--state-out"),
        "{e}"
    );
    // a seed in the path selects the file
    std::fs::write(dir.path().join("s-3.data"), &text).expect("write");
    Scene::load(&scene_from_state(
        dir.path(),
        "s-{seed}.data",
        "seed = 3",
        "",
    ))
    .expect("seed 3");
}

#[test]
fn the_committed_prepared_states_are_what_their_manifest_says() {
    // every quick scene that starts from a prepared state: the file is the
    // one its preparation scene wrote, and the seeded scene loads it
    let work = tempfile::tempdir().expect("tempdir");
    let root = &crate::common::root();
    let problems = granflow::compare::prepared::check_states(root, work.path()).expect("manifest");
    assert!(
        problems.is_empty(),
        "rerun `cargo xtask golden --states`: {problems:?}"
    );
    let set = granflow::compare::suite::statistical_set(granflow::compare::suite::Tier::Quick);
    for p in granflow::compare::prepared::prepared_states() {
        let s = set
            .iter()
            .find(|s| s.name == p.scene)
            .expect("a quick scene");
        assert_eq!(s.seeds, p.seeds, "{}", p.scene);
        for &seed in &p.seeds {
            let dir = work.path().join(format!("{}-{seed}", p.scene));
            let path =
                granflow::compare::suite::seeded_scene(root, &s.path, seed, &dir).expect("seeded");
            let scene = Scene::load(&path).expect("the seeded scene loads its state");
            assert!(
                scene.plates.iter().all(|pl| pl.start.is_some()),
                "{}",
                p.scene
            );
            let top = scene
                .plates
                .last()
                .and_then(|pl| pl.start.as_ref())
                .expect("top");
            let state = granflow::reference::datafile::read_atoms(&root.join(p.state_file(seed)))
                .expect("state");
            let last = state.atoms.last().expect("atoms");
            assert_eq!(
                top.last().map(|g| g.x),
                Some(last.x),
                "{} seed {seed}",
                p.scene
            );
        }
    }
}

#[test]
fn a_listed_grain_inside_a_plate_row_is_refused() {
    // the plate's row (no state): its grains join the same pair search as a
    // state's plate grains, and the lowest offending grain is named
    let text = "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[grains]\ndiameter = 1.0\n\
[[grains.list]]\nx = 5.0\ny = 5.0\n\
[[grains.list]]\nx = 2.6\ny = 1.0\n\
[[plates]]\nname = \"bottom\"\ny = 0.5\ndiameter = 1.0\ndrive_x = { mode = \"fixed\" }\ndrive_y = { mode = \"fixed\" }\n\
[[protocol]]\nkind = \"hold\"\nduration = 0.01\n";
    let e = match Scene::from_toml(text, Path::new("row.toml")) {
        Ok(_) => panic!("a grain 0.5 d above a plate grain is accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("grains.list[1]") && e.contains("grain 2 of plate \"bottom\""),
        "{e}"
    );
    let fine = text.replace("y = 1.0\n", "y = 1.5\n");
    Scene::from_toml(&fine, Path::new("row.toml")).expect("resting on the plate");
}
