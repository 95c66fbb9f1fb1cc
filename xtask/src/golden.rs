//! `cargo xtask golden [--check | --bless]` and `cargo xtask reference [--full]`.
//!
//! - `golden --check`: fresh native runs of the quick statistical scenes
//!   against their golden records (to round-off: the engine is
//!   deterministic), and with `lmp` present the LAMMPS runs too.
//! - `golden --bless [--scene NAME] [--engine native|lammps]`: rewrite the
//!   golden records from a fresh quick validation (native always, LAMMPS
//!   when `lmp` is present; only the matching scenes / engine) and print
//!   what changed.
//! - `golden --states`: rerun the quick tier's preparations natively and
//!   rewrite the states the quick statistical scenes start from
//!   (scenes/letter/quick/states/, with their manifest).
//! - `golden --adopt DIR`: the finished records of an emitted jobs
//!   directory (`validate --emit-jobs DIR`, run here or on a cluster) into
//!   golden/ of the jobs' tier, compacted as `--bless` writes them.
//! - `reference [--full] [--lmp CMD]`: regenerate the LAMMPS reference data
//!   (quick or full run records, and the deterministic scenes' trajectory
//!   dumps), with progress, resumable (finished runs in target/validate/runs
//!   are kept); `--lmp` starts the statistical runs' LAMMPS (e.g. under MPI).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use granflow::compare::golden::{diff_records, NATIVE_REL_TOL};
use granflow::compare::suite::{self, golden_det_dump, golden_record_path, RunRecord, Tier};
use granflow::dump::writer::write_atomic;
use granflow::reference::{runner::available, Engine};

use crate::validate::{validate, Opts};
use granflow::compare::validation::Validation;

/// Write one run record into golden/ (partial windows compacted), printing
/// what changed against the record it replaces.
fn save_record(root: &Path, tier: Tier, scene: &str, r: &RunRecord) -> Result<PathBuf> {
    let p = golden_record_path(root, tier, scene, &r.engine, r.seed);
    if let Some(d) = p.parent() {
        std::fs::create_dir_all(d)?;
    }
    let mut r = r.clone();
    r.compact_partial();
    let mut json = r.to_json();
    json.push(b'\n');
    if let Ok(old) = std::fs::read_to_string(&p) {
        if let Ok(old) = RunRecord::from_json(&old) {
            for line in diff_records(&r, &old, 0.0).iter().take(10) {
                println!("  changed: {line}");
            }
        }
    }
    write_atomic(&p, &json)?;
    Ok(p)
}

fn save_records(root: &Path, o: &Validation, engines: &[&str]) -> Result<usize> {
    let mut n = 0;
    for (sc, native, reference) in &o.stat {
        for r in native.iter().chain(reference) {
            if engines.contains(&r.engine.as_str()) {
                save_record(root, o.tier, &sc.name, r)?;
                n += 1;
            }
        }
    }
    Ok(n)
}

/// `golden --adopt DIR`: the finished records of an emitted jobs directory
/// (`validate --emit-jobs DIR`, run anywhere, by any build) into golden/ of
/// the jobs' tier; jobs without a record are listed and skipped.
fn adopt(root: &Path, dir: &Path) -> Result<()> {
    let list = crate::jobs::read(dir)?;
    let (mut n, mut missing) = (0, Vec::new());
    for j in &list.jobs {
        let path = dir
            .join("runs")
            .join(&j.scene)
            .join(format!("s{}", j.seed))
            .join(&j.engine)
            .join("record.json");
        let Ok(text) = std::fs::read_to_string(&path) else {
            missing.push(format!("{} seed {} {}", j.scene, j.seed, j.engine));
            continue;
        };
        let r = RunRecord::from_json(&text)
            .with_context(|| format!("{}: not a run record", path.display()))?;
        if r.scene != j.scene || r.seed != j.seed || r.engine != j.engine {
            bail!(
                "{}: holds {} seed {} {}, the job is {} seed {} {}",
                path.display(),
                r.scene,
                r.seed,
                r.engine,
                j.scene,
                j.seed,
                j.engine
            );
        }
        let to = save_record(root, list.tier, &j.scene, &r)?;
        println!("  {}", to.strip_prefix(root).unwrap_or(&to).display());
        n += 1;
    }
    let shown: Vec<&str> = missing.iter().take(4).map(String::as_str).collect();
    println!(
        "adopted {n} records into golden/{}; {} jobs without a record{}{}",
        list.tier.name(),
        missing.len(),
        if shown.is_empty() { "" } else { ": " },
        shown.join(", ")
            + if missing.len() > shown.len() {
                ", …"
            } else {
                ""
            }
    );
    Ok(())
}

/// `golden --states`: run the quick tier's preparations natively and
/// rewrite the states both engines start from, and their manifest
/// (`granflow::compare::prepared`). The LAMMPS records of the scenes that
/// start from them are then stale: bless them next.
fn states(root: &Path) -> Result<()> {
    let work = root.join("target/validate/states");
    for r in granflow::compare::prepared::write_states(root, &work)? {
        println!(
            "wrote {} ({} seed {}, {} steps, {:.1} s)",
            r.file, r.prepare, r.seed, r.steps, r.wall_s
        );
    }
    println!("now bless the scenes that start from them: cargo xtask golden --bless --scene NAME");
    Ok(())
}

/// Entry point of `cargo xtask golden`.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    match args {
        [a] if a == "--check" => check(root),
        [a, d] if a == "--adopt" => adopt(root, Path::new(d)),
        [a] if a == "--states" => states(root),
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
            o.check_scene()?;
            let engines: &[&str] = match only.as_deref() {
                None if live => &["native", "lammps"],
                None | Some("native") => &["native"],
                Some("lammps") if live => &["lammps"],
                Some("lammps") => bail!(
                    "--engine lammps: `lmp` is not on PATH, and golden LAMMPS records come \
                     from live runs; install it with `apt-get install -y lammps liggghts`"
                ),
                Some(e) => bail!("--engine {e:?}: expected native or lammps"),
            };
            let outcome = validate(root, &o, live)?;
            let n = save_records(root, &outcome, engines)?;
            println!("blessed {n} golden records ({})", engines.join(", "));
            Ok(())
        }
        _ => bail!(
            "usage: cargo xtask golden --check | --bless [--scene NAME] [--engine native|lammps] | --states | --adopt DIR"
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
                let golden = RunRecord::from_json(&text)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A finished job's record lands in golden/<tier>/<scene>/<engine>-s<seed>.json
    /// value for value; a record that is not the job's is refused.
    #[test]
    fn adopt_copies_finished_job_records_into_golden() {
        let root = tempfile::tempdir().expect("tempdir");
        let dir = root.path().join("jobs");
        let run = dir.join("runs/relax-p20-quick/s2/native");
        std::fs::create_dir_all(&run).expect("mkdir");
        std::fs::write(
            dir.join(crate::jobs::JOBS_FILE),
            "# tier\tquick\n# root\t.\n0\trelax-p20-quick\tscenes/letter/quick/relax-p20.toml\trelax\t2\tnative\n\
             1\trelax-p20-quick\tscenes/letter/quick/relax-p20.toml\trelax\t3\tnative\n",
        )
        .expect("jobs");
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let golden = golden_record_path(&repo, Tier::Quick, "relax-p20-quick", "native", 2);
        std::fs::copy(&golden, run.join("record.json")).expect("record");
        adopt(root.path(), &dir).expect("adopt");
        let to = golden_record_path(root.path(), Tier::Quick, "relax-p20-quick", "native", 2);
        let read = |p: &Path| -> serde_json::Value {
            std::fs::read_to_string(p)
                .expect("read")
                .parse()
                .expect("json")
        };
        let (a, b) = (read(&golden), read(&to));
        assert_eq!(a, b);
        let wrong = dir.join("runs/relax-p20-quick/s3/native");
        std::fs::create_dir_all(&wrong).expect("mkdir");
        std::fs::copy(&golden, wrong.join("record.json")).expect("record");
        let e = adopt(root.path(), &dir).expect_err("seed 2's record as seed 3");
        assert!(
            format!("{e:#}").contains("the job is relax-p20-quick seed 3"),
            "{e:#}"
        );
    }
}
