//! `cargo xtask validate [--quick | --full] [--scene NAME] [--out DIR] [--seeds N] [--jobs N]`: the
//! project's main job. Runs the validation set natively and in LAMMPS (live
//! when `lmp` is on PATH, else the committed golden LAMMPS results, said in
//! the first line and in the report), measures both with one pipeline,
//! checks agreement, fits the Letter's relations, runs the continuum theory
//! and writes `report.md`, `summary.json` and PNG plots. A failing check
//! fails the command after the whole report is written.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use granflow::compare::analysis::{self, Check, LetterFits};
use granflow::compare::suite::{self, DetResult, RunRecord, StatKind, StatScene, Tier};
use granflow::reference::{runner::available, Engine};

/// Options of a validation.
pub struct Opts {
    /// Size.
    pub tier: Tier,
    /// Only scenes whose name contains this.
    pub scene: Option<String>,
    /// Output directory.
    pub out: PathBuf,
    /// At most this many seeds per scene (the first ones of its list).
    pub seeds: Option<usize>,
    /// Parallel runs.
    pub jobs: usize,
}

const USAGE: &str = "usage: cargo xtask validate [--quick | --full] [--scene NAME] [--out DIR] [--seeds N] [--jobs N]";

fn positive(it: Option<&String>, flag: &str) -> Result<usize> {
    let v = it.with_context(|| format!("{flag} needs a number; {USAGE}"))?;
    match v.parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => bail!("{flag} {v:?}: expected a positive integer; {USAGE}"),
    }
}

fn parse(root: &Path, args: &[String]) -> Result<Opts> {
    let mut o = Opts {
        tier: Tier::Quick,
        scene: None,
        out: root.join("target/validate"),
        seeds: None,
        jobs: 2,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--quick" => o.tier = Tier::Quick,
            "--full" => o.tier = Tier::Full,
            "--scene" => o.scene = Some(it.next().context("--scene needs a name")?.clone()),
            "--out" => o.out = PathBuf::from(it.next().context("--out needs a directory")?),
            "--seeds" => o.seeds = Some(positive(it.next(), "--seeds")?),
            "--jobs" => o.jobs = positive(it.next(), "--jobs")?,
            other => bail!("unknown option {other}; {USAGE}"),
        }
    }
    Ok(o)
}

/// Everything a validation produced (for the report).
pub struct Outcome {
    /// Tier.
    pub tier: Tier,
    /// LAMMPS live?
    pub live: bool,
    /// Deterministic tier.
    pub det: Vec<DetResult>,
    /// Statistical scenes with their records (native, reference).
    pub stat: Vec<(StatScene, Vec<RunRecord>, Vec<RunRecord>)>,
    /// All checks.
    pub checks: Vec<Check>,
    /// Fits per ramp scene: (scene, native, reference).
    pub fits: Vec<(String, LetterFits, LetterFits)>,
    /// Wall seconds of the whole validation.
    pub wall_s: f64,
}

/// A named unit of work.
type Job<T> = (String, Box<dyn FnOnce() -> Result<T> + Send>);

/// Run `jobs` on `workers` threads, printing progress.
fn run_jobs<T: Send>(jobs: Vec<Job<T>>, workers: usize) -> Vec<(String, Result<T>)> {
    let n = jobs.len();
    let queue = Mutex::new(jobs.into_iter().enumerate().collect::<Vec<_>>());
    let results = Mutex::new(Vec::new());
    let started = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| loop {
                let job = queue.lock().map(|mut q| q.pop()).unwrap_or(None);
                let Some((k, (name, f))) = job else { break };
                let t = Instant::now();
                let r = f();
                eprintln!(
                    "  [{:>2}/{n}] {name}: {} in {:.1} s (elapsed {:.0} s)",
                    n - k,
                    if r.is_ok() { "done" } else { "FAILED" },
                    t.elapsed().as_secs_f64(),
                    started.elapsed().as_secs_f64()
                );
                if let Ok(mut v) = results.lock() {
                    v.push((k, name, r));
                }
            });
        }
    });
    let mut v = results.into_inner().unwrap_or_default();
    v.sort_by_key(|(k, _, _)| *k);
    v.into_iter().map(|(_, n, r)| (n, r)).collect()
}

/// Run the whole validation (also used by `golden` and `reference`).
pub fn validate(root: &Path, o: &Opts, live: bool) -> Result<Outcome> {
    let started = Instant::now();
    let work = o.out.join("runs");
    let keep = |name: &str| o.scene.as_ref().is_none_or(|s| name.contains(s.as_str()));
    // deterministic tier
    eprintln!("deterministic tier:");
    let mut det = Vec::new();
    for d in suite::deterministic_set()
        .into_iter()
        .filter(|d| keep(d.name))
    {
        let live_d = live && available(d.engine);
        let t = Instant::now();
        let r = suite::run_deterministic(root, &d, live_d, &work)
            .with_context(|| format!("deterministic scene {}", d.name))?;
        eprintln!(
            "  {:<18} {:<8} ({}): max {:.2e}{} in {:.1} s: {}",
            d.name,
            d.engine.name(),
            r.source,
            r.max.kinematic().max(r.max.force),
            r.divergence_step
                .map_or(String::new(), |s| format!(", diverges at step {s}")),
            t.elapsed().as_secs_f64(),
            if r.pass { "pass" } else { "FAIL" }
        );
        det.push(r);
    }
    // statistical tier
    eprintln!("statistical tier ({}):", o.tier.name());
    let scenes: Vec<StatScene> = suite::statistical_set(o.tier)
        .into_iter()
        .filter(|s| keep(&s.name))
        .map(|mut s| {
            if let Some(n) = o.seeds {
                s.seeds.truncate(n);
            }
            s
        })
        .collect();
    let mut jobs: Vec<Job<RunRecord>> = Vec::new();
    // Each native run gets its share of the cores in its own rayon pool:
    // runs sharing the global pool (and the cores with LAMMPS) made the
    // engine's fork-joins wait on descheduled workers, 2.5–4× slower than
    // one thread (thick-a-quick: 151 s at "2 threads" beside another run).
    // The output is the same for any thread count.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / o.jobs.max(1)).max(1);
    for s in &scenes {
        for &seed in &s.seeds {
            let engines: &[&str] = if live {
                &["native", "lammps"]
            } else {
                &["native"]
            };
            for &e in engines {
                let (root, s, work) = (root.to_path_buf(), s.clone(), work.clone());
                jobs.push((
                    format!("{} seed {seed} {e}", s.name),
                    Box::new(move || {
                        let pool = rayon::ThreadPoolBuilder::new()
                            .num_threads(threads)
                            .build()
                            .context("rayon pool of a run")?;
                        Ok(pool.install(|| suite::run_stat(&root, &s, seed, e, &work))?)
                    }),
                ));
            }
        }
    }
    // longest first: the queue pops from the end
    jobs.reverse();
    let results = run_jobs(jobs, o.jobs);
    let mut records: Vec<RunRecord> = Vec::new();
    for (name, r) in results {
        records.push(r.with_context(|| format!("run {name}"))?);
    }
    let mut stat = Vec::new();
    let mut checks = Vec::new();
    let mut fits = Vec::new();
    for s in &scenes {
        let native: Vec<RunRecord> = records
            .iter()
            .filter(|r| r.scene == s.name && r.engine == "native")
            .cloned()
            .collect();
        let reference: Vec<RunRecord> = if live {
            records
                .iter()
                .filter(|r| r.scene == s.name && r.engine == "lammps")
                .cloned()
                .collect()
        } else {
            s.seeds
                .iter()
                .map(|&seed| suite::load_golden(root, o.tier, &s.name, "lammps", seed))
                .collect::<granflow::Result<Vec<_>>>()
                .with_context(|| {
                    format!(
                        "golden LAMMPS results of {} (regenerate with `cargo xtask reference`)",
                        s.name
                    )
                })?
        };
        let nr: Vec<&RunRecord> = native.iter().collect();
        let rr: Vec<&RunRecord> = reference.iter().collect();
        match s.kind {
            StatKind::Ramp => {
                checks.extend(analysis::ramp_checks(&s.name, &nr, &rr, "lammps"));
                fits.push((
                    s.name.clone(),
                    analysis::letter_fits(&nr),
                    analysis::letter_fits(&rr),
                ));
            }
            StatKind::Layer => checks.extend(analysis::layer_checks(&s.name, &nr, &rr, "lammps")),
            StatKind::Relax => checks.extend(analysis::relax_checks(&s.name, &nr, &rr, "lammps")),
        }
        stat.push((s.clone(), native, reference));
    }
    for d in &det {
        checks.push(Check {
            scene: d.scene.clone(),
            tier: "deterministic".into(),
            quantity: "max relative trajectory difference".into(),
            native_mean: 0.0,
            native_err: 0.0,
            reference_engine: d.engine.clone(),
            reference_mean: d.max.kinematic().max(d.max.force),
            reference_err: 0.0,
            z: f64::NAN,
            rel_diff: d.max.kinematic().max(d.max.force),
            tolerance: if d.divergence_step.is_some() || d.tol > 1e-10 {
                format!("≤ {:e} until divergence", d.tol)
            } else {
                format!("≤ {:e}", d.tol)
            },
            pass: d.pass,
            native_wall_s: d.native_wall_s,
            reference_wall_s: d.reference_wall_s.unwrap_or(f64::NAN),
            reason: None,
        });
    }
    Ok(Outcome {
        tier: o.tier,
        live,
        det,
        stat,
        checks,
        fits,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// Entry point of `cargo xtask validate`.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    let o = parse(root, args)?;
    let live = available(Engine::Lammps);
    if live {
        println!("reference engine: LAMMPS live (`lmp` found on PATH)");
    } else {
        println!(
            "reference engine: `lmp` not found — using the committed LAMMPS reference results in golden/ (install the engines with `apt-get install -y lammps liggghts` to run LAMMPS live)"
        );
    }
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let mut outcome = validate(root, &o, live)?;
    if outcome.tier == Tier::Full {
        // the calibration chain on this validation's records (docs/calibration.md)
        let cal = crate::calibrate::calibrate_stat(root, &o.out.join("calibrate"), &outcome.stat)?;
        outcome.checks.extend(cal.checks);
    }
    crate::report::write(root, &o.out, &outcome)?;
    let failed: Vec<&Check> = outcome.checks.iter().filter(|c| !c.pass).collect();
    println!(
        "{} checks, {} failed; report: {}; wall time {:.0} s",
        outcome.checks.len(),
        failed.len(),
        o.out.join("report.md").display(),
        outcome.wall_s
    );
    if !failed.is_empty() {
        for c in failed.iter().take(20) {
            println!(
                "  FAIL {} {}: native {:.4} ± {:.4}, {} {:.4} ± {:.4}, z = {:.2} ({})",
                c.scene,
                c.quantity,
                c.native_mean,
                c.native_err,
                c.reference_engine,
                c.reference_mean,
                c.reference_err,
                c.z,
                c.tolerance
            );
        }
        bail!(
            "{} of {} checks failed (the full report is written)",
            failed.len(),
            outcome.checks.len()
        );
    }
    Ok(())
}
