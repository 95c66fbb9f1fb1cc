//! Scene files: `extends`, P_ext-relative plate drives, error messages.

use std::path::Path;

use granflow::scene::{Drive, Scene};

#[test]
fn couette_plate_forces_follow_p_ext() {
    let sc = Scene::load(Path::new("scenes/couette.toml")).expect("scene");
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
    let parent = std::fs::canonicalize("scenes/couette.toml").expect("path");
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
        Scene::load(Path::new("scenes/couette.toml"))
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
    let text = std::fs::read_to_string("scenes/couette.toml")
        .expect("scene")
        .replace("p_ext = 20.0\n", "");
    let msg = Scene::from_toml(&text, Path::new("no-p.toml"))
        .expect_err("refused")
        .to_string();
    assert!(msg.contains("p_ext") && msg.contains("no-p.toml"), "{msg}");
}

#[test]
fn bursts_dump_before_each_sample() {
    let text = std::fs::read_to_string("scenes/verify/head-on.toml")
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
    let src = Scene::load(Path::new("scenes/verify/shear-200.toml")).expect("scene");
    let data = dir.path().join("state.data");
    granflow::run::write_data_file(&src, &data).expect("data file");
    let text = Scene::resolved_text(Path::new("scenes/verify/shear-200.toml")).expect("resolved");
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
