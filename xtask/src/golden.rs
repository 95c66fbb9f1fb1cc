//! `cargo xtask golden [--check | --bless]` and `cargo xtask reference [--full]`.
//!
//! - `golden --check`: fresh native runs of the quick statistical scenes
//!   against their golden records (to round-off: the engine is
//!   deterministic), and with `lmp` present the LAMMPS runs too.
//! - `golden --bless`: rewrite the golden records from a fresh quick
//!   validation (native always, LAMMPS when `lmp` is present) and print what
//!   changed.
//! - `reference [--full]`: regenerate the LAMMPS reference data (quick or
//!   full run records, and the deterministic scenes' trajectory dumps), with
//!   progress, resumable (finished runs in target/validate/runs are kept).

use std::path::Path;

use anyhow::{bail, Context, Result};
use granflow::compare::golden::{diff_records, NATIVE_REL_TOL};
use granflow::compare::suite::{self, golden_det_dump, golden_record_path, Tier};
use granflow::dump::writer::write_atomic;
use granflow::reference::{runner::available, Engine};

use crate::validate::{validate, Opts, Outcome};

fn save_records(root: &Path, o: &Outcome, engines: &[&str]) -> Result<usize> {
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
        [a] if a == "--bless" => {
            let live = available(Engine::Lammps);
            let o = Opts {
                tier: Tier::Quick,
                scene: None,
                out: root.join("target/validate"),
                seeds: None,
                jobs: 2,
            };
            let outcome = validate(root, &o, live)?;
            let engines: &[&str] = if live {
                &["native", "lammps"]
            } else {
                &["native"]
            };
            let n = save_records(root, &outcome, engines)?;
            println!("blessed {n} golden records ({})", engines.join(", "));
            Ok(())
        }
        _ => bail!("usage: cargo xtask golden --check | --bless"),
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
    let tier = match args {
        [] => Tier::Quick,
        [a] if a == "--full" => Tier::Full,
        _ => bail!("usage: cargo xtask reference [--full]"),
    };
    if !available(Engine::Lammps) {
        bail!(
            "`lmp` not found: the reference data need LAMMPS (apt-get install -y lammps liggghts)"
        );
    }
    let o = Opts {
        tier,
        scene: None,
        out: root.join("target/validate"),
        seeds: None,
        jobs: 2,
    };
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
