//! Stiff and extreme cases of the native engine (docs/stability.md):
//! each runs stably with every defined measurement finite, or is refused at
//! validation, or is stopped by the instability monitor with an error that
//! names the step, the grains and a likely cause.

use std::path::{Path, PathBuf};

use granflow::measure::pipeline::{settings_for, RunMeasure, StopRow};
use granflow::run::{run_scene_with, RunOptions, RunSummary};
use granflow::scene::Scene;
use granflow::Error;

use crate::common;

/// A scene from text; `extends` paths are resolved against the repository.
fn scene(text: &str) -> granflow::Result<Scene> {
    Scene::from_toml(text, Path::new("stability-test.toml"))
}

fn couette() -> String {
    std::fs::canonicalize(crate::common::repo("scenes/couette.toml"))
        .expect("couette scene")
        .display()
        .to_string()
}

/// Couette variant with a short protocol (settle 3 τ: the top plate reaches
/// the layer even at P_ext = 1; record 0.5 τ).
fn couette_variant(extra: &str) -> String {
    format!(
        r#"extends = {:?}
{extra}
[[protocol]]
kind = "settle"
duration = 3.0
[[protocol]]
kind = "hold"
delta = 0.2
duration = 0.5
dump_every = 100
thermo_every = 100
"#,
        couette()
    )
}

/// A small sheared cell: 120 grains between two plates 10.5 d apart under
/// P_ext = 20 (the top plate reaches the layer within ≈ 0.2 τ), settled
/// 0.4 τ and sheared at δ = 0.3 for 0.2 τ, with `contact`/`grains` keys
/// spliced in.
fn cell(dt: f64, grains: &str, contact: &str) -> String {
    common::sheared_cell(dt, 0.4, 0.2, 20.0, 60.0, grains, contact)
}

struct Outcome {
    summary: Option<RunSummary>,
    rows: Vec<StopRow>,
    error: Option<Error>,
    /// The scene has no normal load (δ undefined).
    unloaded: bool,
    dir: tempfile::TempDir,
}

/// One line of the suite's table (docs/stability.md): printed with
/// `cargo test --release -p granflow-suite -- stability --nocapture`.
fn report(name: &str, o: &Outcome) {
    match (&o.error, o.rows.last()) {
        (Some(e), _) => {
            let msg = e.to_string();
            let short: String = msg.chars().take(160).collect();
            println!("| {name} | stopped | {short} |");
        }
        (None, Some(r)) => {
            let x = &r.result;
            println!(
                "| {name} | stable, {} steps | ρ = {:.3}, δ = {:.3}, ν = {:.3}, γ̇ = {:.3}, z = {:.2} |",
                o.summary.as_ref().map_or(0, |s| s.steps),
                x.rho.mean,
                x.delta.mean,
                x.nu.mean,
                x.gamma_dot.mean,
                x.z.mean
            );
        }
        (None, None) => println!("| {name} | stable, no stop recorded | |"),
    }
}

fn run(sc: &Scene) -> Outcome {
    let dir = tempfile::tempdir().expect("tempdir");
    let opts = RunOptions::new(dir.path().join("run"));
    let mut meas = RunMeasure::new(sc, settings_for(sc));
    let unloaded = granflow::measure::pipeline::normal_load(sc).is_none();
    match run_scene_with(sc, &opts, &mut meas) {
        Ok(s) => Outcome {
            summary: Some(s),
            rows: meas.finish(),
            error: None,
            unloaded,
            dir,
        },
        Err(e) => Outcome {
            summary: None,
            rows: Vec::new(),
            error: Some(e),
            unloaded,
            dir,
        },
    }
}

impl Outcome {
    fn out(&self) -> PathBuf {
        self.dir.path().join("run")
    }
}

/// Every defined measurement of every stop is finite. Ratios (ρ, q, q_x,
/// q_y) are undefined (NaN) exactly when their denominator's mean is zero;
/// γ̇ is undefined (NaN) when fewer than two profile bins hold grains
/// (`sparse`: one or two grains).
fn assert_finite_with(name: &str, o: &Outcome, sparse: bool) {
    let rows = &o.rows;
    println!("  {name}: {} stops finite", rows.len());
    // δ = −σ_yx / P_ext is undefined without a normal load
    if let Some(problem) = granflow::compare::outcome::non_finite_in(rows, sparse, o.unloaded) {
        panic!("{name}: {problem}");
    }
}

fn assert_finite(name: &str, o: &Outcome) {
    assert_finite_with(name, o, false)
}

/// The run completed, measured at least one stop, all finite.
fn assert_stable(name: &str, o: &Outcome) {
    report(name, o);
    if let Some(e) = &o.error {
        panic!("{name}: expected a stable run, got: {e}");
    }
    assert!(!o.rows.is_empty(), "{name}: no stop measured");
    assert_finite(name, o);
    let s = o.summary.as_ref().expect("summary");
    assert!(!s.truncated);
}

/// The run stopped with an instability error naming the step and a cause,
/// and the output directory keeps complete dumps under their final names.
fn assert_stopped(name: &str, o: &Outcome, needle: &str) {
    let e = o
        .error
        .as_ref()
        .unwrap_or_else(|| panic!("{name}: expected a stop"));
    let msg = e.to_string();
    assert!(
        matches!(e, Error::Unstable { .. }),
        "{name}: not an instability error: {msg}"
    );
    assert!(msg.contains("unstable at step"), "{name}: {msg}");
    assert!(msg.contains("likely cause"), "{name}: {msg}");
    assert!(msg.contains(needle), "{name}: {needle:?} not in {msg}");
    assert!(o.out().join("grains.dump").exists(), "{name}: dumps kept");
    assert!(o.out().join("thermo.txt").exists(), "{name}: thermo kept");
}

#[test]
fn stiff_contacts_kn_times_100_with_dt_scaled() {
    // kn × 100 → t_c / 10: dt / 10 keeps ≈ 45 steps per contact
    let sc = scene(&cell(1e-5, "", "kn = 2e7")).expect("valid");
    assert_stable("kn×100", &run(&sc));
    // the same stiffness at the old dt is refused
    let e = scene(&cell(1e-4, "", "kn = 2e7")).expect_err("refused");
    assert!(e.to_string().contains("`dt`"), "{e}");
}

#[test]
fn over_critical_damping_runs_without_rebound() {
    // γn = 2000 ≥ 2 sqrt(kn/meff) = 1405 for the lightest pair: e = 0
    let sc = scene(&cell(1e-4, "", "gamma_n = 2000.0")).expect("valid");
    let kinds = granflow::scene::derived::contact_report(&sc);
    assert!(kinds[0].collision.overdamped);
    assert!(granflow::scene::derived::timestep_warnings(&sc)
        .iter()
        .any(|w| w.contains("damping rate")));
    assert_stable("overdamped", &run(&sc));
    // γ dt > 1 is refused
    let e = scene(&cell(1e-4, "", "gamma_n = 20000.0")).expect_err("refused");
    assert!(e.to_string().contains("damping rate"), "{e}");
}

#[test]
fn elastic_contacts_and_extreme_friction() {
    for (name, contact) in [
        ("elastic γn = 0", "gamma_n = 0.0\ngamma_t = 0.0"),
        ("frictionless μ = 0", "mu = 0.0"),
        ("μ = 10", "mu = 10.0"),
    ] {
        let sc = scene(&cell(1e-4, "", contact)).expect("valid");
        assert_stable(name, &run(&sc));
    }
}

#[test]
fn monodisperse_layer_crystallizes_and_stays_finite() {
    let sc = scene(&cell(1e-4, "width = 0.0", "")).expect("valid");
    assert_stable("monodisperse", &run(&sc));
}

#[test]
fn couette_from_p_ext_1_to_1000() {
    for p in [1.0, 10.0, 100.0, 1000.0] {
        let sc = scene(&couette_variant(&format!("p_ext = {p:?}"))).expect("valid");
        let o = run(&sc);
        let name = format!("couette P_ext = {p}");
        assert_stable(&name, &o);
    }
}

#[test]
fn single_grain_and_empty_layer() {
    // one grain bouncing on a wall, measured
    let sc = Scene::load(&crate::common::repo("scenes/verify/wall-bounce.toml")).expect("scene");
    let o = run(&sc);
    report("single grain on a wall", &o);
    assert!(o.error.is_none(), "{:?}", o.error.map(|e| e.to_string()));
    assert_finite_with("single grain on a wall", &o, true);
    // one grain squeezed between the Couette plates: the heavy top plate
    // lands on it; runs or stops with a clear error
    let sc = scene(&couette_variant("[grains]\ncount = 1")).expect("valid");
    let o = run(&sc);
    report("single grain in the Couette cell", &o);
    if o.error.is_some() {
        assert_stopped("single grain in the Couette cell", &o, "overlap");
    } else {
        assert_finite_with("single grain in the Couette cell", &o, true);
    }
    // no flowing grains: the top plate settles on the bottom one
    let sc = scene(&couette_variant("[grains]\ncount = 0")).expect("valid");
    let o = run(&sc);
    report("empty layer (count = 0)", &o);
    assert!(
        o.error.is_none(),
        "empty layer: {:?}",
        o.error.map(|e| e.to_string())
    );
    assert_finite_with("empty layer", &o, true);
}

fn pair_scene(x2: f64, v1: f64, extra: &str) -> String {
    format!(
        r#"dt = 1e-4
[box]
lx = 10.0
ly = 10.0
periodic_y = true
[[grains.list]]
x = 4.5
y = 5.0
vx = {v1:?}
[[grains.list]]
x = {x2:?}
y = 5.0
{extra}
[[protocol]]
kind = "hold"
duration = 0.1
dump_every = 100
thermo_every = 50
"#
    )
}

#[test]
fn two_grains_exactly_touching_stay_at_rest() {
    let sc = scene(&pair_scene(5.5, 0.0, "")).expect("valid");
    let o = run(&sc);
    report("two grains exactly touching", &o);
    assert!(o.error.is_none(), "{:?}", o.error.map(|e| e.to_string()));
    let dump = std::fs::read_to_string(o.out().join("grains.dump")).expect("dump");
    let last = dump.rsplit("ITEM: ATOMS").next().expect("frame");
    // distance exactly r_i + r_j is not a contact (LAMMPS: rsq < radsum²)
    assert!(last.contains("1 1 4.5 5.0 0.0 0.0"), "{last}");
    assert_finite_with("touching pair", &o, true);
}

#[test]
fn initial_overlaps_push_apart_or_are_refused() {
    // 0.2 r overlap: released elastically, total energy does not grow
    let sc = scene(&pair_scene(5.4, 0.0, "")).expect("valid");
    let o = run(&sc);
    report("initial overlap 0.2 r", &o);
    assert!(o.error.is_none(), "{:?}", o.error.map(|e| e.to_string()));
    assert_finite_with("initial overlap 0.2 r", &o, true);
    // 0.6 r: refused at validation, naming the grain
    let e = scene(&pair_scene(5.2, 0.0, "")).expect_err("refused");
    let msg = e.to_string();
    assert!(
        msg.contains("grains.list[1]") && msg.contains("overlaps"),
        "{msg}"
    );
}

#[test]
fn huge_velocity_is_stopped_with_the_grains_named() {
    // 1e4 d/τ = one diameter per step: the first contact is a deep overlap
    let sc = scene(&pair_scene(7.0, 1e4, "")).expect("valid");
    let o = run(&sc);
    report("grain at 1e4 d/τ", &o);
    assert_stopped("huge velocity", &o, "grain 1");
    let msg = o.error.as_ref().expect("error").to_string();
    assert!(msg.contains("grain 2"), "{msg}");
}

#[test]
fn grain_leaving_through_a_bounded_side_is_stopped() {
    let text = r#"dt = 1e-4
[box]
lx = 10.0
ly = 10.0
[[grains.list]]
x = 5.0
y = 5.0
vy = 200.0
[[protocol]]
kind = "hold"
duration = 0.1
thermo_every = 1000
"#;
    let o = run(&scene(text).expect("valid"));
    report("grain leaving through y", &o);
    assert_stopped("box exit", &o, "left the box");
    assert!(o
        .error
        .expect("error")
        .to_string()
        .contains("grain 1 at y ="));
}

#[test]
fn large_dt_blow_up_is_stopped_within_a_step_and_keeps_the_last_good_state() {
    // a dense elastic periodic box at dt ≈ t_c/2 (forced with
    // allow_large_dt): the explicit integrator is unstable
    let text = r#"dt = 2.5e-3
allow_large_dt = true
seed = 5
[box]
lx = 12.0
ly = 12.0
periodic_y = true
[grains]
count = 120
velocity = 1.0
[contact]
gamma_n = 0.0
gamma_t = 0.0
[[protocol]]
kind = "hold"
duration = 10.0
dump_every = 10
thermo_every = 10
"#;
    let o = run(&scene(text).expect("valid"));
    report("dt = t_c/2 (allow_large_dt)", &o);
    assert_stopped("dt = t_c/2", &o, "step");
    assert!(
        o.out().join("checkpoint-last-good.json").exists(),
        "last good state kept"
    );
}

#[test]
fn monitor_scan_costs_little_against_a_step() {
    use granflow::engine::System;
    use granflow::monitor::Monitor;
    let sc = scene(&couette_variant("")).expect("valid");
    let mut sys = System::new(&sc).expect("state");
    sys.setup(0.0);
    for _ in 0..3000 {
        sys.step();
    }
    let m = Monitor::new(&sc);
    let t = std::time::Instant::now();
    for _ in 0..2000 {
        sys.step();
    }
    let step = t.elapsed().as_secs_f64() / 2000.0;
    let t = std::time::Instant::now();
    let mut found = 0;
    for _ in 0..2000 {
        found += m.scan(std::hint::black_box(&sys)).is_some() as u32;
    }
    let scan = t.elapsed().as_secs_f64() / 2000.0;
    assert_eq!(found, 0);
    println!(
        "step {:.3e} s, scan {:.3e} s: {:.1}%",
        step,
        scan,
        100.0 * scan / step
    );
    // a generous bound (shared cores); measured ≈ 2–4 % (docs/stability.md)
    assert!(scan < 0.15 * step, "scan {scan:e} s vs step {step:e} s");
}
