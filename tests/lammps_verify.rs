//! Trajectory-level agreement of the native engine with real LAMMPS on the
//! deterministic verification scenes (physics.md §6, deterministic tier):
//! every dump frame, every grain, positions (modulo the periodic box),
//! velocities, spins and forces, relative to the diameter / speed / force
//! scales of the run.

mod common;

use common::*;

fn agree(rel: &str, tol: f64) {
    let test = format!("lammps agreement on {rel}");
    if !require("lmp", &test) {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let scene = scene(rel);
    let sc = granflow::scene::Scene::load(&scene).expect("scene");
    let (n, l) = (tmp.path().join("native"), tmp.path().join("lammps"));
    run_native(&scene, &n);
    run_reference(&scene, "lammps", &l);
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
    assert!(
        m.kinematic() <= tol,
        "{rel}: kinematic difference {:.3e} > {tol:e}",
        m.kinematic()
    );
    assert!(
        m.force <= tol,
        "{rel}: force difference {:.3e} > {tol:e}",
        m.force
    );
}

#[test]
fn head_on_agrees_with_lammps() {
    agree("verify/head-on.toml", 1e-10);
}

#[test]
fn oblique_agrees_with_lammps() {
    agree("verify/oblique.toml", 1e-10);
}

#[test]
fn wall_bounce_agrees_with_lammps() {
    agree("verify/wall-bounce.toml", 1e-10);
}

#[test]
fn rolling_agrees_with_lammps() {
    agree("verify/rolling.toml", 1e-10);
}
