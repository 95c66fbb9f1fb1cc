//! The measurement pipeline on native runs: age reconstruction from dump
//! frames against the engine's exact ages.

use granflow::engine::System;
use granflow::measure::pipeline::settings_for;
use granflow::measure::snapshot::Snapshot;
use granflow::measure::stop::StopAccumulator;
use granflow::scene::Scene;

/// Strip the exact contact ages (what a dump cannot give): the ages are then
/// reconstructed from consecutive frames. The sliding flags are kept, so that
/// this measures the age reconstruction alone (the Coulomb test without
/// flags has its own test below).
fn without_ages(mut s: Snapshot) -> Snapshot {
    for c in &mut s.contacts {
        c.age = None;
    }
    s
}

#[test]
fn reconstructed_contact_ages_converge_to_exact_as_the_dump_interval_falls() {
    let sc = Scene::load(&crate::common::repo("scenes/couette.toml")).expect("scene");
    let settings = settings_for(&sc);
    let mut sys = System::new(&sc).expect("state");
    // compress, then shear in the flowing range
    sys.setup(0.0);
    for _ in 0..40_000 {
        sys.step();
    }
    sys.setup(0.35);
    for _ in 0..10_000 {
        sys.step();
    }
    let t_c_steps = settings.classifier.t_c / sc.dt;
    let intervals = [5u64, 10, 25, 50, 100];
    let mut exact: Vec<StopAccumulator> = intervals
        .iter()
        .map(|_| StopAccumulator::new(settings))
        .collect();
    let mut rec: Vec<StopAccumulator> = intervals
        .iter()
        .map(|_| StopAccumulator::new(settings))
        .collect();
    for _ in 0..20_000 {
        sys.step();
        for (k, &every) in intervals.iter().enumerate() {
            if sys.step.is_multiple_of(every) {
                let snap = Snapshot::from_system(&sys);
                exact[k].push(&snap);
                rec[k].push(&without_ages(snap));
            }
        }
    }
    // Bursts: samples every 500 steps, each preceded by 5 frames spaced 10
    // steps (spanning t_c); only the samples enter the statistics.
    let burst_steps = |s: u64| {
        let back = (500 - s % 500) % 500;
        back.is_multiple_of(10) && back / 10 < 6
    };
    let mut burst_settings = settings;
    burst_settings.sample_every = Some(500);
    let mut burst_rec = StopAccumulator::new(burst_settings);
    let mut burst_exact = StopAccumulator::new(burst_settings);
    for _ in 0..30_000 {
        sys.step();
        if burst_steps(sys.step) {
            let snap = Snapshot::from_system(&sys);
            burst_exact.push(&snap);
            burst_rec.push(&without_ages(snap));
        }
    }
    let (be, br) = (
        burst_exact.finish().expect("frames"),
        burst_rec.finish().expect("frames"),
    );
    println!(
        "bursts (6 frames at t_c/5 before each sample every 500 steps): ρ exact {:.4} ± {:.4}, reconstructed {:.4} ({} samples)",
        be.rho.mean, be.rho.err, br.rho.mean, br.frames
    );
    assert_eq!(be.frames, br.frames);
    assert!((be.rho.mean - br.rho.mean).abs() <= 0.005);

    let mut errors = Vec::new();
    let exact: Vec<_> = exact.iter().map(|a| a.finish().expect("frames")).collect();
    for (k, &every) in intervals.iter().enumerate() {
        let e = &exact[k];
        let r = rec[k].finish().expect("frames");
        let err = r.rho.mean - e.rho.mean;
        println!(
            "dump every {every:>3} steps ({:.2} t_c): ρ exact {:.4} ± {:.4}, reconstructed {:.4} (error {err:+.4})",
            every as f64 / t_c_steps,
            e.rho.mean,
            e.rho.err,
            r.rho.mean
        );
        errors.push(err.abs());
        // the exact-age result does not depend on the interval beyond its
        // error (the samples are of one trajectory: 3 of the coarser one's
        // errors, not of the combined two, bound the difference)
        let d = e.rho.mean - exact[0].rho.mean;
        assert!(
            e.rho.err > 0.0 && d.abs() <= 3.0 * e.rho.err,
            "every {every}: {d:+.4}"
        );
    }
    // Two effects: the reconstructed age is a lower bound (contacts look
    // younger, ρ lower), and a contact that breaks and re-forms between two
    // frames looks continuous (older, ρ higher); the second wins here. The
    // error is largest near an interval of t_c and falls towards zero with the
    // interval; at ≤ t_c/5 it is far below the block error (measured: 2e-4 at
    // t_c/10, 1.3e-3 at t_c/5, 2.4e-2 at t_c, block error 1.3e-2).
    assert!(errors[0] <= 0.005, "error at t_c/10: {}", errors[0]);
    assert!(errors[1] <= 0.005, "error at t_c/5: {}", errors[1]);
    assert!(
        errors[3] > errors[1] && errors[1] > errors[0],
        "error does not grow with the interval"
    );
}

#[test]
fn in_memory_and_dump_measurements_are_identical() {
    // The same native run measured from memory (run --measure) and from its
    // dumps (measure DIR): the dumps round-trip f64, so the numbers agree bit
    // for bit. A short Couette ramp with bursts.
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("short.toml");
    let parent = std::fs::canonicalize(crate::common::repo("scenes/couette.toml")).expect("path");
    std::fs::write(
        &scene,
        format!(
            "extends = {:?}\nname = \"short\"\n[[protocol]]\nkind = \"settle\"\nduration = 1.0\n\
             [[protocol]]\nkind = \"ramp\"\ndeltas = [0.2, 0.4]\nsettle = 0.2\nrecord = 0.3\ndump_every = 200\nburst = [6, 10]\n",
            parent.display().to_string()
        ),
    )
    .expect("write");
    let out = dir.path().join("run");
    crate::common::granflow()
        .args(["run", "--quiet", "--measure"])
        .arg(&scene)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let memory: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stops.json")).expect("read"))
            .expect("json");
    let from_dumps = out.join("from-dumps.json");
    crate::common::granflow()
        .arg("measure")
        .arg(&out)
        .arg("--out")
        .arg(&from_dumps)
        .assert()
        .success();
    let dumps: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&from_dumps).expect("read")).expect("json");
    assert_eq!(memory.as_array().map(|a| a.len()), Some(2));
    assert_eq!(memory, dumps);
    // the CSV tables beside the JSON summary: identical between the two
    // paths, with the documented headers, one row per stop / bin / window,
    // and the stop means equal to the JSON's
    use granflow::measure::pipeline::{PROFILES_CSV_HEADER, RHO_T_CSV_HEADER, STOPS_CSV_HEADER};
    for (a, b, header) in [
        ("stops.csv", "from-dumps.csv", STOPS_CSV_HEADER),
        (
            "stops-profiles.csv",
            "from-dumps-profiles.csv",
            PROFILES_CSV_HEADER,
        ),
        ("stops-rho-t.csv", "from-dumps-rho-t.csv", RHO_T_CSV_HEADER),
    ] {
        let ta = std::fs::read_to_string(out.join(a)).expect(a);
        let tb = std::fs::read_to_string(out.join(b)).expect(b);
        assert_eq!(ta, tb, "{a} differs from {b}");
        assert_eq!(ta.lines().next(), Some(header));
        // with the `parquet` feature each table has a Parquet twin holding
        // the same values (its CSV rendering is the CSV file, floats exact)
        #[cfg(feature = "parquet")]
        {
            let pq = out.join(a.replace(".csv", ".parquet"));
            let bytes = std::fs::read(&pq).expect("parquet twin");
            let back = granflow::table::Table::from_parquet(&bytes).expect("parquet reads");
            assert_eq!(back.csv(), ta, "{} differs from {a}", pq.display());
        }
    }
    let stops = std::fs::read_to_string(out.join("stops.csv")).expect("csv");
    let cols: Vec<&str> = STOPS_CSV_HEADER.split(',').collect();
    let rows: Vec<Vec<&str>> = stops
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 2);
    for (row, stop) in rows.iter().zip(memory.as_array().expect("array")) {
        assert_eq!(row.len(), cols.len());
        let col = |name: &str| -> f64 {
            let k = cols.iter().position(|c| *c == name).expect(name);
            row[k].parse().expect("number")
        };
        assert_eq!(col("rho"), stop["rho"]["mean"].as_f64().expect("rho"));
        assert_eq!(
            col("gamma_dot_err"),
            stop["gamma_dot"]["err"].as_f64().expect("err")
        );
        assert_eq!(
            col("sigma_f_yx"),
            stop["sigma_fluid"][3]["mean"].as_f64().expect("sf")
        );
    }
    let nbins: usize = memory
        .as_array()
        .expect("array")
        .iter()
        .map(|s| s["profile"].as_array().map_or(0, |a| a.len()))
        .sum();
    let profiles = std::fs::read_to_string(out.join("stops-profiles.csv")).expect("csv");
    assert_eq!(profiles.lines().count(), nbins + 1);
}

#[test]
fn coulomb_test_on_single_values_reproduces_exact_sliding_flags() {
    // LAMMPS dumps per-contact forces from single() and no sliding flag; the
    // native engine can dump the same single() values with its exact flag.
    // The OP measured with the inferred flags (pipeline::SLIDE_TOL) must match
    // the one with exact flags; with a vanishing tolerance it is biased high.
    use granflow::measure::pipeline::SLIDE_TOL;
    let dir = tempfile::tempdir().expect("tempdir");
    let base = std::fs::read_to_string(crate::common::repo("scenes/couette.toml")).expect("scene");
    let text = base[..base.find("[[protocol]]").expect("protocol")].to_string()
        + "[output]\ncontact_values = \"single\"\n\n[[protocol]]\nkind = \"settle\"\nduration = 2.0\n\n\
           [[protocol]]\nkind = \"settle\"\nduration = 2.0\ndelta = 0.4\n\n\
           [[protocol]]\nkind = \"hold\"\nduration = 1.0\ndelta = 0.4\ndump_every = 100\n";
    let path = dir.path().join("single.toml");
    std::fs::write(&path, text).expect("write");
    let sc = Scene::load(&path).expect("scene");
    let out = dir.path().join("run");
    granflow::run::run_scene(&sc, &granflow::run::RunOptions::new(&out)).expect("run");
    let grains = granflow::dump::reader::read_all(&out.join("grains.dump")).expect("grains");
    let contacts = granflow::dump::reader::read_all(&out.join("contacts.dump")).expect("contacts");
    let base_settings = settings_for(&sc);
    let measure = |tol: f64, exact: bool| {
        let mut settings = base_settings;
        settings.classifier.slide_tol = tol;
        let mut acc = StopAccumulator::new(settings);
        for (g, c) in grains.iter().zip(&contacts) {
            let mut s = granflow::measure::files::snapshot(g, c, false, (&out, &out), false)
                .expect("snapshot");
            if !exact {
                for row in &mut s.contacts {
                    row.sliding = None;
                }
            }
            acc.push(&s);
        }
        acc.finish().expect("frames").rho.mean
    };
    let exact = measure(SLIDE_TOL, true);
    let inferred = measure(SLIDE_TOL, false);
    let naive = measure(1e-9, false);
    println!("ρ with exact flags {exact:.4}, inferred (tol {SLIDE_TOL}) {inferred:.4}, inferred (tol 1e-9) {naive:.4}");
    assert!((inferred - exact).abs() <= 0.01, "{inferred} vs {exact}");
    assert!(
        naive - exact > 0.02,
        "the naive test should be biased high: {naive} vs {exact}"
    );
}

#[test]
fn plate_velocities_are_measured_per_stop() {
    // The thick layer's top plate moves at a prescribed V = 5 and its bottom
    // plate is fixed: the stop's plate velocities are exactly 5 and 0 with
    // zero spread; a short hold of a small cell keeps it fast.
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("plates.toml");
    let parent =
        std::fs::canonicalize(crate::common::repo("scenes/verify/shear-200.toml")).expect("path");
    std::fs::write(
        &scene,
        format!(
            "extends = {:?}\nname = \"plates\"\n\
             [[plates]]\nname = \"bottom\"\ny = 0.5\ndiameter = 1.0\nspacing = 1.0\n\
             drive_x = {{ mode = \"fixed\" }}\ndrive_y = {{ mode = \"fixed\" }}\n\
             [[plates]]\nname = \"top\"\ny = 15.5\ndiameter = 1.0\nspacing = 1.0\n\
             drive_x = {{ mode = \"velocity\", value = 5.0 }}\ndrive_y = {{ mode = \"force\", force = -400.0 }}\n\
             [[protocol]]\nkind = \"hold\"\nduration = 0.2\ndump_every = 100\n",
            parent.display().to_string()
        ),
    )
    .expect("write");
    let sc = Scene::load(&scene).expect("scene");
    let rows = granflow::measure::files::measure_dir(&sc, &{
        let out = dir.path().join("run");
        crate::common::granflow()
            .args(["run", "--quiet"])
            .arg(&scene)
            .arg("--out")
            .arg(&out)
            .assert()
            .success();
        out
    })
    .expect("measure");
    let r = &rows.last().expect("a stop").result;
    assert_eq!(r.plate_vx[0].mean, 0.0);
    assert_eq!(r.plate_vx[1].mean, 5.0);
    assert_eq!(r.plate_vx[1].err, 0.0);
    assert!(
        r.height.mean > 10.0 && r.height.mean < 15.5,
        "height {:?}",
        r.height
    );
}

/// The normal load: the scene's `p_ext`, else the plate a force pushes
/// down (force / Lx), else none (δ undefined, not −σ_yx / 1).
#[test]
fn the_normal_load_is_p_ext_or_the_pushing_plate_or_none() {
    use granflow::measure::pipeline::normal_load;
    let couette = Scene::load(&crate::common::repo("scenes/couette.toml")).expect("scene");
    assert_eq!(normal_load(&couette), Some(20.0));
    assert_eq!(settings_for(&couette).p_ext, Some(20.0));
    let mut pushed = couette.clone();
    pushed.p_ext = None;
    let top = pushed.plates.iter().find_map(|p| match p.drive[1] {
        granflow::scene::Drive::Force { force, .. } if force < 0.0 => Some(force),
        _ => None,
    });
    let force = top.expect("couette's top plate is pushed down");
    assert_eq!(normal_load(&pushed), Some(-force / pushed.domain.lx));
    let head_on = Scene::load(&crate::common::repo("scenes/verify/head-on.toml")).expect("scene");
    assert_eq!(normal_load(&head_on), None);
    assert_eq!(settings_for(&head_on).p_ext, None);
}
