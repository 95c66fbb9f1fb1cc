//! Plates, gravity and many grains against real LAMMPS: a 3-grain stack on a
//! rough plate (deterministic, ≤ 1e-10), and two chaotic 200-grain scenes
//! where the engines agree to ≤ 1e-8 until round-off differences are
//! amplified; a native run perturbed by 1e-15 diverges from the unperturbed
//! one on the same time scale, which shows that the divergence is round-off
//! amplification and not a modelling difference. Until that divergence
//! LAMMPS' contact dump lists, frame by frame, exactly the native contacts.

use crate::common::*;
use granflow::compare::roundoff;
use granflow::scene::Scene;

/// Contact pairs (lower id first, sorted) of each frame of a contact dump.
type PairsByStep = Vec<(u64, Vec<(u64, u64)>)>;

fn pairs_by_step(path: &std::path::Path) -> PairsByStep {
    let frames = granflow::dump::reader::read_all(path).expect("contact dump");
    frames.iter().map(|f| (f.step, contact_pairs(f))).collect()
}

/// Both engines' runs of `rel`, compared, with each engine's contact pairs
/// per frame (native, LAMMPS).
fn compare(rel: &str) -> Option<(Comparison, Scene, (PairsByStep, PairsByStep))> {
    if !require("lmp", rel) {
        return None;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = scene(rel);
    let c = run_both(&path, "lammps", tmp.path());
    let pairs = |e: &str| pairs_by_step(&tmp.path().join(e).join("contacts.dump"));
    Some((
        c,
        Scene::load(&path).expect("scene"),
        (pairs("native"), pairs("lammps")),
    ))
}

#[test]
fn stack_on_rough_plate_agrees_with_lammps() {
    let Some((c, _, _)) = compare("verify/stack.toml") else {
        return;
    };
    let m = c.max;
    eprintln!(
        "stack: {} frames; max relative difference: position {:.2e}, velocity {:.2e}, spin {:.2e}, force {:.2e}",
        c.frames.len(), m.pos, m.vel, m.spin, m.force
    );
    assert!(m.kinematic() <= 1e-10 && m.force <= 1e-10, "{m:?}");
}

fn chaotic(rel: &str) {
    let Some((c, sc, (native, lammps))) = compare(rel) else {
        return;
    };
    let tol = 1e-8;
    let (m, div) = c.until_divergence(tol);
    // LAMMPS lists the native contacts at every frame before the
    // divergence (its local computes' neighbour lists miss none there)
    let before = |s: u64| div.is_none_or(|d| s < d);
    let (mut frames, mut contacts) = (0, 0);
    for ((s, n), (t, l)) in native
        .iter()
        .zip(&lammps)
        .take_while(|((s, _), _)| before(*s))
    {
        assert_eq!(s, t, "{rel}: frame steps");
        assert_eq!(n, l, "{rel}: contacts at step {s}");
        frames += 1;
        contacts += n.len();
    }
    // not vacuous: shear-200 compares 75 frames with 720 contacts,
    // settle-200 49 frames with 117 (2026-12-23)
    assert!(
        frames > 10 && contacts > frames,
        "{rel}: {frames} frames, {contacts} contacts"
    );
    let dt = sc.dt;
    let perturbed = roundoff::perturbed_run(&sc, roundoff::PERTURBATION).expect("perturbed run");
    let pert = perturbed.until_divergence(tol).1;
    let ulp = roundoff::one_ulp_run(&sc)
        .expect("one-ulp run")
        .until_divergence(tol)
        .1;
    eprintln!(
        "{rel}: native vs native with one ulp on grain 1: divergence (> {tol:e}) at step {ulp:?} (t = {:?})",
        ulp.map(|s| s as f64 * sc.dt)
    );
    eprintln!(
        "{rel}: {} frames; until divergence: position {:.2e}, velocity {:.2e}, spin {:.2e}, force {:.2e}; \
         LAMMPS-vs-native divergence (> {tol:e}) at step {:?} (t = {:?}); native vs native perturbed by 1e-15 at step {:?} (t = {:?}); \
         max over the run {:.2e}",
        c.frames.len(), m.pos, m.vel, m.spin, m.force,
        div, div.map(|s| s as f64 * dt), pert, pert.map(|s| s as f64 * dt), c.max.kinematic()
    );
    if std::env::var_os("GRANFLOW_TRACE").is_some() {
        for f in &c.frames {
            eprintln!(
                "{rel} step {} pos {:.2e} vel {:.2e} spin {:.2e} force {:.2e}",
                f.step, f.pos, f.vel, f.spin, f.force
            );
        }
    }
    // the validation's verdict (src/compare/roundoff.rs): the first frame
    // agrees to 1e-12, ten frames agree, and the divergence comes on the
    // perturbed run's time scale
    let v = roundoff::judge(&c, tol, &perturbed);
    assert!(v.pass, "{rel}: {v:?}");
}

#[test]
fn settling_200_agrees_with_lammps_until_roundoff_divergence() {
    chaotic("verify/settle-200.toml");
}

#[test]
fn sheared_200_agrees_with_lammps_until_roundoff_divergence() {
    chaotic("verify/shear-200.toml");
}
