//! `cargo xtask golden [--check | --bless]` and `cargo xtask reference [--full]`.
//!
//! - `golden --check`: fresh native runs of the quick statistical scenes
//!   against their golden records (to round-off: the engine is
//!   deterministic), and with `lmp` present the LAMMPS runs too.
//! - `golden --bless [--scene NAME] [--engine native|lammps]`: rewrite the
//!   golden records from a fresh quick validation (native always, LAMMPS
//!   when `lmp` is present; only the matching scenes / engine) and print
//!   what changed.
//! - `reference [--full] [--lmp CMD]`: regenerate the LAMMPS reference data
//!   (quick or full run records, and the deterministic scenes' trajectory
//!   dumps), with progress, resumable (finished runs in target/validate/runs
//!   are kept); `--lmp` starts the statistical runs' LAMMPS (e.g. under MPI).

use std::path::Path;

use anyhow::{bail, Context, Result};
use granflow::compare::golden::{diff_records, NATIVE_REL_TOL};
use granflow::compare::suite::{self, golden_det_dump, golden_record_path, Tier};
use granflow::dump::writer::write_atomic;
use granflow::reference::{runner::available, Engine};

use crate::validate::{validate, Opts};
use granflow::compare::validation::Validation;

fn save_records(root: &Path, o: &Validation, engines: &[&str]) -> Result<usize> {
    let mut n = 0;
    for (sc, native, reference) in &o.stat {
        for r in native.iter().chain(reference) {
            if !engines.contains(&r.engine.as_str()) {
                continue;
            }
            let p = golden_record_path(root, o.tier, &sc.name, &r.engine, r.seed);
            if let Some(d) = p.parent() {
                std::fs::create_dir_all(d)?;
            }
            let mut r = r.clone();
            r.compact_partial();
            let r = &r;
            let mut json = serde_json::to_vec_pretty(r)?;
            json.push(b'\n');
            if let Ok(old) = std::fs::read_to_string(&p) {
                if let Ok(old) = serde_json::from_str(&old) {
                    for line in diff_records(r, &old, 0.0).iter().take(10) {
                        println!("  changed: {line}");
                    }
                }
            }
            write_atomic(&p, &json)?;
            n += 1;
        }
    }
    Ok(n)
}

/// Entry point of `cargo xtask golden`.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    match args {
        [a] if a == "--check" => check(root),
        [a, rest @ ..] if a == "--bless" => {
            let live = available(Engine::Lammps);
            let mut o = Opts::new(root, Tier::Quick);
            let mut only: Option<String> = None;
            let mut it = rest.iter();
            while let Some(a) = it.next() {
                match a.as_str() {
                    "--scene" => o.scene = Some(it.next().context("--scene needs a name")?.clone()),
                    "--engine" => only = Some(it.next().context("--engine needs native or lammps")?.clone()),
                    other => bail!("unknown option {other}; usage: cargo xtask golden --bless [--scene NAME] [--engine native|lammps]"),
                }
            }
            let outcome = validate(root, &o, live)?;
            let all: &[&str] = if live {
                &["native", "lammps"]
            } else {
                &["native"]
            };
            let engines: Vec<&str> = all
                .iter()
                .copied()
                .filter(|e| only.as_deref().is_none_or(|o| o == *e))
                .collect();
            let engines = &engines[..];
            let n = save_records(root, &outcome, engines)?;
            println!("blessed {n} golden records ({})", engines.join(", "));
            Ok(())
        }
        _ => bail!(
            "usage: cargo xtask golden --check | --bless [--scene NAME] [--engine native|lammps]"
        ),
    }
}

fn check(root: &Path) -> Result<()> {
    let live = available(Engine::Lammps);
    let work = root.join("target/golden-check");
    let _ = std::fs::remove_dir_all(&work);
    let mut problems = Vec::new();
    let mut checked = 0;
    for sc in suite::statistical_set(Tier::Quick) {
        for &seed in &sc.seeds {
            let engines: &[&str] = if live {
                &["native", "lammps"]
            } else {
                &["native"]
            };
            for &e in engines {
                let golden_path = golden_record_path(root, Tier::Quick, &sc.name, e, seed);
                let text = std::fs::read_to_string(&golden_path).with_context(|| {
                    format!(
                        "{} (bless with `cargo xtask golden --bless`)",
                        golden_path.display()
                    )
                })?;
                let golden = serde_json::from_str(&text)?;
                eprintln!("  {} seed {seed} {e} ...", sc.name);
                let fresh = suite::run_stat(root, &sc, seed, e, &work)?;
                problems.extend(diff_records(&fresh, &golden, NATIVE_REL_TOL));
                checked += 1;
            }
        }
    }
    for p in &problems {
        println!("{p}");
    }
    if !problems.is_empty() {
        bail!("{} differences from golden/ in {checked} runs (tolerance {NATIVE_REL_TOL:e} relative); bless on purpose with `cargo xtask golden --bless`", problems.len());
    }
    println!(
        "golden check: {checked} runs reproduce golden/ to {NATIVE_REL_TOL:e}{}",
        if live {
            ""
        } else {
            " (native only: lmp not found)"
        }
    );
    Ok(())
}

/// Entry point of `cargo xtask reference`.
pub fn reference(root: &Path, args: &[String]) -> Result<()> {
    const USAGE: &str = "usage: cargo xtask reference [--full] [--lmp CMD]";
    let mut o = Opts::new(root, Tier::Quick);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--full" => o.tier = Tier::Full,
            "--lmp" => {
                o.lmp = Some(
                    it.next()
                        .with_context(|| format!("--lmp needs a command; {USAGE}"))?
                        .clone(),
                )
            }
            other => bail!("unknown option {other}; {USAGE}"),
        }
    }
    if !available(Engine::Lammps) {
        bail!(
            "`lmp` not found: the reference data need LAMMPS (apt-get install -y lammps liggghts)"
        );
    }
    let outcome = validate(root, &o, true)?;
    let n = save_records(root, &outcome, &["lammps", "native"])?;
    let mut dumps = 0;
    for d in suite::deterministic_set() {
        if !available(d.engine) {
            eprintln!(
                "  {}: {} not found, golden dump kept",
                d.name,
                d.engine.binary()
            );
            continue;
        }
        let from = o
            .out
            .join("runs/det")
            .join(d.name)
            .join(d.engine.name())
            .join("grains.dump");
        let to = golden_det_dump(root, &d);
        if let Some(p) = to.parent() {
            std::fs::create_dir_all(p)?;
        }
        let bytes = std::fs::read(&from).with_context(|| from.display().to_string())?;
        write_atomic(&to, &bytes)?;
        dumps += 1;
    }
    println!("reference data: {n} run records and {dumps} trajectory dumps written to golden/");
    Ok(())
}
