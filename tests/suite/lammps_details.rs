//! Every LAMMPS detail the decks and the equivalence rely on, confirmed
//! against the installed `lmp` with a tiny deck or scene, each kept as a test
//! (the facts: docs/physics.md §2).

use std::collections::HashMap;

use crate::common::*;
use granflow::dump::reader::read_all;
use granflow::engine::System;
use granflow::reference::dump_steps;
use granflow::scene::Scene;

const OBLIQUE: &str = "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[grains]\ndiameter = 1.0\n\
[[grains.list]]\nx = 4.4\ny = 5.0\nvx = 1.0\nvy = 0.2\nomega = 3.0\n\
[[grains.list]]\nx = 5.6\ny = 5.3\nvx = -1.0\nomega = -1.0\ndiameter = 1.1\n";

/// `compute pair/local` reports `single()`: stored history and end-of-step
/// velocities. The native `System::single_contacts` reproduces it; the
/// forces actually applied (half-step velocities) differ measurably.
#[test]
fn per_contact_output_is_single_with_end_of_step_velocities() {
    if !require("lmp", "per-contact output") {
        return;
    }
    for rel in ["verify/oblique.toml", "verify/stack.toml"] {
        let tmp = tempfile::tempdir().expect("tempdir");
        let path = scene(rel);
        let sc = Scene::load(&path).expect("scene");
        run_reference(&path, "lammps", tmp.path());
        let frames = read_all(&tmp.path().join("contacts.dump")).expect("contacts");
        // native, in process, at the dump steps
        let steps = dump_steps(&sc);
        let mut sys = System::new(&sc).expect("system");
        let mut single = HashMap::new();
        let mut applied = HashMap::new();
        let mut record = |sys: &System| {
            if steps.contains(&sys.step) {
                single.insert(sys.step, sys.single_contacts());
                let c = &sys.contacts;
                let a: Vec<_> = c
                    .touching_forces()
                    .map(|(k, o)| {
                        let (i, j) = c.pairs()[k];
                        ((i + 1, j + 1), o.normal, o.tangential)
                    })
                    .collect();
                applied.insert(sys.step, a);
            }
        };
        for seg in &sc.segments {
            sys.setup(seg.delta);
            record(&sys);
            for _ in 0..seg.steps {
                sys.step();
                record(&sys);
            }
        }
        let mut fmax: f64 = 0.0;
        for f in &frames {
            if let Some(c) = f.col("fn") {
                fmax = (0..f.rows).map(|r| f.get(r, c).abs()).fold(fmax, f64::max);
            }
        }
        let (mut d_single, mut d_applied, mut rows, mut swapped) = (0.0f64, 0.0f64, 0usize, 0usize);
        for f in &frames {
            let nat = &single[&f.step];
            assert_eq!(nat.len(), f.rows, "{rel}: contact count at step {}", f.step);
            let col = |n: &str| f.col(n).unwrap_or_else(|| panic!("column {n}"));
            let (c1, c2, cd, cn, cx, cy, ct) = (
                col("id1"),
                col("id2"),
                col("dist"),
                col("fn"),
                col("ftx"),
                col("fty"),
                col("ft"),
            );
            for r in 0..f.rows {
                let (mut a, mut b) = (f.get(r, c1) as u32, f.get(r, c2) as u32);
                let mut sign = 1.0;
                if a > b {
                    // row orientation follows local index order: flip to id1 < id2
                    std::mem::swap(&mut a, &mut b);
                    sign = -1.0;
                    swapped += 1;
                }
                let n = nat
                    .iter()
                    .find(|c| c.ids == (a, b))
                    .expect("pair present natively");
                d_single = d_single
                    .max((n.dist - f.get(r, cd)).abs())
                    .max((n.normal - f.get(r, cn)).abs() / fmax)
                    .max((n.tangential.x - sign * f.get(r, cx)).abs() / fmax)
                    .max((n.tangential.y - sign * f.get(r, cy)).abs() / fmax)
                    .max((n.tangential_norm - f.get(r, ct)).abs() / fmax);
                let ap = applied[&f.step]
                    .iter()
                    .find(|c| c.0 == (a, b))
                    .expect("applied");
                d_applied = d_applied
                    .max((ap.1 - f.get(r, cn)).abs() / fmax)
                    .max((ap.2.x - sign * f.get(r, cx)).abs() / fmax);
                rows += 1;
            }
        }
        eprintln!(
            "{rel}: {rows} contact rows ({swapped} in j<i order); LAMMPS vs native single(): {d_single:.2e}; \
             LAMMPS vs native applied forces: {d_applied:.2e} (relative to max |fn| = {fmax:.3e})"
        );
        assert!(rows > 0);
        assert!(
            d_single <= 1e-10,
            "{rel}: single() emulation off by {d_single:e}"
        );
        assert!(
            d_applied > 1e-8,
            "{rel}: expected applied forces to differ from single()"
        );
    }
}

/// The setup at the start of every `run` recomputes forces with full-step
/// velocities and no history increment: a protocol split into two segments
/// is not the same trajectory as one segment, in LAMMPS and natively alike.
#[test]
fn setup_call_at_each_run_is_reproduced() {
    if !require("lmp", "setup call") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    // split at step 970, inside the contact (≈ steps 945–1000)
    let split = format!(
        "{OBLIQUE}[[protocol]]\nkind = \"hold\"\nduration = 0.097\ndump_every = 10\n\
         [[protocol]]\nkind = \"hold\"\nduration = 0.103\ndump_every = 10\n"
    );
    let one = format!("{OBLIQUE}[[protocol]]\nkind = \"hold\"\nduration = 0.2\ndump_every = 10\n");
    let d_split = tmp.path().join("split");
    let p = run_both_text(&split, "lammps", &d_split);
    let lx = Scene::load(&p).expect("scene").domain.lx;
    let c = compare_dir(&d_split, "lammps", lx);
    let d_one = tmp.path().join("one");
    let p1 = d_one.join("scene.toml");
    std::fs::create_dir_all(&d_one).expect("mkdir");
    std::fs::write(&p1, &one).expect("write");
    run_native(&p1, &d_one.join("native"));
    let effect = compare_grains(
        &d_split.join("native/grains.dump"),
        &d_one.join("native/grains.dump"),
        lx,
        false,
    );
    eprintln!(
        "two runs: native vs LAMMPS {:.2e}; split vs unsplit (native) {:.2e}",
        c.max.kinematic().max(c.max.force),
        effect.max.kinematic()
    );
    assert!(
        c.max.kinematic() <= 1e-10 && c.max.force <= 1e-10,
        "{:?}",
        c.max
    );
    assert!(
        effect.max.kinematic() > 1e-9,
        "the setup call should change the trajectory"
    );
}

/// LAMMPS wraps positions into the box only when it rebuilds the neighbour
/// list; the native engine wraps every step. With a large skin a grain
/// crossing x = lx shows x > lx in the LAMMPS dump; compared modulo the box
/// the two agree to round-off (the wrap subtraction is exact; later additions
/// round at a different magnitude).
#[test]
fn positions_are_not_wrapped_between_reneighbourings() {
    if !require("lmp", "wrapping") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[grains]\ndiameter = 1.0\n\
[[grains.list]]\nx = 9.7\ny = 5.0\nvx = 1.0\n[neighbor]\nskin = 3.0\n\
[[protocol]]\nkind = \"hold\"\nduration = 1.0\ndump_every = 100\n";
    let p = run_both_text(text, "lammps", tmp.path());
    let lx = Scene::load(&p).expect("scene").domain.lx;
    let l = read_all(&tmp.path().join("lammps/grains.dump")).expect("dump");
    let n = read_all(&tmp.path().join("native/grains.dump")).expect("dump");
    let xl: Vec<f64> = l.iter().map(|f| f.get(0, f.col("x").expect("x"))).collect();
    let xn: Vec<f64> = n.iter().map(|f| f.get(0, f.col("x").expect("x"))).collect();
    assert!(
        xl.iter().any(|&x| x > lx),
        "LAMMPS x should leave the box: {xl:?}"
    );
    assert!(
        xn.iter().all(|&x| (0.0..lx).contains(&x)),
        "native wraps: {xn:?}"
    );
    let c = compare_grains(
        &tmp.path().join("native/grains.dump"),
        &tmp.path().join("lammps/grains.dump"),
        lx,
        false,
    );
    eprintln!(
        "unwrapped LAMMPS x up to {:.4}; modulo-box difference {:.2e}",
        xl.iter().cloned().fold(0.0, f64::max),
        c.max.pos
    );
    assert!(c.max.pos <= 1e-10, "{:?}", c.max);
}

/// A neighbour rebuild that swaps a pair's order negates its stored history
/// in LAMMPS (the physical displacement is kept; the native engine stores
/// every pair as i < j and never needs the flip). In the settling 200-grain
/// scene the trajectories agree to ≤ 1e-10 over the first 0.6 τ of the run
/// (round-off amplification passes 1e-10 at ≈ 0.78 τ with the triangular
/// initial lattice; tests/suite/lammps_chaotic.rs shows that divergence is on the
/// round-off time scale), which spans many neighbour rebuilds with contacts
/// carried over; the number of pairs seen in both orientations is printed.
#[test]
fn history_survives_neighbour_rebuilds() {
    if !require("lmp", "history on rebuild") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = scene("verify/settle-200.toml");
    let sc = Scene::load(&path).expect("scene");
    let (n, l) = (tmp.path().join("native"), tmp.path().join("lammps"));
    run_native(&path, &n);
    run_reference(&path, "lammps", &l);
    let frames = read_all(&l.join("contacts.dump")).expect("contacts");
    let mut seen: HashMap<(u32, u32), (bool, bool)> = HashMap::new();
    for f in frames.iter().filter(|f| f.step <= 10_000) {
        let (a, b) = (f.col("id1").expect("id1"), f.col("id2").expect("id2"));
        for r in 0..f.rows {
            let (i, j) = (f.get(r, a) as u32, f.get(r, b) as u32);
            let e = seen.entry((i.min(j), i.max(j))).or_default();
            if i < j {
                e.0 = true;
            } else {
                e.1 = true;
            }
        }
    }
    let both = seen.values().filter(|(f, r)| *f && *r).count();
    let c = compare_grains(
        &n.join("grains.dump"),
        &l.join("grains.dump"),
        sc.domain.lx,
        true,
    );
    let first_second: Diff =
        c.frames
            .iter()
            .filter(|d| d.step <= 6_000)
            .fold(Diff::default(), |m, d| Diff {
                step: d.step,
                pos: m.pos.max(d.pos),
                vel: m.vel.max(d.vel),
                spin: m.spin.max(d.spin),
                force: m.force.max(d.force),
            });
    eprintln!(
        "settle-200, steps ≤ 6000: {} touching pairs, {both} seen in both orientations; max difference {:.2e}",
        seen.len(),
        first_second.kinematic().max(first_second.force)
    );
    // `both` is reported, not asserted: in these scenes LAMMPS (newton on,
    // no sorting) kept every pair's order; a swap would be harmless natively
    // because history is keyed by (min id, max id).
    assert!(
        first_second.kinematic() <= 1e-10 && first_second.force <= 1e-10,
        "{first_second:?}"
    );
}

/// LAMMPS sorts atoms spatially by default, which reorders local indices
/// (and so force summation and dump row order); the decks switch it off
/// (`atom_modify sort 0 0.0`). Confirm that sorting is on by default.
#[test]
fn atom_sorting_is_switched_off_in_decks() {
    if !require("lmp", "atom sorting") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = scene("verify/settle-200.toml");
    let sc = Scene::load(&path).expect("scene");
    let (deck, data) =
        granflow::reference::generate(&sc, granflow::reference::Engine::Lammps, "t").expect("deck");
    assert!(deck.contains("atom_modify map array sort 0 0.0"));
    let sorted = deck
        .replace(
            "atom_modify map array sort 0 0.0",
            "atom_modify map array sort 100 0.0",
        )
        .replace("run 20000", "run 400");
    std::fs::write(tmp.path().join("in.deck"), sorted).expect("deck");
    std::fs::write(tmp.path().join("data.grains"), data).expect("data");
    granflow::reference::run_deck(granflow::reference::Engine::Lammps, tmp.path(), |_| {})
        .expect("lmp");
    assert!(
        last_frame_leaves_id_order(tmp.path()),
        "with sorting on, rows leave id order"
    );
}

/// Whether the rows of the last frame of a run directory's grain dump are
/// out of id order.
fn last_frame_leaves_id_order(dir: &std::path::Path) -> bool {
    let frames = grain_frames(dir);
    let last = frames.last().expect("frame");
    let id = last.col("id").expect("id");
    let ids: Vec<f64> = (0..last.rows).map(|r| last.get(r, id)).collect();
    ids.windows(2).any(|w| w[0] > w[1])
}

/// Every committed LAMMPS deck is accepted by `lmp` (`-skiprun`: parse,
/// read the data file, set up; no time steps).
#[test]
fn committed_lammps_decks_parse() {
    if !require("lmp", "committed decks") {
        return;
    }
    let dir = root().join("reference-inputs/lammps");
    let mut decks = Vec::new();
    let mut stack = vec![dir];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read_dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n == "in.deck") {
                decks.push(p);
            }
        }
    }
    assert!(decks.len() >= 8);
    for deck in decks {
        let tmp = tempfile::tempdir().expect("tempdir");
        let src = deck.parent().expect("dir");
        for f in ["in.deck", "data.grains"] {
            std::fs::copy(src.join(f), tmp.path().join(f)).expect("copy");
        }
        let mut cmd = std::process::Command::new("lmp");
        let _session = granflow::reference::runner::serial_mpi_start(&mut cmd);
        let out = cmd
            .current_dir(tmp.path())
            .args([
                "-in", "in.deck", "-skiprun", "-log", "none", "-screen", "none",
            ])
            .output()
            .expect("lmp");
        assert!(out.status.success(), "{}: lmp failed", deck.display());
    }
}

/// `limit_damping` (clamp of the normal force at ≥ 0) exists in this LAMMPS
/// version and matches the native clamp.
#[test]
fn limit_damping_matches() {
    if !require("lmp", "limit_damping") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[grains]\ndiameter = 1.0\n\
[[grains.list]]\nx = 4.4\ny = 5.0\nvx = 1.0\n[[grains.list]]\nx = 5.6\ny = 5.0\nvx = -1.0\n\
[contact]\nmu = 0.0\ngamma_n = 400.0\nlimit_damping = true\n\
[[protocol]]\nkind = \"hold\"\nduration = 0.2\ndump_every = 10\n";
    let p = run_both_text(text, "lammps", tmp.path());
    let deck = std::fs::read_to_string(tmp.path().join("lammps/in.deck")).expect("deck");
    assert!(deck.contains(" limit_damping"));
    let lx = Scene::load(&p).expect("scene").domain.lx;
    let c = compare_dir(tmp.path(), "lammps", lx);
    eprintln!(
        "limit_damping head-on: max difference {:.2e}",
        c.max.kinematic().max(c.max.force)
    );
    assert!(
        c.max.kinematic() <= 1e-10 && c.max.force <= 1e-10,
        "{:?}",
        c.max
    );
}

/// Plate driving: `fix move linear V NULL 0.0 units box` (x prescribed in box
/// units, y integrated as `fix nve` under `fix aveforce`), a held plate
/// (`fix nve` + `fix setforce`), plate–plate exclusion, and a multi-segment
/// protocol (settle, a two-stop ramp of δ through `variable delta`, a final
/// settle) whose frames fall on the native steps, including the setup frames
/// and the final frame.
#[test]
fn moving_plate_ramp_and_dump_schedule_match() {
    if !require("lmp", "moving plate") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = "dt = 1e-4\nseed = 5\n[box]\nlx = 8.0\nly = 6.0\n\
[grains]\ncount = 12\ndiameter = 1.0\nwidth = 0.2\nmass = 1.0\nregion_y = [1.05, 4.95]\nvelocity = 0.5\n\
[[plates]]\nname = \"bottom\"\ny = 0.5\ndiameter = 1.0\ndrive_x = { mode = \"force\", per_delta = -40.0 }\ndrive_y = { mode = \"fixed\" }\n\
[[plates]]\nname = \"top\"\ny = 5.5\ndiameter = 1.0\ndrive_x = { mode = \"velocity\", value = 2.0 }\n\
drive_y = { mode = \"force\", force = -40.0, per_delta = 10.0 }\n\
[[protocol]]\nkind = \"settle\"\nduration = 0.0140\n\
[[protocol]]\nkind = \"ramp\"\ndeltas = [0.1, 0.3]\nsettle = 0.0140\nrecord = 0.0210\ndump_every = 70\n\
[[protocol]]\nkind = \"hold\"\nduration = 0.0140\ndelta = 0.3\ndump_every = 70\n\
[[protocol]]\nkind = \"settle\"\nduration = 0.0051\ndelta = 0.2\n";
    let p = run_both_text(text, "lammps", tmp.path());
    let sc = Scene::load(&p).expect("scene");
    let c = compare_dir(tmp.path(), "lammps", sc.domain.lx);
    let steps: Vec<u64> = c.frames.iter().map(|f| f.step).collect();
    assert_eq!(steps, dump_steps(&sc));
    // setup frames of the record segments at 280 and 630, step 840 (end of a
    // record segment and setup of the next) once, the final frame at 1031
    assert_eq!(
        steps,
        [280, 350, 420, 490, 630, 700, 770, 840, 910, 980, 1031]
    );
    eprintln!(
        "moving plate + ramp: frames at {steps:?}; max difference {:.2e}",
        c.max.kinematic().max(c.max.force)
    );
    assert!(
        c.max.kinematic() <= 1e-10 && c.max.force <= 1e-10,
        "{:?}",
        c.max
    );
    // the top plate moved at exactly 2 d/τ in x (box units, not lattice units)
    let frames = read_all(&tmp.path().join("lammps/grains.dump")).expect("dump");
    let last = frames.last().expect("frame");
    let (ty, vx) = (last.col("type").expect("type"), last.col("vx").expect("vx"));
    for r in 0..last.rows {
        if last.get(r, ty) == 3.0 {
            assert_eq!(last.get(r, vx), 2.0);
        }
    }
}

/// A box periodic in y too (`boundary p p p`): a collision across the y
/// boundary (minimum image in both directions).
#[test]
fn periodic_y_collision_matches() {
    if !require("lmp", "periodic y") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = "dt = 1e-4\n[box]\nlx = 6.0\nly = 6.0\nperiodic_y = true\n[grains]\ndiameter = 1.0\n\
[[grains.list]]\nx = 3.0\ny = 0.45\nvy = -1.0\nvx = 0.1\n[[grains.list]]\nx = 3.2\ny = 5.3\nvy = 1.0\nomega = 2.0\n\
[[protocol]]\nkind = \"hold\"\nduration = 0.5\ndump_every = 50\n";
    let p = run_both_text(text, "lammps", tmp.path());
    let deck = std::fs::read_to_string(tmp.path().join("lammps/in.deck")).expect("deck");
    assert!(deck.contains("boundary p p p"));
    let sc = Scene::load(&p).expect("scene");
    let frames = read_all(&tmp.path().join("lammps/contacts.dump")).expect("contacts");
    assert!(
        frames.iter().any(|f| f.rows > 0),
        "the grains must touch across y"
    );
    // compare y modulo ly as well
    let (n, l) = (
        read_all(&tmp.path().join("native/grains.dump")).expect("native"),
        read_all(&tmp.path().join("lammps/grains.dump")).expect("lammps"),
    );
    let ly = sc.domain.ly();
    let mut d: f64 = 0.0;
    for (a, b) in n.iter().zip(&l) {
        for r in 0..a.rows {
            for (name, period) in [
                ("x", sc.domain.lx),
                ("y", ly),
                ("vx", 0.0),
                ("vy", 0.0),
                ("omegaz", 0.0),
            ] {
                let (ca, cb) = (a.col(name).expect("col"), b.col(name).expect("col"));
                let mut e = a.get(r, ca) - b.get(r, cb);
                if period > 0.0 {
                    e -= period * (e / period).round();
                }
                d = d.max(e.abs());
            }
        }
    }
    eprintln!("periodic y: max difference {d:.2e}");
    assert!(d <= 1e-10, "{d:e}");
}

/// Max difference of two contact dumps (rows matched by pair, oriented
/// id1 < id2, forces relative to the largest |fn|).
fn compare_contacts(a: &std::path::Path, b: &std::path::Path) -> (f64, usize) {
    let fa = read_all(a).expect("contacts a");
    let fb = read_all(b).expect("contacts b");
    assert_eq!(fa.len(), fb.len(), "frame counts");
    let rows = |f: &granflow::dump::Frame| -> HashMap<(u32, u32), [f64; 5]> {
        let col = |n: &str| f.col(n).unwrap_or_else(|| panic!("column {n}"));
        let c = [
            col("id1"),
            col("id2"),
            col("dist"),
            col("fn"),
            col("ftx"),
            col("fty"),
            col("ft"),
        ];
        (0..f.rows)
            .map(|r| {
                let (i, j) = (f.get(r, c[0]) as u32, f.get(r, c[1]) as u32);
                let s = if i < j { 1.0 } else { -1.0 };
                (
                    (i.min(j), i.max(j)),
                    [
                        f.get(r, c[2]),
                        f.get(r, c[3]),
                        s * f.get(r, c[4]),
                        s * f.get(r, c[5]),
                        f.get(r, c[6]),
                    ],
                )
            })
            .collect()
    };
    let fmax = fa
        .iter()
        .flat_map(|f| rows(f).into_values().map(|v| v[1].abs()))
        .fold(1e-300, f64::max);
    let (mut d, mut n) = (0.0f64, 0);
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(x.step, y.step);
        let (rx, ry) = (rows(x), rows(y));
        assert_eq!(rx.len(), ry.len(), "contacts at step {}", x.step);
        for (k, v) in &rx {
            let w = ry
                .get(k)
                .unwrap_or_else(|| panic!("pair {k:?} missing at step {}", x.step));
            d = d.max((v[0] - w[0]).abs());
            for m in 1..5 {
                d = d.max((v[m] - w[m]).abs() / fmax);
            }
            n += 1;
        }
    }
    (d, n)
}

/// `[output] contact_values = "single"` makes the native contact dump hold
/// what LAMMPS writes (the same reader and the same numbers for either engine).
#[test]
fn native_contact_dump_can_hold_lammps_single_values() {
    if !require("lmp", "contact_values = single") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = format!(
        "{OBLIQUE}[output]\ncontact_values = \"single\"\n[[protocol]]\nkind = \"hold\"\nduration = 0.2\ndump_every = 1\n"
    );
    run_both_text(&text, "lammps", tmp.path());
    let (d, n) = compare_contacts(
        &tmp.path().join("native/contacts.dump"),
        &tmp.path().join("lammps/contacts.dump"),
    );
    eprintln!("contact dumps, contact_values = single: {n} rows, max difference {d:.2e}");
    assert!(n > 10 && d <= 1e-10, "{n} rows, {d:e}");
}

/// Age-reconstruction bursts (`burst = [frames, spacing]`) are written by
/// LAMMPS through `dump_modify every v_next` at exactly the native steps, and
/// the trajectories agree there.
#[test]
fn burst_dump_schedule_matches_native() {
    if !require("lmp", "burst dump schedule") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = std::fs::read_to_string(scene("verify/head-on.toml"))
        .expect("scene")
        .replace("dump_every = 10", "dump_every = 250\nburst = [4, 20]");
    run_both_text(&text, "lammps", tmp.path());
    let dir = tmp.path();
    let steps = |p: &std::path::Path| -> Vec<u64> {
        read_all(p).expect("dump").iter().map(|f| f.step).collect()
    };
    let native = steps(&dir.join("native/grains.dump"));
    let lammps = steps(&dir.join("lammps/grains.dump"));
    assert_eq!(native[..6], [0, 190, 210, 230, 250, 440]);
    assert_eq!(native, lammps);
    // the contact frames: the samples with every column in contacts.dump,
    // the burst frames' ids alone in contact_ids.dump, together the
    // native frames (granflow::dump::ContactFrames merges them)
    let samples = steps(&dir.join("lammps/contacts.dump"));
    let bursts = steps(&dir.join("lammps/contact_ids.dump"));
    assert_eq!(samples[..3], [0, 250, 500]);
    assert_eq!(bursts[..4], [190, 210, 230, 440]);
    let ids = read_all(&dir.join("lammps/contact_ids.dump")).expect("dump");
    assert!(ids.iter().all(|f| f.columns == ["id1", "id2"]));
    let merged: Vec<u64> = granflow::dump::ContactFrames::open(&dir.join("lammps"), true)
        .expect("contact frames")
        .map(|f| f.expect("frame").step)
        .collect();
    assert_eq!(merged, native);
    let c = compare_dir(dir, "lammps", 10.0);
    assert!(c.max.kinematic() <= 1e-10, "{:?}", c.max);
}

/// The ids-only burst frames of a LAMMPS deck (`contact_ids.dump`) name
/// the contacts a full contact frame names: on a resting stack, whose
/// trajectory agrees with the native one to round-off (3 grains on a
/// plate, 3 or more contacts once landed), each burst frame's
/// pairs are the native frame's of that step.
#[test]
fn burst_contact_ids_are_the_contacts_of_the_step() {
    if !require("lmp", "burst contact ids") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = std::fs::read_to_string(scene("verify/stack.toml"))
        .expect("scene")
        .replace("dump_every = 200", "dump_every = 2000\nburst = [3, 100]");
    run_both_text(&text, "lammps", tmp.path());
    let native = read_all(&tmp.path().join("native/contacts.dump")).expect("dump");
    let bursts = read_all(&tmp.path().join("lammps/contact_ids.dump")).expect("dump");
    assert_eq!(
        bursts.len(),
        60,
        "two burst frames before each of 30 samples"
    );
    for b in &bursts {
        let n = native
            .iter()
            .find(|f| f.step == b.step)
            .expect("native frame");
        assert_eq!(contact_pairs(b), contact_pairs(n), "step {}", b.step);
    }
    // not a vacuous comparison: the grains land and bounce, and 36 of the
    // 60 burst frames hold 3 or more contacts (2026-12-23)
    let touching = bursts.iter().filter(|f| f.rows >= 3).count();
    assert!(
        touching >= 30,
        "{touching} of 60 burst frames with 3 or more contacts"
    );
}

/// This LAMMPS version has no `dump_modify colname` (added in later
/// versions), so contact-dump columns keep their compute names and the
/// reader maps them (`lammps::CONTACT_ALIASES`).
#[test]
fn dump_modify_colname_is_unsupported() {
    if !require("lmp", "colname") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let sc = Scene::load(&scene("verify/head-on.toml")).expect("scene");
    let (deck, data) =
        granflow::reference::generate(&sc, granflow::reference::Engine::Lammps, "t").expect("deck");
    let line = deck
        .lines()
        .find(|l| l.starts_with("dump_modify gf_contacts"))
        .expect("contact dump_modify")
        .to_string();
    let with_colname = deck.replace(&line, &format!("{line} colname 1 id1"));
    std::fs::write(tmp.path().join("in.deck"), with_colname).expect("deck");
    std::fs::write(tmp.path().join("data.grains"), data).expect("data");
    let err =
        granflow::reference::run_deck(granflow::reference::Engine::Lammps, tmp.path(), |_| {})
            .expect_err("colname must be refused");
    assert!(
        err.to_string().contains("Illegal dump_modify command"),
        "{err}"
    );
}

/// The measured stress (kinetic + contact parts from the dumps) equals
/// LAMMPS' own `compute pressure` tensor to round-off: at the setup call of a
/// `run` the forces and the per-contact output of `single()` are computed
/// with the same (full-step) velocities and the same stored history, so the
/// dumped contact forces are the forces LAMMPS' virial summed.
#[test]
fn measured_stress_matches_lammps_compute_pressure() {
    if !require("lmp", "pressure cross-check") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    // the Couette cell compressed for 1 τ and sheared for 0.5 τ: a dense, flowing packing
    let base = std::fs::read_to_string(scene("couette.toml")).expect("scene");
    let text = base[..base.find("[[protocol]]").expect("protocol")].to_string()
        + "[[protocol]]\nkind = \"settle\"\nduration = 1.0\n\n\
           [[protocol]]\nkind = \"settle\"\nduration = 0.5\ndelta = 0.4\n\n\
           [[protocol]]\nkind = \"hold\"\nduration = 0.0001\ndelta = 0.4\ndump_every = 1\n";
    let path = tmp.path().join("scene.toml");
    std::fs::write(&path, &text).expect("write");
    let sc = Scene::load(&path).expect("scene");
    let (deck, data) =
        granflow::reference::generate(&sc, granflow::reference::Engine::Lammps, "t").expect("deck");
    let deck = deck.replace(
        "thermo_style custom step time ke atoms",
        "thermo_style custom step pxx pyy pxy\nthermo_modify format float %.17g",
    );
    std::fs::write(tmp.path().join("in.deck"), deck).expect("deck");
    std::fs::write(tmp.path().join("data.grains"), data).expect("data");
    granflow::reference::run_deck(granflow::reference::Engine::Lammps, tmp.path(), |_| {})
        .expect("lmp");
    // LAMMPS' pressure tensor at the setup of the recorded run (step 15000):
    // the log prints step 15000 twice, at the end of the previous run (forces
    // with half-step velocities) and at this run's setup; the second is the one
    let log = std::fs::read_to_string(tmp.path().join("log.lammps")).expect("log");
    let row: Vec<f64> = log
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .rfind(|w| w.len() == 4 && w[0] == "15000")
        .map(|w| w[1..].iter().map(|v| v.parse().expect("number")).collect())
        .expect("thermo line at step 15000");
    let grains = read_all(&tmp.path().join("grains.dump")).expect("grains");
    let contacts = read_all(&tmp.path().join("contacts.dump")).expect("contacts");
    let (g, c) = grains
        .iter()
        .zip(&contacts)
        .find(|(g, _)| g.step == 15000)
        .expect("frame at step 15000");
    assert!(
        c.rows > 100,
        "too few contacts ({}) for a meaningful check",
        c.rows
    );
    let snap = granflow::measure::files::snapshot(
        g,
        c,
        false,
        (
            &tmp.path().join("grains.dump"),
            &tmp.path().join("contacts.dump"),
        ),
        false,
    )
    .expect("snapshot");
    let p = granflow::measure::frame::box_pressure(&snap);
    let ours = [p[0][0], p[1][1], p[0][1]];
    eprintln!(
        "LAMMPS pxx pyy pxy = {row:?}; measured = {ours:?}; {} contacts",
        c.rows
    );
    let scale = row.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for (a, b) in ours.iter().zip(&row) {
        assert!((a - b).abs() <= 1e-12 * scale, "{a} vs {b}");
    }
}

/// Run a generated deck in a fresh directory under `dir/name`; returns it.
fn run_generated(
    sc: &Scene,
    opts: granflow::reference::DeckOptions,
    dir: &std::path::Path,
    name: &str,
) -> std::path::PathBuf {
    use granflow::reference::{write_deck_with, Engine};
    let d = dir.join(name);
    write_deck_with(sc, Engine::Lammps, &d, "tiny-ramp", opts).expect("deck");
    granflow::reference::run_deck(Engine::Lammps, &d, |_| {}).expect("lmp");
    d
}

fn tiny_ramp() -> Scene {
    Scene::load(&root().join("tests/scenes/tiny-ramp.toml")).expect("scene")
}

/// An equal-style variable referenced in another formula (`v_delta` in
/// `(F+P*v_delta)/N`) enters it as text at 15 significant digits (LAMMPS'
/// `retrieve` prints `%.15g`), so δ-variable decks apply δ rounded (a ramp's
/// 0.30000000000000004 as 0.3) while the native engine and the decks' plate
/// forces as numbers keep δ's bits. Confirmed three ways on a ramp whose δ
/// need 17 digits: the variable deck equals, byte for byte, the number deck
/// of the same ramp with δ written at 15 digits, and the number deck of the
/// exact δ differs (from the first stop at such a δ); the number deck also
/// shows that a `fix aveforce` redefined with the same ID keeps its place.
#[test]
fn delta_variables_round_delta_to_15_digits_and_plate_force_numbers_do_not() {
    use granflow::reference::{DeckOptions, PlateForces};
    if !require("lmp", "delta variables") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let exact = tiny_ramp();
    // the ramp's upper stop is 0.1 + 0.2 = 0.30000000000000004, not 0.3
    assert!(exact
        .segments
        .iter()
        .any(|s| s.delta != 0.3 && (s.delta - 0.3).abs() < 1e-15));
    // the same ramp with δ at 15 significant digits (`deltas` keeps literals)
    let text = std::fs::read_to_string(root().join("tests/scenes/tiny-ramp.toml"))
        .expect("scene")
        .replace(
            "from = 0.1\nto = 0.3\nstep = 0.2\nback_to = 0.1",
            "deltas = [0.1, 0.3, 0.1]",
        );
    let rounded_path = tmp.path().join("tiny-ramp-15.toml");
    std::fs::write(
        &rounded_path,
        text.replace("../../scenes/", &format!("{}/scenes/", root().display())),
    )
    .expect("write");
    let rounded = Scene::load(&rounded_path).expect("rounded scene");
    let var = DeckOptions {
        plate_forces: PlateForces::Variables,
        ..DeckOptions::default()
    };
    let a = run_generated(&exact, var, tmp.path(), "variables");
    let b = run_generated(&rounded, DeckOptions::default(), tmp.path(), "numbers-15");
    let c = run_generated(&exact, DeckOptions::default(), tmp.path(), "numbers");
    let deck = std::fs::read_to_string(c.join("in.deck")).expect("deck");
    assert!(!deck.contains("v_delta") && deck.matches("aveforce").count() > 3);
    for f in ["grains.dump", "contacts.dump"] {
        let read = |d: &std::path::Path| std::fs::read(d.join(f)).expect(f);
        assert!(
            read(&a) == read(&b),
            "{f}: variables differ from numbers at 15 digits"
        );
        assert!(read(&a) != read(&c), "{f}: the exact δ must show");
    }
    // identical up to the first stop at a 17-digit δ (setup at step 12000)
    let (fa, fc) = (
        read_all(&a.join("grains.dump")).expect("dump"),
        read_all(&c.join("grains.dump")).expect("dump"),
    );
    let first = fa
        .iter()
        .zip(&fc)
        .find(|(x, y)| {
            x.values
                .iter()
                .zip(&y.values)
                .any(|(u, v)| u.to_bits() != v.to_bits())
        })
        .map(|(x, _)| x.step);
    assert_eq!(first, Some(12000));
}

/// The statistical decks' dumps (`%a` floats, only the measured columns,
/// no `fix enforce2d`) hold the same bits as the full `%.17g` dumps of the
/// same run in every column they keep, and measure to the same stops
/// (unsorted atoms; sorting changes the summation order, see
/// `sorted_statistical_deck_measures_the_same_stops`).
/// The frames of a run directory's grain dumps (text, or a statistical
/// deck's binary series), in order.
fn grain_frames(dir: &std::path::Path) -> Vec<granflow::dump::Frame> {
    let files = granflow::reference::grain_dump_files(dir);
    assert!(!files.is_empty(), "no grain dump in {}", dir.display());
    granflow::dump::DumpSeries::new(files)
        .collect::<Result<_, _>>()
        .expect("grain dump")
}

/// Frames `b` hold the same steps, rows and, column by column, the same
/// bits as `a` (whose columns may be more).
fn same_bits(a: &[granflow::dump::Frame], b: &[granflow::dump::Frame], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: frames");
    for (fa, fb) in a.iter().zip(b) {
        assert_eq!(
            (fa.step, fa.rows, fa.bounds),
            (fb.step, fb.rows, fb.bounds),
            "{what}"
        );
        for (cb, name) in fb.columns.iter().enumerate() {
            let ca = fa.col(name).expect("column of the full dump");
            for r in 0..fb.rows {
                assert_eq!(
                    fa.get(r, ca).to_bits(),
                    fb.get(r, cb).to_bits(),
                    "{what} step {} row {r} column {name}",
                    fa.step
                );
            }
        }
    }
}

/// The statistical decks' dumps hold the trajectory's values exactly: the
/// measured columns in `%a` (text) and in LAMMPS' binary format (the grain
/// dump of `DeckOptions::measurement`, one `grains.NNNN.bin` per recorded
/// segment because a binary dump cannot append) read back to the bits of
/// the full `%.17g` dump, and all three measure to the same stops.
#[test]
fn hex_and_binary_dumps_of_measured_columns_read_back_exactly() {
    use granflow::reference::DeckOptions;
    if !require("lmp", "hex float and binary dumps") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let sc = tiny_ramp();
    let hex_opts = DeckOptions {
        binary_grains: false,
        ..DeckOptions::measurement()
    };
    let full = run_generated(&sc, DeckOptions::default(), tmp.path(), "full");
    let hex = run_generated(&sc, hex_opts, tmp.path(), "hex");
    let bin = run_generated(&sc, DeckOptions::measurement(), tmp.path(), "binary");
    let deck = std::fs::read_to_string(hex.join("in.deck")).expect("deck");
    assert!(!deck.contains("enforce2d"), "trimmed deck");
    let text = std::fs::read_to_string(hex.join("grains.dump")).expect("dump");
    assert!(text.contains(" 0x1."), "floats in hex");
    let files = granflow::reference::grain_dump_files(&bin);
    assert!(
        !bin.join("grains.dump").exists() && files.len() == 3,
        "{files:?}"
    );
    let reference = grain_frames(&full);
    same_bits(&reference, &grain_frames(&hex), "hex grains");
    same_bits(&reference, &grain_frames(&bin), "binary grains");
    for d in [&hex, &bin] {
        let c = "contacts.dump";
        same_bits(
            &read_all(&full.join(c)).expect(c),
            &read_all(&d.join(c)).expect(c),
            c,
        );
    }
    assert_eq!(
        grain_frames(&bin)[0].columns.join(" "),
        granflow::reference::lammps::MEASURED_GRAIN_KEYWORDS
    );
    let stops = |d: &std::path::Path| {
        let rows = granflow::measure::files::measure_dir(&sc, d).expect("measure");
        serde_json::to_string(&rows).expect("json")
    };
    let x = stops(&full);
    assert_eq!(x, stops(&hex));
    assert_eq!(x, stops(&bin));
    assert_eq!(
        granflow::measure::files::measure_dir(&sc, &full)
            .expect("measure")
            .len(),
        3,
        "three stops measured"
    );
}

/// The fixes a statistical deck leaves out change no bit of the trajectory:
/// `fix enforce2d` (every z component is already 0 in 2D) and the
/// integrator and `fix setforce` of a plate held in x and y at rest.
/// settle-200 (gravity, a held rough plate) gives the same bytes of the
/// measured columns with and without them. (Without `fix setforce` a held
/// plate's dumped force is its contact force rather than 0; the measured
/// columns hold no forces.)
#[test]
fn trimmed_fixes_change_no_bit() {
    use granflow::reference::DeckOptions;
    if !require("lmp", "trimmed fixes") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let sc = Scene::load(&scene("verify/settle-200.toml")).expect("scene");
    let all = DeckOptions {
        columns: granflow::reference::Columns::Measured,
        ..DeckOptions::default()
    };
    let trimmed = DeckOptions {
        trim_fixes: true,
        ..all
    };
    let a = run_generated(&sc, all, tmp.path(), "all-fixes");
    let b = run_generated(&sc, trimmed, tmp.path(), "trimmed");
    let deck = |d: &std::path::Path| std::fs::read_to_string(d.join("in.deck")).expect("deck");
    let (da, db) = (deck(&a), deck(&b));
    for fix in ["enforce2d", "plate_bottom_nve", "setforce"] {
        assert!(da.contains(fix) && !db.contains(fix), "{fix}");
    }
    for f in ["grains.dump", "contacts.dump"] {
        let read = |d: &std::path::Path| std::fs::read(d.join(f)).expect(f);
        assert!(read(&a) == read(&b), "{f}: trimmed deck differs");
    }
}

/// A statistical deck of a large scene sorts atoms (LAMMPS' default, every
/// 1000 steps; `DeckOptions::measurement_for`): its dump rows leave id
/// order, the reader takes grains by id, and the run measures to the same
/// stops as the unsorted deck within their errors (the two trajectories
/// part at round-off, so not bit for bit). Shown on the small tiny ramp
/// with sorting forced on.
#[test]
fn sorted_statistical_deck_measures_the_same_stops() {
    use granflow::reference::DeckOptions;
    if !require("lmp", "sorted statistical deck") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let sc = tiny_ramp();
    let sorted = DeckOptions {
        atom_sort: true,
        ..DeckOptions::measurement()
    };
    assert!(
        !DeckOptions::measurement_for(&sc).atom_sort,
        "550 grains: unsorted"
    );
    let a = run_generated(&sc, DeckOptions::measurement(), tmp.path(), "unsorted");
    let b = run_generated(&sc, sorted, tmp.path(), "sorted");
    let deck = std::fs::read_to_string(b.join("in.deck")).expect("deck");
    assert!(deck.contains("atom_modify map array\n"), "default sorting");
    assert!(last_frame_leaves_id_order(&b), "rows sorted in space");
    let (x, y) = (
        granflow::measure::files::measure_dir(&sc, &a).expect("measure unsorted"),
        granflow::measure::files::measure_dir(&sc, &b).expect("measure sorted"),
    );
    assert_eq!(x.len(), 3);
    assert_eq!(y.len(), 3);
    for (u, v) in x.iter().zip(&y) {
        let (ru, rv) = (&u.result.rho, &v.result.rho);
        let e = (ru.err * ru.err + rv.err * rv.err).sqrt();
        // 4σ as the statistical tier (golden/README.md), floor 0.005 on ρ
        assert!(
            (ru.mean - rv.mean).abs() <= (4.0 * e).max(0.005),
            "ρ {} ± {} unsorted, {} ± {} sorted",
            ru.mean,
            ru.err,
            rv.mean,
            rv.err
        );
    }
}

/// A scene that starts from a state (`grains.state`): LAMMPS reads the data
/// file's plate atoms where the native run left them, with their
/// velocities (the force-driven y of the top plate moving, its x off the
/// initial row), and `fix move linear` starts from those positions. The
/// trajectory of both engines from the state agrees to round-off.
#[test]
fn both_engines_start_from_a_written_state_alike() {
    if !require("lmp", "start from a state") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let base = "dt = 1e-4\nseed = 5\n[box]\nlx = 8.0\nly = 6.0\n\
[grains]\ncount = 12\ndiameter = 1.0\nwidth = 0.2\nmass = 1.0\nregion_y = [1.05, 4.95]\nvelocity = 0.5\n\
[[plates]]\nname = \"bottom\"\ny = 0.5\ndiameter = 1.0\ndrive_x = { mode = \"fixed\" }\ndrive_y = { mode = \"fixed\" }\n\
[[plates]]\nname = \"top\"\ny = 5.5\ndiameter = 1.0\ndrive_x = { mode = \"velocity\", value = 2.3 }\n\
drive_y = { mode = \"force\", force = -40.0 }\n";
    let first = tmp.path().join("first.toml");
    std::fs::write(
        &first,
        format!("{base}[[protocol]]\nkind = \"settle\"\nduration = 0.0437\n"),
    )
    .expect("write");
    let state = tmp.path().join("s.data");
    granflow()
        .args(["run", "--quiet", "--no-dumps", "--out"])
        .arg(tmp.path().join("first"))
        .arg("--state-out")
        .arg(&state)
        .arg(&first)
        .assert()
        .success();
    let text = format!(
        "{}[[protocol]]\nkind = \"hold\"\nduration = 0.03\ndump_every = 50\n",
        base.replace("velocity = 0.5\n", "velocity = 0.5\nstate = \"s.data\"\n")
    );
    let p = run_both_text(&text, "lammps", tmp.path());
    let sc = Scene::load(&p).expect("scene");
    let top = sc.plates[1]
        .start
        .as_ref()
        .expect("the top plate starts from the state");
    assert!(top[0].v[1] != 0.0 && top[0].x[0] != 0.5, "{:?}", top[0]);
    let c = compare_dir(tmp.path(), "lammps", sc.domain.lx);
    eprintln!(
        "from a state: {} frames; max difference {:.2e}",
        c.frames.len(),
        c.max.kinematic().max(c.max.force)
    );
    assert!(c.frames.len() >= 6);
    assert!(
        c.max.kinematic() <= 1e-10 && c.max.force <= 1e-10,
        "{:?}",
        c.max
    );
}

/// A serial engine start gets a session directory base of its own, which
/// Open MPI 4.1 uses for the singleton's session directory (an `ompi.*`
/// entry appears in it while `lmp` runs) and which is removed once the
/// guard is dropped; singletons sharing the default `/tmp/ompi.<host>.<uid>`
/// failed in `MPI_Init` when started at once (`runner::serial_mpi_start`).
#[test]
fn a_serial_engine_start_keeps_its_open_mpi_session_to_itself() {
    if !require("lmp", "Open MPI session directory") {
        return;
    }
    if std::env::var_os("OMPI_MCA_orte_tmpdir_base").is_some() {
        eprintln!("the environment sets OMPI_MCA_orte_tmpdir_base: the harness keeps it");
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    std::fs::write(tmp.path().join("in.deck"), "shell sleep 1\n").expect("deck");
    let mut cmd = std::process::Command::new("lmp");
    let session = granflow::reference::runner::serial_mpi_start(&mut cmd);
    let base = cmd
        .get_envs()
        .find(|(k, _)| *k == "OMPI_MCA_orte_tmpdir_base")
        .and_then(|(_, v)| v)
        .map(std::path::PathBuf::from)
        .expect("a session base of this start's own");
    assert!(base.is_dir(), "{} made before the start", base.display());
    let mut child = cmd
        .current_dir(tmp.path())
        .args(["-in", "in.deck", "-log", "none", "-screen", "none"])
        .spawn()
        .expect("lmp");
    // until Open MPI has made its directory or the engine has exited (at
    // most 30 s: a loaded host starts it late)
    let mut used = false;
    for _ in 0..1500 {
        let entries = std::fs::read_dir(&base).expect("base").flatten();
        used |= entries
            .into_iter()
            .any(|e| e.file_name().to_string_lossy().starts_with("ompi."));
        if used || child.try_wait().expect("lmp").is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(child.wait().expect("lmp").success(), "lmp failed");
    assert!(
        used,
        "Open MPI made no session directory in {}",
        base.display()
    );
    drop(session);
    assert!(!base.exists(), "{} left behind", base.display());
}
