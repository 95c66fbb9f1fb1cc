//! The statistical tier as independent jobs, for runs that leave one machine.
//!
//! - `validate [--full] --emit-jobs DIR`: one job per (scene, seed, engine)
//!   in `DIR/jobs.tsv`, longest first, and `DIR/slurm.sh`, a Slurm job
//!   array whose task K runs job K through this same executable;
//! - `validate --run-job DIR K`: run job K; its record goes to
//!   `DIR/runs/<scene>/s<seed>/<engine>/` (the layout of a local
//!   validation, so a finished job is never run twice);
//! - `validate --collect DIR`: measure and report the records the jobs wrote
//!   (an error lists the jobs without a record by this build).
//!
//! A job's record is reused only by the executable that wrote it (the
//! build identity in `scene.hash`), so emit, run and collect with one build.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use granflow::compare::suite::{self, StatKind, StatScene, Tier};
use granflow::dump::writer::write_atomic;
use granflow::reference::runner::Launcher;
use granflow::reference::Engine;

use crate::opts::Opts;

/// Name of the job list inside a jobs directory.
pub const JOBS_FILE: &str = "jobs.tsv";
/// Name of the Slurm job-array script inside a jobs directory.
pub const SLURM_FILE: &str = "slurm.sh";

/// One job: a seed of a statistical scene in one engine.
#[derive(Debug, Clone, PartialEq)]
pub struct JobLine {
    /// Scene name.
    pub scene: String,
    /// Scene path (relative to the repository, or absolute).
    pub path: String,
    /// What the scene measures.
    pub kind: StatKind,
    /// Seed.
    pub seed: u64,
    /// "native" or "lammps".
    pub engine: String,
}

/// A jobs directory's list.
#[derive(Debug, Clone, PartialEq)]
pub struct JobList {
    /// Tier of the validation that emitted it.
    pub tier: Tier,
    /// Repository the scene paths are relative to.
    pub root: PathBuf,
    /// The jobs, by index.
    pub jobs: Vec<JobLine>,
}

fn kind_name(k: StatKind) -> &'static str {
    match k {
        StatKind::Ramp => "ramp",
        StatKind::Layer => "layer",
        StatKind::Relax => "relax",
    }
}

fn kind_of(s: &str) -> Option<StatKind> {
    match s {
        "ramp" => Some(StatKind::Ramp),
        "layer" => Some(StatKind::Layer),
        "relax" => Some(StatKind::Relax),
        _ => None,
    }
}

impl JobList {
    /// The statistical scenes of the list, in order of first appearance,
    /// each with its seeds in order.
    pub fn scenes(&self) -> Vec<StatScene> {
        let mut v: Vec<StatScene> = Vec::new();
        for j in &self.jobs {
            match v.iter_mut().find(|s| s.name == j.scene) {
                Some(s) if !s.seeds.contains(&j.seed) => s.seeds.push(j.seed),
                Some(_) => {}
                None => v.push(StatScene {
                    name: j.scene.clone(),
                    path: j.path.clone(),
                    seeds: vec![j.seed],
                    kind: j.kind,
                }),
            }
        }
        for s in &mut v {
            s.seeds.sort_unstable();
        }
        v
    }

    /// The text of `jobs.tsv`.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# granflow validation jobs (cargo xtask validate --emit-jobs): one line per \
             (scene, seed, engine), longest first"
        );
        let _ = writeln!(s, "# tier\t{}", self.tier.name());
        let _ = writeln!(s, "# root\t{}", self.root.display());
        let _ = writeln!(s, "# index\tscene\tpath\tkind\tseed\tengine");
        for (k, j) in self.jobs.iter().enumerate() {
            let _ = writeln!(
                s,
                "{k}\t{}\t{}\t{}\t{}\t{}",
                j.scene,
                j.path,
                kind_name(j.kind),
                j.seed,
                j.engine
            );
        }
        s
    }

    /// Parse `jobs.tsv` (`file` names it in errors).
    pub fn parse(text: &str, file: &Path) -> Result<Self> {
        let (mut tier, mut root, mut jobs) = (None, None, Vec::new());
        for (n, line) in text.lines().enumerate() {
            let at = || format!("{} line {}", file.display(), n + 1);
            let f: Vec<&str> = line.split('\t').collect();
            match f.as_slice() {
                ["# tier", t] => {
                    tier = Some(match *t {
                        "quick" => Tier::Quick,
                        "full" => Tier::Full,
                        _ => bail!("{}: tier {t:?}; expected quick or full", at()),
                    })
                }
                ["# root", r] => root = Some(PathBuf::from(r)),
                _ if line.starts_with('#') || line.trim().is_empty() => {}
                [k, scene, path, kind, seed, engine] => {
                    if k.parse::<usize>().ok() != Some(jobs.len()) {
                        bail!("{}: job index {k:?}, expected {}", at(), jobs.len());
                    }
                    let kind = kind_of(kind).with_context(|| {
                        format!("{}: kind {kind:?}; expected ramp, layer or relax", at())
                    })?;
                    let seed = seed
                        .parse()
                        .with_context(|| format!("{}: seed {seed:?} is not a number", at()))?;
                    if *engine != "native" && Engine::parse(engine).is_none() {
                        bail!("{}: engine {engine:?}; expected native or lammps", at());
                    }
                    jobs.push(JobLine {
                        scene: scene.to_string(),
                        path: path.to_string(),
                        kind,
                        seed,
                        engine: engine.to_string(),
                    });
                }
                _ => bail!(
                    "{}: expected 6 tab-separated fields (index, scene, path, kind, seed, \
                     engine); regenerate the file with `cargo xtask validate --emit-jobs`",
                    at()
                ),
            }
        }
        Ok(JobList {
            tier: tier.with_context(|| format!("{}: no `# tier` line", file.display()))?,
            root: root.with_context(|| format!("{}: no `# root` line", file.display()))?,
            jobs,
        })
    }
}

/// Read `DIR/jobs.tsv`.
pub fn read(dir: &Path) -> Result<JobList> {
    let p = dir.join(JOBS_FILE);
    let text = std::fs::read_to_string(&p).with_context(|| {
        format!(
            "{}: no job list (write one with `cargo xtask validate --emit-jobs {}`)",
            p.display(),
            dir.display()
        )
    })?;
    JobList::parse(&text, &p)
}

/// Single quotes for a POSIX shell word.
fn quoted(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The Slurm job-array script: task K runs job K through `exe`.
fn slurm_script(exe: &Path, root: &Path, dir: &Path, n: usize, lmp: Option<&str>) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "#!/bin/sh");
    let _ = writeln!(
        s,
        "# Slurm job array of a granflow validation (cargo xtask validate --emit-jobs):"
    );
    let _ = writeln!(
        s,
        "# task K runs line K of {JOBS_FILE}; submit with `sbatch {SLURM_FILE}`, then"
    );
    let _ = writeln!(
        s,
        "# report with `cargo xtask validate --collect {}`.",
        dir.display()
    );
    let _ = writeln!(s, "#SBATCH --job-name=granflow");
    let _ = writeln!(s, "#SBATCH --array=0-{}", n.saturating_sub(1));
    let _ = writeln!(s, "#SBATCH --ntasks=1");
    let _ = writeln!(s, "#SBATCH --output={}/logs/job-%a.out", dir.display());
    let _ = writeln!(s, "set -eu");
    match lmp {
        Some(l) => {
            let _ = writeln!(s, "export GRANFLOW_LMP={}", quoted(l));
        }
        None => {
            let _ = writeln!(
                s,
                "# LAMMPS under MPI for the reference runs, e.g.: export GRANFLOW_LMP='srun lmp'"
            );
        }
    }
    let _ = writeln!(s, "cd {}", quoted(&root.to_string_lossy()));
    let _ = writeln!(
        s,
        "exec {} validate --run-job {} \"$SLURM_ARRAY_TASK_ID\"",
        quoted(&exe.to_string_lossy()),
        quoted(&dir.to_string_lossy())
    );
    s
}

fn absolute(p: &Path) -> Result<PathBuf> {
    if p.is_absolute() {
        return Ok(p.to_path_buf());
    }
    Ok(std::env::current_dir()
        .context("current directory")?
        .join(p))
}

/// `--emit-jobs DIR`: write the job list and the Slurm script.
pub fn emit(root: &Path, o: &Opts, dir: &Path) -> Result<()> {
    let dir = absolute(dir)?;
    // Slurm opens the tasks' output files before a task runs
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let mut jobs: Vec<(f64, JobLine)> = Vec::new();
    for s in o.stat_scenes() {
        for &seed in &s.seeds {
            for engine in ["native", "lammps"] {
                // the golden record's wall time orders the list, longest first
                let est = suite::load_golden(root, o.tier, &s.name, engine, seed)
                    .map_or(0.0, |r| r.wall_s);
                jobs.push((
                    est,
                    JobLine {
                        scene: s.name.clone(),
                        path: s.path.clone(),
                        kind: s.kind,
                        seed,
                        engine: engine.into(),
                    },
                ));
            }
        }
    }
    if jobs.is_empty() {
        bail!("no statistical scene matches; check --scene");
    }
    jobs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let list = JobList {
        tier: o.tier,
        root: root.to_path_buf(),
        jobs: jobs.into_iter().map(|(_, j)| j).collect(),
    };
    let exe = std::env::current_exe().context("path of this executable")?;
    write_atomic(&dir.join(JOBS_FILE), list.to_text().as_bytes())?;
    let script = slurm_script(&exe, root, &dir, list.jobs.len(), o.lmp.as_deref());
    write_atomic(&dir.join(SLURM_FILE), script.as_bytes())?;
    println!(
        "{} jobs in {}; submit {} (a Slurm array), or run them with a loop:\n  \
         for k in $(seq 0 {}); do {} validate --run-job {} $k; done\n\
         then: cargo xtask validate --collect {}",
        list.jobs.len(),
        dir.join(JOBS_FILE).display(),
        dir.join(SLURM_FILE).display(),
        list.jobs.len() - 1,
        exe.display(),
        dir.display(),
        dir.display()
    );
    Ok(())
}

/// `--run-job DIR K`: run job K of the list (resumable: a finished one is
/// reused). A native job uses every core of its host.
pub fn run_job(o: &Opts, dir: &Path, k: usize) -> Result<()> {
    let list = read(dir)?;
    let Some(j) = list.jobs.get(k) else {
        bail!(
            "job {k} is not in {} (it holds jobs 0..{})",
            dir.join(JOBS_FILE).display(),
            list.jobs.len()
        );
    };
    let s = StatScene {
        name: j.scene.clone(),
        path: j.path.clone(),
        seeds: vec![j.seed],
        kind: j.kind,
    };
    let launcher = match Engine::parse(&j.engine) {
        Some(e) => Some(Launcher::choose(e, o.lmp.as_deref())?),
        None => None,
    };
    let t = std::time::Instant::now();
    let r = suite::run_stat_with(
        &list.root,
        &s,
        j.seed,
        &j.engine,
        &dir.join("runs"),
        launcher.as_ref(),
    )
    .with_context(|| format!("job {k}: {} seed {} {}", j.scene, j.seed, j.engine))?;
    println!(
        "job {k}: {} seed {} {}: {} stops in {:.1} s{}",
        j.scene,
        j.seed,
        j.engine,
        r.stops.len(),
        t.elapsed().as_secs_f64(),
        r.ranks
            .filter(|&n| n > 1)
            .map_or(String::new(), |n| format!(" on {n} ranks"))
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_list_round_trips_and_groups_seeds_by_scene() {
        let line = |scene: &str, seed, engine: &str| JobLine {
            scene: scene.into(),
            path: format!("scenes/{scene}.toml"),
            kind: StatKind::Ramp,
            seed,
            engine: engine.into(),
        };
        let list = JobList {
            tier: Tier::Full,
            root: PathBuf::from("/repo"),
            jobs: vec![
                line("a", 2, "lammps"),
                line("b", 1, "native"),
                line("a", 1, "native"),
            ],
        };
        let back = JobList::parse(&list.to_text(), Path::new("jobs.tsv")).expect("parse");
        assert_eq!(back, list);
        let scenes = back.scenes();
        assert_eq!(scenes.len(), 2);
        assert_eq!(
            (scenes[0].name.as_str(), scenes[0].seeds.clone()),
            ("a", vec![1, 2])
        );
    }

    #[test]
    fn malformed_job_line_names_file_and_line() {
        let text = "# tier\tfull\n# root\t/r\n0\ta\tp\tramp\tone\tnative\n";
        let err = JobList::parse(text, Path::new("d/jobs.tsv")).expect_err("bad seed");
        let msg = format!("{err:#}");
        assert!(
            msg.contains("d/jobs.tsv line 3") && msg.contains("seed"),
            "{msg}"
        );
    }
}
