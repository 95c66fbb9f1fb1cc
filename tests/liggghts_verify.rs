//! Trajectory-level agreement of the native `liggghts-hooke` contact model
//! with real LIGGGHTS 3.8 (head-on and oblique impacts, LIGGGHTS parameter
//! set: Young's modulus, Poisson ratio, restitution, characteristic velocity).

mod common;

use common::*;

fn agree(rel: &str, tol: f64) {
    let test = format!("liggghts agreement on {rel}");
    if !require("liggghts", &test) {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let scene = scene(rel);
    let sc = granflow::scene::Scene::load(&scene).expect("scene");
    let (n, l) = (tmp.path().join("native"), tmp.path().join("liggghts"));
    run_native(&scene, &n);
    run_reference(&scene, "liggghts", &l);
    let c = compare_grains(
        &n.join("grains.dump"),
        &l.join("grains.dump"),
        sc.domain.lx,
        true,
    );
    let m = c.max;
    eprintln!(
        "{rel}: {} frames; max relative difference: position {:.2e}, velocity {:.2e}, spin {:.2e}, force {:.2e}",
        c.frames.len(),
        m.pos,
        m.vel,
        m.spin,
        m.force
    );
    assert!(m.kinematic() <= tol, "{rel}: {m:?}");
    assert!(m.force <= tol, "{rel}: {m:?}");
}

#[test]
fn liggghts_head_on_agrees() {
    agree("verify/liggghts/head-on.toml", 1e-10);
}

#[test]
fn liggghts_oblique_agrees() {
    agree("verify/liggghts/oblique.toml", 1e-10);
}
