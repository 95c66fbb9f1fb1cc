//! `cargo xtask validate [--quick | --full] [--scene NAME] [--out DIR] [--seeds N] [--jobs N]
//! [--lmp CMD] [--emit-jobs DIR | --collect DIR | --run-job DIR K | --from-golden]`: the
//! project's main job. Runs the validation set natively and in LAMMPS (live
//! when `lmp` is on PATH, else the committed golden LAMMPS results, said in
//! the first line and in the report), measures both with one pipeline,
//! checks agreement, fits the Letter's relations, runs the continuum theory
//! and writes `report.md`, `summary.json` and PNG plots. A failing check
//! fails the command after the whole report is written.
//!
//! Both tiers' runs share one queue, longest first by the wall time of the
//! run's golden record, so both cores stay busy to the end; each finished
//! run prints a progress line with an estimate of the time left, and the
//! end the wall time per tier. `--emit-jobs`, `--run-job` and `--collect`
//! split the statistical tier into independent jobs (xtask/src/jobs.rs);
//! `--from-golden` reports the committed records of both engines without
//! running them (seconds: only the deterministic tier runs), which is also
//! how a change to the analysis or the report is shown to leave every
//! number as it was.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use granflow::compare::analysis::{self, Check};
use granflow::compare::suite::{self, DetResult, RunRecord, StatKind, StatScene, Tier};
use granflow::compare::validation::{TierTime, Validation};
use granflow::reference::runner::{available, Launcher};
use granflow::reference::Engine;

use crate::opts::parse;
pub use crate::opts::{Mode, Opts};

/// What a job produces.
enum Out {
    Det(DetResult),
    Stat(RunRecord),
}

/// A named unit of work with its expected wall seconds.
struct Job {
    name: String,
    /// Tier line of the summary it counts for.
    what: String,
    /// Jobs whose estimates come from the same kind of record (a scene in
    /// one engine): the progress line scales each family's estimates by
    /// how its own finished jobs compared with theirs.
    family: String,
    estimate_s: f64,
    run: Box<dyn FnOnce() -> Result<Out> + Send>,
}

/// A finished job.
struct Done {
    name: String,
    what: String,
    wall_s: f64,
    end_s: f64,
    result: Result<Out>,
}

/// Expected seconds left: the jobs not started at their estimate and the
/// running ones at what their estimate leaves, both scaled by how the
/// finished jobs compared with their estimates, shared among `workers`.
fn eta(pending: f64, running: &[(f64, f64)], speed: f64, workers: usize) -> f64 {
    let left: Vec<f64> = running
        .iter()
        .map(|&(est, ran)| (est * speed - ran).max(0.0))
        .collect();
    let longest = left.iter().copied().fold(0.0, f64::max);
    ((pending * speed + left.iter().sum::<f64>()) / workers as f64).max(longest)
}

/// Progress shared by the workers.
#[derive(Default)]
struct Progress {
    /// (queue index, family, estimate, start) of the running jobs.
    running: Vec<(usize, String, f64, f64)>,
    /// (family, estimate) of the jobs not started, by queue index.
    pending: std::collections::BTreeMap<usize, (String, f64)>,
    done: usize,
    /// Per family: (estimates, wall seconds) of its finished jobs.
    finished: std::collections::BTreeMap<String, (f64, f64)>,
}

impl Progress {
    /// Wall seconds per estimated second of `family`: its own finished
    /// jobs', else 1. Not another family's: an estimate is a record's wall
    /// time, off by 20× when that record was timed on a loaded host, and
    /// one family's error must not scale the others'.
    fn speed(&self, family: &str) -> f64 {
        self.finished
            .get(family)
            .and_then(|&(est, wall)| (est > 1e-3).then(|| wall / est))
            .unwrap_or(1.0)
    }

    /// Expected seconds left at `now` on `workers` ([`eta`] with each job's
    /// estimate scaled by its family's speed).
    fn left(&self, now: f64, workers: usize) -> f64 {
        let pending: f64 = self.pending.values().map(|(f, e)| e * self.speed(f)).sum();
        let running: Vec<(f64, f64)> = self
            .running
            .iter()
            .map(|(_, f, e, t0)| (e * self.speed(f), now - t0))
            .collect();
        eta(pending, &running, 1.0, workers)
    }
}

/// Run `jobs` on `workers` threads, longest estimate first, printing a
/// progress line with the time left after each.
fn run_jobs(mut jobs: Vec<Job>, workers: usize) -> Vec<Done> {
    let n = jobs.len();
    jobs.sort_by(|a, b| b.estimate_s.total_cmp(&a.estimate_s));
    let progress = Mutex::new(Progress {
        pending: jobs
            .iter()
            .enumerate()
            .map(|(k, j)| (k, (j.family.clone(), j.estimate_s)))
            .collect(),
        ..Default::default()
    });
    let queue = Mutex::new(jobs.into_iter().enumerate().rev().collect::<Vec<_>>());
    let results = Mutex::new(Vec::new());
    let started = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| loop {
                let job = queue.lock().map(|mut q| q.pop()).unwrap_or(None);
                let Some((k, job)) = job else { break };
                let t0 = started.elapsed().as_secs_f64();
                if let Ok(mut p) = progress.lock() {
                    p.pending.remove(&k);
                    p.running.push((k, job.family.clone(), job.estimate_s, t0));
                }
                let result = (job.run)();
                let end_s = started.elapsed().as_secs_f64();
                let wall_s = end_s - t0;
                if let Ok(mut p) = progress.lock() {
                    p.running.retain(|r| r.0 != k);
                    p.done += 1;
                    let f = p.finished.entry(job.family.clone()).or_default();
                    f.0 += job.estimate_s;
                    f.1 += wall_s;
                    eprintln!(
                        "  [{:>2}/{n}] {}: {} in {wall_s:.1} s; elapsed {end_s:.0} s, about {:.0} s left",
                        p.done,
                        job.name,
                        if result.is_ok() { "done" } else { "FAILED" },
                        p.left(end_s, workers)
                    );
                }
                if let Ok(mut v) = results.lock() {
                    v.push((
                        k,
                        Done {
                            name: job.name,
                            what: job.what,
                            wall_s,
                            end_s,
                            result,
                        },
                    ));
                }
            });
        }
    });
    let mut v = results.into_inner().unwrap_or_default();
    v.sort_by_key(|(k, _)| *k);
    v.into_iter().map(|(_, d)| d).collect()
}

/// Expected wall seconds of a statistical run: none if this build already
/// finished it (reused), else its golden record's (same seed, else another
/// seed of the scene), else a minute.
fn stat_estimate(
    root: &Path,
    o: &Opts,
    s: &StatScene,
    seed: u64,
    engine: &str,
    work: &Path,
) -> f64 {
    if let Ok(Some(_)) = suite::finished_record(root, s, seed, engine, work) {
        return 0.0;
    }
    std::iter::once(seed)
        .chain(s.seeds.iter().copied())
        .find_map(|k| suite::load_golden(root, o.tier, &s.name, engine, k).ok())
        .map_or(60.0, |r| r.wall_s)
}

/// Expected wall seconds of a deterministic scene (both engines): a rough
/// order (the 200-grain chaotic scenes take seconds, the impact scenes a
/// fraction of one: "all engine tests together take about 15 s",
/// docs/reference.md); it only places these short runs at the end of the
/// queue, where they fill the cores while the last long runs finish.
fn det_estimate(d: &suite::DetScene) -> f64 {
    if d.chaotic {
        8.0
    } else {
        1.0
    }
}

/// A rayon pool of `threads` for one run (runs sharing the global pool beside
/// LAMMPS made the engine's fork-joins wait on descheduled workers, 2.5–4×
/// slower than one thread; the output is the same for any thread count).
fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> Result<T> + Send) -> Result<T> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("rayon pool of a run")?;
    pool.install(f)
}

/// Run the whole validation (also used by `golden` and `reference`).
pub fn validate(root: &Path, o: &Opts, live: bool) -> Result<Validation> {
    let scenes = o.stat_scenes();
    validate_scenes(root, o, live, &scenes)
}

/// The statistical scenes of a `--from-golden` validation: each keeps the
/// seeds that golden/ holds for both engines (the full tier's records land
/// seed by seed), saying which it left out; a scene with none is dropped.
fn golden_scenes(root: &Path, o: &Opts) -> Vec<StatScene> {
    let has = |s: &StatScene, seed: u64| {
        ["native", "lammps"]
            .iter()
            .all(|e| suite::golden_record_path(root, o.tier, &s.name, e, seed).is_file())
    };
    o.stat_scenes()
        .into_iter()
        .filter_map(|mut s| {
            let (kept, left): (Vec<u64>, Vec<u64>) = s.seeds.iter().partition(|&&k| has(&s, k));
            if !left.is_empty() {
                println!(
                    "{}: golden/{} has no records of both engines for seed(s) {left:?}; {}",
                    s.name,
                    o.tier.name(),
                    if kept.is_empty() {
                        "scene left out".to_string()
                    } else {
                        format!("using seed(s) {kept:?}")
                    }
                );
            }
            s.seeds = kept;
            (!s.seeds.is_empty()).then_some(s)
        })
        .collect()
}

/// What every statistical job of one validation shares.
#[derive(Clone)]
struct StatCtx {
    root: PathBuf,
    work: PathBuf,
    tier: Tier,
    mode: Mode,
    threads: usize,
    launcher: Option<Launcher>,
}

/// [`validate`] over a given statistical set (`--collect` reads it from the
/// jobs file).
pub fn validate_scenes(
    root: &Path,
    o: &Opts,
    live: bool,
    scenes: &[StatScene],
) -> Result<Validation> {
    let started = Instant::now();
    let work = match &o.mode {
        Mode::Collect(dir) => dir.join("runs"),
        _ => o.out.join("runs"),
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let ctx = StatCtx {
        root: root.to_path_buf(),
        work,
        tier: o.tier,
        mode: o.mode.clone(),
        threads: (cores / o.jobs.max(1)).max(1),
        launcher: launcher_for(o, live)?,
    };
    let mut jobs = det_jobs(&ctx, o, live);
    let engines: &[&str] = if live {
        &["native", "lammps"]
    } else {
        &["native"]
    };
    for s in scenes {
        for &seed in &s.seeds {
            for &e in engines {
                jobs.push(stat_job(&ctx, o, s, seed, e));
            }
        }
    }
    eprintln!(
        "{} runs ({}), {} at a time, longest first:",
        jobs.len(),
        o.tier.name(),
        o.jobs
    );
    let done = run_jobs(jobs, o.jobs);
    let tiers = tier_times(&done);
    let (det, records) = finished(done)?;
    let (stat, mut checks, fits) = analyse(root, o, live, scenes, &records)?;
    checks.extend(det.iter().map(det_check));
    Ok(Validation {
        tier: o.tier,
        live,
        from_golden: o.mode == Mode::Golden,
        det,
        stat,
        checks,
        fits,
        wall_s: started.elapsed().as_secs_f64(),
        tiers,
    })
}

/// The launcher of the statistical LAMMPS runs (none when nothing runs
/// LAMMPS), announced when it is not plain serial `lmp`.
fn launcher_for(o: &Opts, live: bool) -> Result<Option<Launcher>> {
    if !live || o.mode == Mode::Golden {
        return Ok(None);
    }
    let l = Launcher::choose(Engine::Lammps, o.lmp.as_deref())?;
    if l != Launcher::serial(Engine::Lammps) {
        eprintln!("statistical LAMMPS runs through `{}`", l.command_line());
    }
    Ok(Some(l))
}

/// One job per deterministic scene kept by `--scene`.
fn det_jobs(ctx: &StatCtx, o: &Opts, live: bool) -> Vec<Job> {
    suite::deterministic_set()
        .into_iter()
        .filter(|d| o.keep(d.name))
        .map(|d| {
            let live_d = live && available(d.engine);
            let (root, work, threads) = (ctx.root.clone(), ctx.work.clone(), ctx.threads);
            Job {
                name: format!("{} ({})", d.name, d.engine.name()),
                what: "deterministic".into(),
                family: "deterministic".into(),
                estimate_s: det_estimate(&d),
                run: Box::new(move || {
                    let r = in_pool(threads, || {
                        Ok(suite::run_deterministic(&root, &d, live_d, &work)?)
                    })
                    .with_context(|| format!("deterministic scene {}", d.name))?;
                    Ok(Out::Det(r))
                }),
            }
        })
        .collect()
}

/// The job of one seed of a statistical scene in one engine: run it, or
/// read its record (golden/ with `--from-golden`, the jobs directory with
/// `--collect`).
fn stat_job(ctx: &StatCtx, o: &Opts, s: &StatScene, seed: u64, e: &'static str) -> Job {
    let estimate_s = match ctx.mode {
        Mode::Collect(_) | Mode::Golden => 0.0,
        _ => stat_estimate(&ctx.root, o, s, seed, e, &ctx.work),
    };
    let (ctx, s) = (ctx.clone(), s.clone());
    Job {
        name: format!("{} seed {seed} {e}", s.name),
        what: format!("statistical {e}"),
        family: format!("{} {e}", s.name),
        estimate_s,
        run: Box::new(move || stat_record(&ctx, &s, seed, e).map(Out::Stat)),
    }
}

fn stat_record(ctx: &StatCtx, s: &StatScene, seed: u64, e: &str) -> Result<RunRecord> {
    match ctx.mode {
        Mode::Golden => {
            suite::load_golden(&ctx.root, ctx.tier, &s.name, e, seed).with_context(|| {
                format!(
                "--from-golden: {} seed {seed} {e} has no golden record (fewer seeds: --seeds N)",
                s.name
            )
            })
        }
        Mode::Collect(_) => {
            suite::finished_record(&ctx.root, s, seed, e, &ctx.work)?.with_context(|| {
                format!(
                    "no record of {} seed {seed} {e} by this build in {}: run its job first",
                    s.name,
                    ctx.work.display()
                )
            })
        }
        _ => in_pool(ctx.threads, || {
            Ok(suite::run_stat_with(
                &ctx.root,
                s,
                seed,
                e,
                &ctx.work,
                ctx.launcher.as_ref(),
            )?)
        }),
    }
}

/// The finished jobs' results, deterministic ones printed and in the
/// order of the deterministic set; an error naming every failed run.
fn finished(done: Vec<Done>) -> Result<(Vec<DetResult>, Vec<RunRecord>)> {
    let mut det = Vec::new();
    let mut records = Vec::new();
    let mut failed = Vec::new();
    for d in done {
        match d.result {
            Ok(Out::Det(r)) => {
                eprintln!(
                    "  {:<18} {:<8} ({}): max {:.2e}{} in {:.1} s: {}",
                    r.scene,
                    r.engine,
                    r.source,
                    r.max.kinematic().max(r.max.force),
                    r.divergence_step
                        .map_or(String::new(), |s| format!(", diverges at step {s}")),
                    d.wall_s,
                    if r.pass { "pass" } else { "FAIL" }
                );
                if let Some(why) = &r.reason {
                    eprintln!("    {why}");
                }
                det.push(r);
            }
            Ok(Out::Stat(r)) => records.push(r),
            Err(e) => failed.push(format!("{}: {e:#}", d.name)),
        }
    }
    if !failed.is_empty() {
        bail!(
            "{} of the runs failed:\n  {}",
            failed.len(),
            failed.join("\n  ")
        );
    }
    let order = suite::deterministic_set();
    det.sort_by_key(|r| order.iter().position(|d| d.name == r.scene));
    Ok((det, records))
}

/// Statistical scenes with both engines' records, their checks, and the
/// Letter's fits of each ramp scene.
type Analysed = (
    Vec<(StatScene, Vec<RunRecord>, Vec<RunRecord>)>,
    Vec<Check>,
    Vec<(String, analysis::LetterFits, analysis::LetterFits)>,
);

/// Each scene's records of both engines (the reference from golden/ when
/// LAMMPS did not run), compared, with the Letter's fits of the ramps.
fn analyse(
    root: &Path,
    o: &Opts,
    live: bool,
    scenes: &[StatScene],
    records: &[RunRecord],
) -> Result<Analysed> {
    let (mut stat, mut checks, mut fits) = (Vec::new(), Vec::new(), Vec::new());
    for s in scenes {
        let of = |engine: &str| -> Vec<RunRecord> {
            records
                .iter()
                .filter(|r| r.scene == s.name && r.engine == engine)
                .cloned()
                .collect()
        };
        let native = of("native");
        let reference = if live {
            of("lammps")
        } else {
            golden_reference(root, o.tier, s)?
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
    Ok((stat, checks, fits))
}

/// The committed LAMMPS records of a scene's seeds.
fn golden_reference(root: &Path, tier: Tier, s: &StatScene) -> Result<Vec<RunRecord>> {
    s.seeds
        .iter()
        .map(|&seed| suite::load_golden(root, tier, &s.name, "lammps", seed))
        .collect::<granflow::Result<Vec<_>>>()
        .with_context(|| {
            format!(
                "golden LAMMPS results of {} (regenerate with `cargo xtask reference`)",
                s.name
            )
        })
}

/// A deterministic scene's result as a check.
fn det_check(d: &DetResult) -> Check {
    Check {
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
            format!(
                "≤ {:e} until divergence, which must come on the round-off time scale",
                d.tol
            )
        } else {
            format!("≤ {:e}", d.tol)
        },
        pass: d.pass,
        native_wall_s: d.native_wall_s,
        reference_wall_s: d.reference_wall_s.unwrap_or(f64::NAN),
        reason: d.reason.clone(),
    }
}

/// Wall time per tier line from the finished jobs.
fn tier_times(done: &[Done]) -> Vec<TierTime> {
    let mut v: Vec<TierTime> = Vec::new();
    for d in done {
        let i = match v.iter().position(|t| t.what == d.what) {
            Some(i) => i,
            None => {
                v.push(TierTime {
                    what: d.what.clone(),
                    runs: 0,
                    run_s: 0.0,
                    done_at_s: 0.0,
                });
                v.len() - 1
            }
        };
        let t = &mut v[i];
        t.runs += 1;
        t.run_s += d.wall_s;
        t.done_at_s = t.done_at_s.max(d.end_s);
    }
    v
}

/// Entry point of `cargo xtask validate`.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    let mut o = parse(root, args)?;
    let mut live = available(Engine::Lammps);
    let scenes = match &o.mode {
        Mode::EmitJobs(dir) => return crate::jobs::emit(root, &o, dir),
        Mode::RunJob(dir, k) => return crate::jobs::run_job(&o, dir, *k),
        Mode::Collect(dir) => {
            // the jobs decide the tier and whether LAMMPS records exist
            let list = crate::jobs::read(dir)?;
            o.tier = list.tier;
            live = list.jobs.iter().any(|j| j.engine != "native");
            list.scenes()
        }
        Mode::Golden => {
            live = true; // both engines' records exist
            golden_scenes(root, &o)
        }
        Mode::Run => o.stat_scenes(),
    };
    println!("{}", reference_line(&o, live));
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let started = Instant::now();
    let mut outcome = validate_scenes(root, &o, live, &scenes)?;
    if outcome.tier == Tier::Full {
        // the calibration chain on this validation's records (docs/calibration.md)
        let cal = crate::calibrate::calibrate_stat(root, &o.out.join("calibrate"), &outcome.stat)?;
        outcome.checks.extend(cal.checks);
    }
    let report_started = Instant::now();
    crate::report::write(root, &o.out, &outcome)?;
    print_tiers(&outcome, report_started.elapsed().as_secs_f64());
    let failed: Vec<&Check> = outcome.checks.iter().filter(|c| !c.pass).collect();
    println!(
        "{} checks, {} failed; report: {}; wall time {:.0} s",
        outcome.checks.len(),
        failed.len(),
        o.out.join("report.md").display(),
        started.elapsed().as_secs_f64()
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
        let single = outcome
            .single_run_scenes()
            .into_iter()
            .any(|sc| failed.iter().any(|c| c.scene == sc));
        if single {
            println!(
                "  note: a scene with a failing check has one run of an engine: its errors carry \
                 no seed-to-seed spread (the report's statistical tier says what that costs)"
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

/// The first line of a validation: where the reference engine's results
/// come from.
fn reference_line(o: &Opts, live: bool) -> String {
    match (&o.mode, live) {
        (Mode::Golden, _) => format!(
            "both engines: the committed golden records (golden/{}); only the deterministic tier runs",
            o.tier.name()
        ),
        (Mode::Collect(dir), true) => format!(
            "reference engine: the LAMMPS records of the jobs in {}",
            dir.display()
        ),
        (_, true) => "reference engine: LAMMPS live (`lmp` found on PATH)".to_string(),
        (_, false) => "reference engine: `lmp` not found — using the committed LAMMPS reference results in golden/ (install the engines with `apt-get install -y lammps liggghts` to run LAMMPS live)".to_string(),
    }
}

/// The wall time per tier, and the analysis's: from the last run's end to
/// the end of the report (`report_s` of it writing the report).
fn print_tiers(outcome: &Validation, report_s: f64) {
    println!("wall time per tier (runs two at a time share the wall clock):");
    for t in &outcome.tiers {
        println!(
            "  {:<22} {:>3} runs, {:>6.0} s of runs, last one done at {:>4.0} s",
            t.what, t.runs, t.run_s, t.done_at_s
        );
    }
    let runs_done = outcome
        .tiers
        .iter()
        .map(|t| t.done_at_s)
        .fold(0.0, f64::max);
    println!(
        "  {:<22} {:.0} s (measurement analysis, theory, report and plots)",
        "analysis and report",
        outcome.wall_s - runs_done + report_s
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_golden_uses_the_seeds_both_engines_have_and_drops_a_scene_with_none() {
        let root = tempfile::tempdir().expect("tempdir");
        let mut o = Opts::new(root.path(), Tier::Full);
        o.scene = Some("relax".into());
        assert!(
            golden_scenes(root.path(), &o).is_empty(),
            "no records: left out"
        );
        for (e, seed) in [("native", 1), ("lammps", 1), ("native", 3)] {
            let p = suite::golden_record_path(root.path(), Tier::Full, "relax-p20", e, seed);
            std::fs::create_dir_all(p.parent().expect("dir")).expect("mkdir");
            std::fs::write(&p, "{}").expect("write");
        }
        let got = golden_scenes(root.path(), &o);
        assert_eq!(got.len(), 1);
        // seed 3 has only native's record, seed 2 none
        assert_eq!(got[0].seeds, vec![1]);
    }

    #[test]
    fn time_left_scales_estimates_by_the_observed_speed() {
        // 100 s pending, runs twice as slow as estimated, 2 workers: 100 s
        assert_eq!(eta(100.0, &[], 2.0, 2), 100.0);
        // a running job estimated at 50 s that ran 20 s at speed 1 leaves 30 s
        assert_eq!(eta(0.0, &[(50.0, 20.0)], 1.0, 2), 30.0);
        // never less than the longest running job's remainder
        assert_eq!(eta(10.0, &[(100.0, 0.0)], 1.0, 2), 100.0);
    }

    #[test]
    fn each_family_of_jobs_is_scaled_by_its_own_finished_jobs() {
        // records timed on a loaded host: the Couette family ran 20× faster
        // than its estimate; the layer family has not finished a job yet
        let mut p = Progress::default();
        p.finished.insert("couette lammps".into(), (600.0, 30.0));
        p.pending = [
            ("couette lammps", 600.0),
            ("thick lammps", 70.0),
            ("thick lammps", 70.0),
        ]
        .into_iter()
        .enumerate()
        .map(|(k, (f, e))| (k, (f.to_string(), e)))
        .collect();
        assert_eq!(p.speed("couette lammps"), 0.05);
        assert_eq!(p.speed("thick lammps"), 1.0);
        // (30 + 70 + 70) s on 2 workers
        assert_eq!(p.left(0.0, 2), 85.0);
        // a running layer job 50 s in leaves 20 s of its estimate
        p.running.push((0, "thick lammps".into(), 70.0, 10.0));
        assert_eq!(p.left(60.0, 2), 95.0);
    }

    #[test]
    fn jobs_run_longest_estimate_first() {
        let order = std::sync::Arc::new(Mutex::new(Vec::new()));
        let jobs: Vec<Job> = [3.0, 10.0, 1.0, 5.0]
            .into_iter()
            .map(|est| {
                let order = order.clone();
                Job {
                    name: format!("{est}"),
                    what: "t".into(),
                    family: "t".into(),
                    estimate_s: est,
                    run: Box::new(move || {
                        if let Ok(mut o) = order.lock() {
                            o.push(est);
                        }
                        bail!("no work")
                    }),
                }
            })
            .collect();
        let done = run_jobs(jobs, 1);
        assert_eq!(*order.lock().expect("order"), vec![10.0, 5.0, 3.0, 1.0]);
        assert_eq!(done.len(), 4);
        assert!(done.iter().all(|d| d.result.is_err()));
        let t = tier_times(&done);
        assert_eq!((t.len(), t[0].runs), (1, 4));
    }
}
