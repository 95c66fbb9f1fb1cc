//! The stiff and extreme suite on both engines (docs/stability.md):
//! each case is written once as a scene, run natively and as a LAMMPS deck,
//! and both runs are classified by `compare::outcome` (completed with every
//! measurement finite / stopped / refused). The classes must agree; where
//! the runs are short and deterministic a couple of numbers are compared
//! too. The first two tests confirm, with tiny decks, the LAMMPS behaviour
//! the classification relies on (lost atoms, NaN).
//!
//! `cargo test --release -p granflow-suite -- lammps_extreme --nocapture` prints the
//! table of docs/stability.md.

use std::path::{Path, PathBuf};

use crate::common::*;
use granflow::compare::outcome::{self, Outcome, OutcomeClass};
use granflow::reference::{check, run_deck, Engine};
use granflow::scene::Scene;

/// Write `text` as `dir/NAME.toml`.
fn write_scene(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).expect("write scene");
    p
}

struct Pair {
    native: Outcome,
    lammps: Outcome,
    dir: tempfile::TempDir,
}

/// Both engines on one scene text. `None` when `lmp` is missing (and
/// GRANFLOW_REQUIRE_LAMMPS is not set).
fn both(name: &str, text: &str) -> Option<Pair> {
    if !require("lmp", name) {
        return None;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let path = write_scene(dir.path(), "scene", text);
    let (native, lammps) = match outcome::load(&path) {
        Ok(sc) => (
            outcome::native(&sc, &dir.path().join("native")).expect("native run"),
            outcome::reference(&sc, Engine::Lammps, &dir.path().join("lammps"))
                .expect("lammps run"),
        ),
        Err(refused) => {
            // the deck is written from the same validated scene: the CLI's
            // `deck` refuses with the native `run`'s error, before writing
            let run = granflow()
                .arg("run")
                .arg(&path)
                .arg("--out")
                .arg(dir.path().join("n"))
                .output()
                .expect("run");
            let deck = granflow()
                .arg("deck")
                .arg(&path)
                .args(["--engine", "lammps", "--run", "--out"])
                .arg(dir.path().join("l"))
                .output()
                .expect("deck");
            assert!(!run.status.success() && !deck.status.success(), "{name}");
            let first = |o: &std::process::Output| {
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .find(|l| l.starts_with("Error:"))
                    .unwrap_or_default()
                    .to_string()
            };
            assert_eq!(first(&run), first(&deck), "{name}: refusals differ");
            assert!(
                first(&deck).contains(refused.message()),
                "{name}: {}",
                first(&deck)
            );
            assert!(!dir.path().join("l").exists(), "{name}: deck written");
            let again = outcome::load(&path).expect_err("refused");
            (refused, again)
        }
    };
    let p = Pair {
        native,
        lammps,
        dir,
    };
    let short = |o: &Outcome| -> String {
        match o {
            Outcome::Completed { rows } => rows.last().map_or("completed".into(), |r| {
                format!(
                    "completed (ρ = {:.3}, ν = {:.3})",
                    r.result.rho.mean, r.result.nu.mean
                )
            }),
            Outcome::Stopped { step, grains, .. } => format!(
                "stopped at step {}{}",
                step.map_or("?".into(), |s| s.to_string()),
                if grains.is_empty() {
                    String::new()
                } else {
                    format!(
                        " ({})",
                        grains
                            .iter()
                            .take(4)
                            .map(|g| format!("grain {g}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                }
            ),
            Outcome::Refused { message } => {
                let field = message.split('`').nth(1).unwrap_or("?");
                format!("refused (`{field}`)")
            }
        }
    };
    println!("| {name} | {} | {} |", short(&p.native), short(&p.lammps));
    for (who, o) in [("native", &p.native), ("lammps", &p.lammps)] {
        if o.class() != OutcomeClass::Completed {
            println!(
                "    {who}: {}",
                o.message().chars().take(300).collect::<String>()
            );
        }
    }
    Some(p)
}

/// Both engines in `class`.
fn assert_class(name: &str, p: &Pair, class: OutcomeClass) {
    for (who, o) in [("native", &p.native), ("lammps", &p.lammps)] {
        assert_eq!(o.class(), class, "{name}: {who}: {}", o.message());
        if let Outcome::Completed { rows } = o {
            assert!(!rows.is_empty(), "{name}: {who}: no stop measured");
        }
        if let Outcome::Stopped { message, .. } = o {
            assert!(message.contains("unstable at step"), "{name}: {message}");
            assert!(message.contains("likely cause"), "{name}: {message}");
        }
    }
}

/// The stability suite's sheared cell, shortened: settle and hold durations in τ.
fn cell(dt: f64, settle: f64, hold: f64, p_ext: f64, grains: &str, contact: &str) -> String {
    sheared_cell(dt, settle, hold, p_ext, 30.0, grains, contact)
}

fn short_cell(contact: &str) -> String {
    cell(1e-4, 0.2, 0.1, 20.0, "", contact)
}

fn pair_scene(x2: f64, v1: f64, dump_every: u64) -> String {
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
[[protocol]]
kind = "hold"
duration = 0.1
dump_every = {dump_every}
thermo_every = 50
"#
    )
}

/// Deterministic runs: the two engines' grain dumps agree frame by frame.
/// 1e-10 relative is the deterministic tier's tolerance
/// (tests/suite/lammps_verify.rs): both engines do the same floating-point
/// operations in the same order, differences are round-off in the last
/// digits of `%.17g` output.
fn assert_same_trajectory(name: &str, p: &Pair, lx: f64) {
    let c = compare_grains(
        &p.dir.path().join("native/grains.dump"),
        &p.dir.path().join("lammps/grains.dump"),
        lx,
        true,
    );
    println!(
        "    {name}: {} frames, max relative difference position {:.1e}, velocity {:.1e}, force {:.1e}",
        c.frames.len(),
        c.max.pos,
        c.max.vel,
        c.max.force
    );
    assert!(
        c.max.kinematic() <= 1e-10 && c.max.force <= 1e-10,
        "{name}: {:?}",
        c.max
    );
    // the packing fraction of the last stop: from positions and radii
    // only, which agree to the tolerance above; the stop's frame set
    // differs by the first frame (LAMMPS ages are reconstructed from
    // consecutive frames, so its first frame is not measured), which does
    // not move ν by more than 1e-9 for these slow or static pairs
    let nu = |o: &Outcome| match o {
        Outcome::Completed { rows } => rows.last().map(|r| r.result.nu.mean),
        _ => None,
    };
    let (a, b) = (nu(&p.native), nu(&p.lammps));
    println!("    {name}: ν native {a:?}, LAMMPS {b:?}");
    assert!(
        matches!((a, b), (Some(a), Some(b)) if (a - b).abs() <= 1e-9),
        "{name}: ν {a:?} vs {b:?}"
    );
}

// --- LAMMPS behaviour the classification relies on ------------------------

/// Our decks keep LAMMPS' default `thermo_modify lost error`: a grain that
/// leaves through the non-periodic y side is dropped at the next
/// reneighbouring and the run stops with `ERROR: Lost atoms: original N
/// current M` at the next thermo output, after the dump of that step (which
/// already lacks the grain). The harness names the grain from that frame.
#[test]
fn lammps_stops_on_lost_atoms_at_the_next_thermo_output() {
    if !require("lmp", "lost atoms") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text =
        "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[[grains.list]]\nx = 5.0\ny = 5.0\nvy = 200.0\n\
                [[protocol]]\nkind = \"hold\"\nduration = 0.1\nthermo_every = 1000\n";
    let sc = Scene::from_toml(text, &tmp.path().join("leave.toml")).expect("scene");
    let dir = tmp.path().join("lammps");
    granflow::reference::write_deck(&sc, Engine::Lammps, &dir, "leave.toml").expect("deck");
    let run = run_deck(Engine::Lammps, &dir, |_| {});
    let msg = run
        .as_ref()
        .map(|_| ())
        .expect_err("lost atoms")
        .to_string();
    assert!(
        msg.contains("ERROR: Lost atoms: original 1 current 0"),
        "{msg}"
    );
    let log = std::fs::read_to_string(dir.join("log.lammps")).expect("log");
    let rows = check::thermo_rows(&log);
    assert_eq!(
        rows.last().map(|r| r.step),
        Some(0),
        "no thermo line at the loss"
    );
    let frames = read_all(&dir.join("grains.dump")).expect("dump");
    assert_eq!(frames.last().map(|f| (f.step, f.rows)), Some((1000, 0)));
    // the harness' report
    let e = check::check_run(&sc, Engine::Lammps, &dir, run)
        .expect_err("reported")
        .to_string();
    assert!(
        e.contains("unstable at step 1000") && e.contains("grain 1"),
        "{e}"
    );
    assert!(
        e.contains("Lost atoms") && e.contains("likely cause"),
        "{e}"
    );
}

/// LAMMPS does not stop on NaN: a NaN force (here `fix addforce` of
/// inf − inf) gives NaN velocities and positions, the neighbour check never
/// fires (NaN comparisons are false), and the run ends normally with `-nan`
/// in the thermo output and in the dump. The harness finds it afterwards.
#[test]
fn lammps_runs_through_nan_and_the_harness_reports_step_and_grains() {
    if !require("lmp", "NaN") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let deck = format!(
        "units lj\ndimension 2\nboundary p p p\natom_style sphere\n\
         atom_modify map array sort 0 0.0\ncomm_modify vel yes\n\
         region box block 0 10 0 10 -0.5 0.5\ncreate_box 1 box\n\
         create_atoms 1 single 4.5 5 0\ncreate_atoms 1 single 7.0 5 0\n\
         set type 1 diameter 1.0 density 1.2732395447351628\n\
         pair_style gran/hooke/history 200000.0 57142.857142857145 50.0 25.0 0.5 1\n\
         pair_coeff * *\nneighbor 0.3 bin\nneigh_modify delay 0 every 1 check yes\n\
         timestep 0.0001\nfix nve all nve/sphere disc\nfix e2d all enforce2d\n\
         variable big equal 1e308*10\nvariable nan atom v_big-v_big\n\
         fix kick all addforce v_nan 0.0 0.0\n\
         thermo_style custom step time ke atoms\nthermo_modify norm no\nthermo 10\n\
         dump d all custom 10 grains.dump {}\ndump_modify d format float %.17g\nrun 50\n",
        granflow::reference::lammps::GRAIN_DUMP_KEYWORDS
    );
    std::fs::write(tmp.path().join("in.deck"), deck).expect("deck");
    let run = run_deck(Engine::Lammps, tmp.path(), |_| {});
    assert!(run.is_ok(), "LAMMPS stopped on NaN: {:?}", run.err());
    let log = std::fs::read_to_string(tmp.path().join("log.lammps")).expect("log");
    assert!(log.contains("-nan"), "{log}");
    let dump = std::fs::read_to_string(tmp.path().join("grains.dump")).expect("dump");
    assert!(dump.contains("-nan"), "{dump}");
    // the same two grains as a scene (ids, radii for the check)
    let sc =
        Scene::from_toml(&pair_scene(7.0, 0.0, 10), &tmp.path().join("pair.toml")).expect("scene");
    let f = check::scan(&sc, Engine::Lammps, tmp.path())
        .expect("readable")
        .expect("found");
    // the NaN force is there at the setup call (step 0: fx = -nan in the
    // first frame, kinetic energy still 0); velocities follow at step 10
    assert_eq!((f.step, f.grains.clone()), (0, vec![1, 2]), "{f:?}");
    assert!(f.what.contains("non-finite"), "{f:?}");
    let ke: Vec<(u64, f64)> = check::thermo_rows(&log)
        .iter()
        .map(|r| (r.step, r.values[2]))
        .collect();
    assert_eq!(ke[0], (0, 0.0));
    assert!(ke[1].0 == 10 && ke[1].1.is_nan(), "{ke:?}");
    let e = check::check_run(&sc, Engine::Lammps, tmp.path(), run)
        .expect_err("reported")
        .to_string();
    assert!(
        e.contains("unstable at step 0") && e.contains("non-finite") && e.contains("grain 2"),
        "{e}"
    );
    assert!(e.contains("likely cause: dt too large"), "{e}");
}

/// The CLI: `granflow deck --run` on a run that blows up reports it as an
/// error (exit status 1) naming the step, the grains and a cause, and
/// leaves the previous run in the directory whole.
#[test]
fn deck_run_reports_a_blow_up_as_an_error() {
    if !require("lmp", "deck --run error") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let l = tmp.path().join("l");
    let good = write_scene(tmp.path(), "good", &pair_scene(5.6, 1.0, 50));
    let deck_run = |scene: &Path| {
        granflow()
            .arg("deck")
            .arg(scene)
            .args(["--run", "--quiet", "--out"])
            .arg(&l)
            .output()
            .expect("deck")
    };
    assert!(deck_run(&good).status.success());
    let files = [
        "in.deck",
        "scene.toml",
        "grains.dump",
        "contacts.dump",
        "log.lammps",
    ];
    let before = files.map(|f| std::fs::read(l.join(f)).expect(f));
    let p = write_scene(tmp.path(), "huge", &pair_scene(7.0, 1e4, 1));
    let o = deck_run(&p);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("unstable at step 2"), "{err}");
    assert!(err.contains("grain 1 – grain 2 at 1.000 r"), "{err}");
    assert!(err.contains("likely cause"), "{err}");
    assert!(err.contains("keeps its previous output"), "{err}");
    for (f, old) in files.iter().zip(&before) {
        assert_eq!(&std::fs::read(l.join(f)).expect(f), old, "{f} changed");
    }
    assert!(l.join(".run.partial/log.lammps").is_file());
    // the next run clears the failed one and replaces the good one
    assert!(deck_run(&good).status.success());
    assert!(!l.join(".run.partial").exists());
    assert_eq!(std::fs::read(l.join("in.deck")).expect("deck"), before[0]);
    // lost atoms: LAMMPS' own ERROR line, with the step and the grain
    let p = write_scene(
        tmp.path(),
        "leave",
        "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[[grains.list]]\nx = 5.0\ny = 5.0\nvy = 200.0\n\
         [[protocol]]\nkind = \"hold\"\nduration = 0.1\nthermo_every = 1000\n",
    );
    let o = granflow()
        .arg("deck")
        .arg(&p)
        .args(["--run", "--quiet", "--out"])
        .arg(tmp.path().join("leave"))
        .output()
        .expect("deck");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    for needle in [
        "unstable at step 1000",
        "lost by the engine: grain 1",
        "ERROR: Lost atoms: original 1 current 0",
        "likely cause: nothing holds the grains in y",
    ] {
        assert!(err.contains(needle), "{needle:?} not in {err}");
    }
}

// --- the suite --------------------------------------------------------------

#[test]
fn stiff_contacts_on_both_engines() {
    // kn × 100, dt / 10: 45 steps per contact; 15000 steps
    let Some(p) = both(
        "kn × 100, dt = 1e-5",
        &cell(1e-5, 0.1, 0.05, 20.0, "", "kn = 2e7"),
    ) else {
        return;
    };
    assert_class("kn × 100", &p, OutcomeClass::Completed);
    // the same stiffness at dt = 1e-4 (4.5 steps per contact): refused by both
    let p = both(
        "kn × 100, dt = 1e-4",
        &cell(1e-4, 0.1, 0.05, 20.0, "", "kn = 2e7"),
    )
    .expect("lmp");
    assert_class("kn × 100 at dt = 1e-4", &p, OutcomeClass::Refused);
    assert!(p.native.message().contains("`dt`"));
}

#[test]
fn damping_extremes_on_both_engines() {
    for (name, contact, class) in [
        (
            "γn = 2000 (over-critical)",
            "gamma_n = 2000.0",
            OutcomeClass::Completed,
        ),
        (
            "γn = 20000 (γ dt > 1)",
            "gamma_n = 20000.0",
            OutcomeClass::Refused,
        ),
        (
            "elastic γn = γt = 0",
            "gamma_n = 0.0\ngamma_t = 0.0",
            OutcomeClass::Completed,
        ),
    ] {
        let Some(p) = both(name, &short_cell(contact)) else {
            return;
        };
        assert_class(name, &p, class);
    }
}

#[test]
fn friction_extremes_and_monodisperse_on_both_engines() {
    for (name, text) in [
        ("μ = 0", short_cell("mu = 0.0")),
        ("μ = 10", short_cell("mu = 10.0")),
        (
            "monodisperse Δr = 0",
            cell(1e-4, 0.2, 0.1, 20.0, "width = 0.0", ""),
        ),
    ] {
        let Some(p) = both(name, &text) else {
            return;
        };
        assert_class(name, &p, OutcomeClass::Completed);
    }
}

#[test]
fn p_ext_from_1_to_1000_on_both_engines() {
    for p_ext in [1.0, 10.0, 100.0, 1000.0] {
        let name = format!("P_ext = {p_ext}");
        let Some(p) = both(&name, &cell(1e-4, 0.2, 0.1, p_ext, "", "")) else {
            return;
        };
        assert_class(&name, &p, OutcomeClass::Completed);
    }
}

#[test]
fn single_grain_and_empty_layer_on_both_engines() {
    let wall = std::fs::read_to_string(scene("verify/wall-bounce.toml")).expect("scene");
    let Some(p) = both("single grain on a wall", &wall) else {
        return;
    };
    assert_class("single grain on a wall", &p, OutcomeClass::Completed);
    assert_same_trajectory("single grain on a wall", &p, 10.0);
    let couette = std::fs::canonicalize(scene("couette.toml")).expect("couette");
    let variant = |grains: &str| {
        format!(
            "extends = {:?}\n[grains]\ncount = {grains}\n[[protocol]]\nkind = \"settle\"\n\
             duration = 3.0\n[[protocol]]\nkind = \"hold\"\ndelta = 0.2\nduration = 0.5\n\
             dump_every = 100\nthermo_every = 100\n",
            couette.display()
        )
    };
    let p = both("empty layer (count = 0)", &variant("0")).expect("lmp");
    assert_class("empty layer", &p, OutcomeClass::Completed);
    // One grain under the 50-grain top plate: the native monitor stops at
    // step 12458 (0.500 r, at the limit) inside the settle segment, which
    // writes no frames; the LAMMPS output (frames of the hold only) shows
    // no problem. A known difference of resolution (docs/stability.md):
    // the native monitor checks every step, the LAMMPS output only what the
    // run wrote.
    let p = both("single grain in the Couette cell", &variant("1")).expect("lmp");
    assert_eq!(
        p.native.class(),
        OutcomeClass::Stopped,
        "{}",
        p.native.message()
    );
    assert_eq!(
        p.lammps.class(),
        OutcomeClass::Completed,
        "{}",
        p.lammps.message()
    );
    let Outcome::Stopped { step, .. } = &p.native else {
        unreachable!("checked")
    };
    let settle_end = 30000;
    assert!(step.is_some_and(|s| s < settle_end), "{step:?}");
    // Same physics: the LAMMPS deck with a contact dump every step around
    // the native stop reaches the limit at the same step, same pair
    // (measured 0.50008 r at step 12458, grain 1 – grain 2).
    let dir = p.dir.path().join("lammps");
    let deck = std::fs::read_to_string(dir.join("in.deck")).expect("deck");
    let window = format!(
        "run 12440\ndump w all local 1 window.dump c_gf_ids[1] c_gf_ids[2] c_gf_pair[1]\n\
         dump_modify w format float %.17g\nrun 30\nundump w\nrun {}\n",
        settle_end - 12470
    );
    let edited = deck.replacen(&format!("run {settle_end}\n"), &window, 1);
    assert_ne!(edited, deck, "the settle's run command");
    std::fs::write(dir.join("in.deck"), edited).expect("deck");
    run_deck(Engine::Lammps, &dir, |_| {}).expect("lmp");
    let radius: Vec<f64> = {
        let f = read_all(&dir.join("grains.dump")).expect("grains");
        let f = f.last().expect("a frame").clone();
        let (id, r) = (f.col("id").expect("id"), f.col("radius").expect("radius"));
        let mut v = vec![0.0; f.rows + 1];
        for k in 0..f.rows {
            v[f.get(k, id) as usize] = f.get(k, r);
        }
        v
    };
    let ratio = |f: &Frame| -> (f64, (u32, u32)) {
        let (a, b, d) = (
            f.col("id1").expect("id1"),
            f.col("id2").expect("id2"),
            f.col("dist").expect("dist"),
        );
        (0..f.rows)
            .map(|k| {
                let (i, j) = (f.get(k, a) as usize, f.get(k, b) as usize);
                let ov = (radius[i] + radius[j] - f.get(k, d)) / radius[i].min(radius[j]);
                (ov, (i.min(j) as u32, i.max(j) as u32))
            })
            .fold((0.0, (0, 0)), |m, x| if x.0 > m.0 { x } else { m })
    };
    let frames = read_all(&dir.join("window.dump")).expect("window");
    let first = frames
        .iter()
        .find(|f| ratio(f).0 > granflow::monitor::OVERLAP_LIMIT)
        .expect("LAMMPS passes the limit");
    println!(
        "    LAMMPS, contacts every step: {:.5} r at step {} (pair {:?})",
        ratio(first).0,
        first.step,
        ratio(first).1
    );
    assert_eq!((Some(first.step), ratio(first).1), (*step, (1, 2)));
}

#[test]
fn touching_and_overlapping_pairs_on_both_engines() {
    let p = match both("two grains exactly touching", &pair_scene(5.5, 0.0, 100)) {
        Some(p) => p,
        None => return,
    };
    assert_class("touching", &p, OutcomeClass::Completed);
    assert_same_trajectory("touching", &p, 10.0);
    let p = both("initial overlap 0.2 r", &pair_scene(5.4, 0.0, 100)).expect("lmp");
    assert_class("overlap 0.2 r", &p, OutcomeClass::Completed);
    assert_same_trajectory("overlap 0.2 r", &p, 10.0);
    let p = both("initial overlap 0.6 r", &pair_scene(5.2, 0.0, 100)).expect("lmp");
    assert_class("overlap 0.6 r", &p, OutcomeClass::Refused);
    assert!(p.native.message().contains("grains.list[1]"));
}

#[test]
fn huge_velocity_and_leaving_grain_on_both_engines() {
    // 1e4 d/τ: one diameter per step. Frames every step so that the LAMMPS
    // output shows the step the native monitor stops at.
    let Some(p) = both("grain at 1e4 d/τ", &pair_scene(7.0, 1e4, 1)) else {
        return;
    };
    assert_class("huge velocity", &p, OutcomeClass::Stopped);
    let at = |o: &Outcome| match o {
        Outcome::Stopped { step, grains, .. } => (*step, grains.clone()),
        _ => unreachable!("checked"),
    };
    // same step, same pair
    assert_eq!(at(&p.native), (Some(2), vec![1, 2]));
    assert_eq!(at(&p.lammps), (Some(2), vec![1, 2]));
    // leaving through y (no walls): native at the step it leaves, LAMMPS at
    // the thermo output after the loss (step 1000)
    let text =
        "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[[grains.list]]\nx = 5.0\ny = 5.0\nvy = 200.0\n\
                [[protocol]]\nkind = \"hold\"\nduration = 0.1\nthermo_every = 1000\n";
    let p = both("grain leaving through y", text).expect("lmp");
    assert_class("leaving", &p, OutcomeClass::Stopped);
    assert!(p.native.message().contains("left the box"));
    assert!(p.lammps.message().contains("Lost atoms"));
    assert_eq!(at(&p.native).1, vec![1]);
    assert_eq!(at(&p.lammps), (Some(1000), vec![1]));
}

#[test]
fn large_dt_blow_up_on_both_engines() {
    // dense elastic gas at dt ≈ t_c/2 (allow_large_dt): the integrator is
    // unstable; native: energy ×2 between thermo outputs; LAMMPS finishes
    // with the energy 10⁶ times higher, flagged by the same test on frames
    let text = "dt = 2.5e-3\nallow_large_dt = true\nseed = 5\n[box]\nlx = 12.0\nly = 12.0\n\
                periodic_y = true\n[grains]\ncount = 120\nvelocity = 1.0\n[contact]\n\
                gamma_n = 0.0\ngamma_t = 0.0\n[[protocol]]\nkind = \"hold\"\nduration = 10.0\n\
                dump_every = 10\nthermo_every = 10\n";
    let Some(p) = both("dt = t_c/2 (allow_large_dt)", text) else {
        return;
    };
    assert_class("dt = t_c/2", &p, OutcomeClass::Stopped);
    assert!(p.native.message().contains("total energy grew"));
    assert!(p.lammps.message().contains("total energy grew"));
}
