//! Verification of the native engine against analytic values of the linear
//! spring-dashpot with Coulomb friction (docs/physics.md §2.7; Chung
//! & Ooi 2011 linear-model counterparts). Every tolerance is stated with why.

use std::path::Path;

use granflow::engine::System;
use granflow::math::INERTIA_FACTOR;
use granflow::scene::{ContactParams, Scene};

fn scene(text: &str) -> Scene {
    Scene::from_toml(text, Path::new("inline-test.toml")).expect("valid test scene")
}

/// Two unit disks approaching head-on at ±v, frictionless.
fn head_on_scene(dt: f64, extra_contact: &str) -> Scene {
    scene(&format!(
        r#"
dt = {dt:e}
allow_large_dt = true
[box]
lx = 10.0
ly = 10.0
[grains]
diameter = 1.0
[[grains.list]]
x = 4.45
y = 5.0
vx = 1.0
[[grains.list]]
x = 5.55
y = 5.0
vx = -1.0
[contact]
mu = 0.0
{extra_contact}
[[protocol]]
kind = "hold"
duration = 0.2
"#
    ))
}

struct Impact {
    contact_time: f64,
    restitution: f64,
}

/// Run a two-grain head-on collision; contact time = steps in contact × dt.
fn collide(sc: &Scene) -> Impact {
    let mut sys = System::new(sc).expect("initial state");
    sys.setup(0.0);
    let v0 = sys.grains.v[0].x - sys.grains.v[1].x;
    let mut touching_steps = 0u64;
    let mut was_touching = false;
    let mut ended = false;
    for _ in 0..sc.total_steps() {
        sys.step();
        let t = sys.contacts.touching() > 0;
        if t {
            touching_steps += 1;
        }
        if was_touching && !t {
            ended = true;
            break;
        }
        was_touching = t;
    }
    assert!(ended, "the collision did not end within the run");
    let v1 = sys.grains.v[0].x - sys.grains.v[1].x;
    Impact {
        contact_time: touching_steps as f64 * sc.dt,
        restitution: -v1 / v0,
    }
}

#[test]
fn head_on_restitution_and_contact_time_at_default_dt() {
    let sc = head_on_scene(1e-4, "");
    let exact = ContactParams::SILBERT.collision(0.5);
    let got = collide(&sc);
    let e_err = (got.restitution - exact.restitution).abs();
    println!(
        "dt=1e-4: e = {:.6} (analytic {:.6}, err {:.2e}); t_c = {:.6e} (analytic {:.6e})",
        got.restitution, exact.restitution, e_err, got.contact_time, exact.contact_time
    );
    // LAMMPS itself is 3.5e-3 off at this dt (docs/physics.md §2.7): the integrator error
    // of ~50 steps per contact, not a model error.
    assert!(e_err <= 5e-3, "restitution error {e_err}");
    // LAMMPS measured e = 0.88627 at this dt (docs/physics.md §2.7).
    assert!(
        (got.restitution - 0.88627).abs() < 1e-5,
        "e = {}",
        got.restitution
    );
    // contact start and end fall between steps: ±1 step each.
    assert!((got.contact_time - exact.contact_time).abs() <= 2.0 * sc.dt);
}

#[test]
fn head_on_converges_to_analytic_as_dt_falls() {
    let exact = ContactParams::SILBERT.collision(0.5);
    let t_c = exact.contact_time;
    let mut rows = Vec::new();
    for steps_per_contact in [50.0, 100.0, 200.0, 400.0, 1000.0] {
        let dt = t_c / steps_per_contact;
        let got = collide(&head_on_scene(dt, ""));
        let err = (got.restitution - exact.restitution).abs();
        rows.push((dt, err, got.contact_time));
        println!(
            "steps/contact {steps_per_contact:>6}: dt = {dt:.3e}, e = {:.8}, |e − e_exact| = {err:.3e}, t_c err = {:.2e}",
            got.restitution,
            (got.contact_time - t_c).abs()
        );
    }
    // at dt = t_c/1000 the restitution is within 1e-4 of the analytic value
    let (_, err_fine, tc_fine) = rows[rows.len() - 1];
    assert!(err_fine <= 1e-4, "e error at t_c/1000: {err_fine}");
    assert!((tc_fine - t_c).abs() <= 2.0 * t_c / 1000.0);
    // the error falls with dt; observed order from the end points of the sweep
    let (dt0, e0, _) = rows[0];
    let (dt1, e1, _) = rows[rows.len() - 1];
    let order = (e0 / e1).ln() / (dt0 / dt1).ln();
    println!("observed order of the restitution error: {order:.2}");
    assert!(order > 0.9, "error does not fall with dt (order {order})");
    assert!(e1 < e0);
}

/// Relative drift between the mean energy of the first and last 10% of the
/// run, and the relative peak-to-peak range. Energy is KE + elastic contact
/// energy at full steps (where x and v are synchronous).
fn energy_drift(sc: &Scene, steps: usize) -> (f64, f64) {
    let mut sys = System::new(sc).expect("initial state");
    sys.setup(0.0);
    let window = steps / 10;
    let mut energies = Vec::with_capacity(steps);
    for _ in 0..steps {
        sys.step();
        energies.push(sys.kinetic_energy() + sys.contact_energy());
    }
    let e0 = energies[0];
    let first: f64 = energies[..window].iter().sum::<f64>() / window as f64;
    let last: f64 = energies[steps - window..].iter().sum::<f64>() / window as f64;
    let hi = energies.iter().copied().fold(f64::MIN, f64::max);
    let lo = energies.iter().copied().fold(f64::MAX, f64::min);
    ((last - first).abs() / e0, (hi - lo) / e0)
}

const ELASTIC: &str = "[contact]\ngamma_n = 0.0\ndampflag = false\nmu = 0.0\n";

#[test]
fn elastic_dense_periodic_box_conserves_energy() {
    // A dense periodic packing: monodisperse discs on a triangular lattice of
    // pitch 0.995 (every neighbour pair overlaps by 0.005) with random
    // velocities of 0.05, much smaller than the overlap rate ω·δ = 3: the
    // contact network persists and the potential is smooth along the
    // trajectory, so velocity Verlet (symplectic) has no secular drift.
    // γn = γt = 0 and μ = 0 make the system conservative.
    let (nx, ny, pitch) = (12usize, 12usize, 0.995f64);
    let row = pitch * 3f64.sqrt() / 2.0;
    let mut rng = granflow::rng::SplitMix64::new(3);
    let mut list = String::new();
    for j in 0..ny {
        for i in 0..nx {
            let x = (i as f64 + 0.25 + 0.5 * (j % 2) as f64) * pitch;
            let y = (j as f64 + 0.5) * row;
            list.push_str(&format!(
                "[[grains.list]]\nx = {x:?}\ny = {y:?}\nvx = {:?}\nvy = {:?}\n",
                rng.range(-0.05, 0.05),
                rng.range(-0.05, 0.05)
            ));
        }
    }
    let sc = scene(&format!(
        "dt = 1e-4\n[box]\nlx = {:?}\nly = {:?}\nperiodic_y = true\n[grains]\ndiameter = 1.0\n{list}{ELASTIC}\
         [[protocol]]\nkind = \"hold\"\nduration = 10.0\n",
        nx as f64 * pitch,
        ny as f64 * row
    ));
    let (drift, range) = energy_drift(&sc, 100_000);
    println!("dense elastic box (144 discs, 1e5 steps): drift {drift:.3e}, range {range:.3e}");
    assert!(drift <= 1e-6, "relative energy drift {drift}");
}

#[test]
fn elastic_collisional_gas_energy_error_falls_as_dt_squared() {
    // In a gas, contacts open and close between steps; the Hookean force has a
    // kink at zero overlap, which breaks the smoothness behind Verlet's
    // bounded energy error: every collision leaves an O(dt²) error (measured
    // here). The drift over 1e5 steps must fall at least ~dt^1.5 between 50
    // and 400 steps per contact.
    let gas = |dt: f64| {
        scene(&format!(
            "dt = {dt:e}\nseed = 11\n[box]\nlx = 14.0\nly = 14.0\nperiodic_y = true\n\
             [grains]\ncount = 160\nvelocity = 1.0\n{ELASTIC}[[protocol]]\nkind = \"hold\"\nduration = {:e}\n",
            dt * 1e5
        ))
    };
    let t_c = ContactParams::SILBERT.collision(0.405).contact_time;
    let (d50, _) = energy_drift(&gas(t_c / 50.0), 100_000);
    let (d400, _) = energy_drift(&gas(t_c / 400.0), 100_000);
    let order = (d50 / d400).ln() / 8f64.ln();
    println!(
        "collisional gas drift: {d50:.3e} at t_c/50, {d400:.3e} at t_c/400 (order {order:.2})"
    );
    assert!(order >= 1.5, "order {order}");
    assert!(d400 <= 1e-5);
}

#[test]
fn momentum_is_conserved_in_a_periodic_box() {
    // Pair forces are antisymmetric by construction; with no walls, plates or
    // gravity the total momentum changes only by round-off.
    let sc = scene(
        r#"
dt = 1e-4
seed = 5
[box]
lx = 12.0
ly = 12.0
periodic_y = true
[grains]
count = 110
velocity = 2.0
[[protocol]]
kind = "hold"
duration = 2.0
"#,
    );
    let mut sys = System::new(&sc).expect("initial state");
    sys.setup(0.0);
    let p0 = sys.momentum();
    let scale: f64 = (0..sys.grains.len())
        .map(|i| sys.grains.mass[i] * sys.grains.v[i].norm())
        .sum();
    for _ in 0..sc.total_steps() {
        sys.step();
    }
    let dp = (sys.momentum() - p0).norm() / scale;
    println!("momentum change relative to Σ m|v|: {dp:.2e}");
    assert!(dp < 1e-12, "momentum drift {dp}");
    assert!(sys.kinetic_energy() > 0.0);
}

/// A disc hitting a flat wall (no gravity) at normal speed vn, tangential vt.
fn wall_impact(vn: f64, vt: f64, dt: f64, contact: &str) -> (f64, f64, f64, f64) {
    let sc = scene(&format!(
        r#"
dt = {dt:e}
allow_large_dt = true
[box]
lx = 10.0
ly = 10.0
[grains]
diameter = 1.0
[[grains.list]]
x = 5.0
y = 0.51
vx = {vt}
vy = {vn}
[walls]
ylo = 0.0
[contact]
{contact}
[[protocol]]
kind = "hold"
duration = 0.1
"#,
        vn = -vn
    ));
    let mut sys = System::new(&sc).expect("initial state");
    sys.setup(0.0);
    let mut was = false;
    for _ in 0..sc.total_steps() {
        sys.step();
        let t = sys.walls.slots[0].touching();
        if was && !t {
            break;
        }
        was = t;
    }
    let g = &sys.grains;
    (g.v[0].x, g.v[0].y, g.omega[0], g.radius[0])
}

#[test]
fn oblique_impact_gross_sliding() {
    // Gross sliding when the initial slip exceeds μ(1+e)Vn(1 + 1/κ) = 2.8;
    // then ΔVt = μ(1+e)Vn and Δω = μ(1+e)Vn/(κR). limit_damping keeps Fn ≥ 0:
    // without it the cap μ|Fn| also acts during the short attractive phase at
    // the end of a damped contact, which is not part of the impulse balance.
    let t_c = ContactParams::SILBERT.collision(1.0).contact_time;
    let dt = t_c / 1000.0;
    let (vn, vt) = (1.0, 5.0);
    let (vx, vy, w, r) = wall_impact(vn, vt, dt, "limit_damping = true");
    let e = vy / vn;
    let mu = 0.5;
    let dvt_expected = mu * (1.0 + e) * vn;
    let dvt = vt - vx;
    let dw_expected = dvt_expected / (INERTIA_FACTOR * r);
    println!("e = {e:.6}; ΔVt = {dvt:.6} (expect {dvt_expected:.6}); Δω = {:.6} (expect {dw_expected:.6})", w.abs());
    assert!((dvt - dvt_expected).abs() / dvt_expected <= 1e-3);
    assert!((w.abs() - dw_expected).abs() / dw_expected <= 1e-3);
    // the spin direction: friction at the bottom contact point spins the disc
    // so that it rolls forward (ω < 0 for motion along +x)
    assert!(w < 0.0);
}

#[test]
fn rolling_on_a_wall_ends_at_two_thirds() {
    // scenes/verify/rolling.toml: sliding → rolling, v_final = v0/(1+κ) = 2/3 v0.
    let sc = Scene::load(&crate::common::repo("scenes/verify/rolling.toml")).expect("scene");
    let mut sys = System::new(&sc).expect("initial state");
    let v0 = sys.grains.v[0].x;
    sys.setup(0.0);
    for _ in 0..sc.total_steps() {
        sys.step();
    }
    let ratio = sys.grains.v[0].x / v0;
    let roll = -sys.grains.omega[0] * sys.grains.radius[0] / sys.grains.v[0].x;
    println!("v_final/v0 = {ratio:.9}; ωR/v = {roll:.9}");
    assert!((ratio - 2.0 / 3.0).abs() <= 1e-3);
    assert!((roll - 1.0).abs() <= 1e-3, "not rolling: ωR/v = {roll}");
}

#[test]
fn oblique_impact_rolling_regime_ends_rolling_at_two_thirds() {
    // Below the gross-sliding threshold μ(1+e)Vn(1 + 1/κ) ≈ 2.8 the rigid-body
    // impact theory has the contact point stick: Vt' = Vt/(1+κ) = 2/3 Vt and
    // ω'R = Vt' (rolling). A DEM tangential spring reaches that limit only
    // when it is stiff against the contact duration; with the Silbert default
    // kt = 2/7 kn the contact point reverses (measured Vt'/Vt = 0.42, ω'R/Vt'
    // = 2.8: the negative tangential restitution of the Cundall–Strack
    // spring, docs/physics.md §2.7). So the limit is checked with kt = 100 kn, and the
    // default's reversal is checked as the documented behaviour.
    let t_c = ContactParams::SILBERT.collision(1.0).contact_time;
    let dt = t_c / 1000.0;
    let (vx, _, w, r) = wall_impact(1.0, 1.0, dt, "kt = 2e7");
    println!(
        "kt = 100 kn: Vt'/Vt = {vx:.6}, ω'R/Vt' = {:.6}",
        -w * r / vx
    );
    assert!((vx - 2.0 / 3.0).abs() <= 1e-3, "Vt'/Vt = {vx}");
    assert!((-w * r / vx - 1.0).abs() <= 1e-3);
    let (vx, _, w, r) = wall_impact(1.0, 1.0, dt, "");
    println!(
        "kt = 2/7 kn: Vt'/Vt = {vx:.6}, ω'R/Vt' = {:.6}",
        -w * r / vx
    );
    assert!(vx < 0.5 && -w * r / vx > 2.0, "spring reversal expected");
}

#[test]
fn regression_prescribed_velocity_plate_stays_in_the_box_over_many_periods() {
    // A plate pulled at V = 50 crosses the 10-wide box 5 times per unit time;
    // its grains were once wrapped by a single period only, fell out of the
    // cell list and let grains pass through the plate.
    let sc = scene(
        r#"
dt = 1e-4
[box]
lx = 10.0
ly = 6.0
[grains]
diameter = 1.0
[[grains.list]]
x = 5.0
y = 3.4
vy = 2.0
[[plates]]
name = "top"
y = 4.5
diameter = 1.0
drive_x = { mode = "velocity", value = 50.0 }
drive_y = { mode = "fixed" }
[[protocol]]
kind = "hold"
duration = 1.0
"#,
    );
    let mut sys = System::new(&sc).expect("state");
    sys.setup(0.0);
    for _ in 0..sc.total_steps() {
        sys.step();
        for i in 0..sys.grains.len() {
            assert!(
                (0.0..10.0).contains(&sys.grains.x[i].x),
                "grain {i} at x = {}",
                sys.grains.x[i].x
            );
        }
        // the free grain bounces off the plate and never passes it
        assert!(
            sys.grains.x[0].y < 4.5,
            "grain passed the plate at step {}",
            sys.step
        );
    }
}
