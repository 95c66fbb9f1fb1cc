//! Trajectory-level agreement of the native engine with real LAMMPS on the
//! deterministic verification scenes (docs/physics.md §6.1, deterministic tier):
//! every dump frame, every grain, positions (modulo the periodic box),
//! velocities, spins and forces, relative to the diameter / speed / force
//! scales of the run.

use crate::common::*;

fn agree(rel: &str, tol: f64) {
    assert_agreement(rel, "lammps", tol);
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
