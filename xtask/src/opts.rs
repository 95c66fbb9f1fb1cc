//! The options of `cargo xtask validate`: what a validation runs (tier,
//! scenes, seeds, parallel runs, the reference engine's launcher) and what
//! it does with the statistical runs (run, emit jobs, collect, one job, or
//! report the golden records), parsed from the command line and from a
//! `--set` file. Parses only; runs nothing.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use granflow::compare::suite::{self, StatKind, StatScene, Tier};

/// What a validation does with the statistical runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Mode {
    /// Run them here (or reuse finished ones).
    Run,
    /// Write them as independent jobs into DIR and stop.
    EmitJobs(PathBuf),
    /// Measure and report the records the jobs in DIR wrote.
    Collect(PathBuf),
    /// Run job K of DIR.
    RunJob(PathBuf, usize),
    /// Report the committed golden records of both engines (`--from-golden`):
    /// only the deterministic tier runs.
    Golden,
}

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
    /// Command starting LAMMPS for the statistical runs (`--lmp`; else
    /// `GRANFLOW_LMP`, else `lmp`); the trajectory tier always runs `lmp`
    /// serially.
    pub lmp: Option<String>,
    /// Run, emit, collect or run one job.
    pub mode: Mode,
    /// A statistical set read from a file (`--set FILE`) instead of the tier's.
    pub set: Option<Vec<StatScene>>,
}

impl Opts {
    /// The default options of a tier (used by `golden` and `reference`).
    pub fn new(root: &Path, tier: Tier) -> Self {
        Opts {
            tier,
            scene: None,
            out: root.join("target/validate"),
            seeds: None,
            jobs: 2,
            lmp: None,
            mode: Mode::Run,
            set: None,
        }
    }

    /// The statistical scenes of this validation (tier, `--scene`, `--seeds`).
    pub fn stat_scenes(&self) -> Vec<StatScene> {
        self.set
            .clone()
            .unwrap_or_else(|| suite::statistical_set(self.tier))
            .into_iter()
            .filter(|s| self.keep(&s.name))
            .map(|mut s| {
                if let Some(n) = self.seeds {
                    s.seeds.truncate(n);
                }
                s
            })
            .collect()
    }

    /// A `--scene` that keeps no scene of the tier is a typo, not an empty
    /// validation: refused, naming the scenes it can select from.
    pub fn check_scene(&self) -> Result<()> {
        let Some(f) = &self.scene else {
            return Ok(());
        };
        let stat = self
            .set
            .clone()
            .unwrap_or_else(|| suite::statistical_set(self.tier));
        let names: Vec<String> = suite::deterministic_set()
            .into_iter()
            .map(|d| d.name.to_string())
            .chain(stat.into_iter().map(|s| s.name))
            .collect();
        if names.iter().any(|n| n.contains(f.as_str())) {
            return Ok(());
        }
        bail!(
            "--scene {f:?} matches no scene of the {} tier (NAME keeps the scenes whose name \
             contains it); the scenes are: {}",
            self.tier.name(),
            names.join(", ")
        )
    }

    pub fn keep(&self, name: &str) -> bool {
        self.scene
            .as_ref()
            .is_none_or(|s| name.contains(s.as_str()))
    }
}

const USAGE: &str = "usage: cargo xtask validate [--quick | --full] [--scene NAME] [--set FILE] [--out DIR] [--seeds N] [--jobs N] [--lmp CMD] [--emit-jobs DIR | --collect DIR | --run-job DIR K | --from-golden]";

/// A statistical set from a TOML file: `[[scene]]` tables with `name`,
/// `path` (relative to the repository or absolute), `kind` ("ramp",
/// "layer", "relax") and `seeds`.
fn read_set(file: &Path) -> Result<Vec<StatScene>> {
    let text = std::fs::read_to_string(file).with_context(|| file.display().to_string())?;
    let v: toml::Value = toml::from_str(&text).with_context(|| file.display().to_string())?;
    let at = |k: usize, key: &str| format!("{}: scene {} field `{key}`", file.display(), k + 1);
    let tables = v
        .get("scene")
        .and_then(|s| s.as_array())
        .with_context(|| format!("{}: no [[scene]] tables", file.display()))?;
    let mut out = Vec::new();
    for (k, s) in tables.iter().enumerate() {
        let text = |key: &str| -> Result<String> {
            s.get(key)
                .and_then(|x| x.as_str())
                .map(str::to_string)
                .with_context(|| format!("{}: expected a string", at(k, key)))
        };
        let kind = match text("kind")?.as_str() {
            "ramp" => StatKind::Ramp,
            "layer" => StatKind::Layer,
            "relax" => StatKind::Relax,
            other => bail!(
                "{}: {other:?}; expected ramp, layer or relax",
                at(k, "kind")
            ),
        };
        let seeds = s
            .get("seeds")
            .and_then(|x| x.as_array())
            .and_then(|a| {
                a.iter()
                    .map(|x| x.as_integer().and_then(|i| u64::try_from(i).ok()))
                    .collect::<Option<Vec<u64>>>()
            })
            .filter(|v| !v.is_empty())
            .with_context(|| {
                format!("{}: expected a list of seeds, e.g. [1, 2]", at(k, "seeds"))
            })?;
        out.push(StatScene {
            name: text("name")?,
            path: text("path")?,
            seeds,
            kind,
        });
    }
    Ok(out)
}

fn positive(it: Option<&String>, flag: &str) -> Result<usize> {
    let v = it.with_context(|| format!("{flag} needs a number; {USAGE}"))?;
    match v.parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => bail!("{flag} {v:?}: expected a positive integer; {USAGE}"),
    }
}

pub fn parse(root: &Path, args: &[String]) -> Result<Opts> {
    let mut o = Opts::new(root, Tier::Quick);
    let mut it = args.iter();
    let dir = |v: Option<&String>, flag: &str| -> Result<PathBuf> {
        Ok(PathBuf::from(v.with_context(|| {
            format!("{flag} needs a directory; {USAGE}")
        })?))
    };
    while let Some(a) = it.next() {
        match a.as_str() {
            "--quick" => o.tier = Tier::Quick,
            "--full" => o.tier = Tier::Full,
            "--scene" => o.scene = Some(it.next().context("--scene needs a name")?.clone()),
            "--out" => o.out = dir(it.next(), "--out")?,
            "--set" => o.set = Some(read_set(&dir(it.next(), "--set")?)?),
            "--seeds" => o.seeds = Some(positive(it.next(), "--seeds")?),
            "--jobs" => o.jobs = positive(it.next(), "--jobs")?,
            "--lmp" => {
                o.lmp = Some(
                    it.next()
                        .with_context(|| {
                            format!("--lmp needs a command, e.g. \"mpirun -np 8 lmp\"; {USAGE}")
                        })?
                        .clone(),
                )
            }
            "--emit-jobs" => o.mode = Mode::EmitJobs(dir(it.next(), "--emit-jobs")?),
            "--collect" => o.mode = Mode::Collect(dir(it.next(), "--collect")?),
            "--from-golden" => o.mode = Mode::Golden,
            "--run-job" => {
                let d = dir(it.next(), "--run-job")?;
                let v = it
                    .next()
                    .with_context(|| format!("--run-job DIR needs a job index; {USAGE}"))?;
                let k = v.parse::<usize>().with_context(|| {
                    format!(
                        "--run-job {} {v:?}: expected a job index (0, 1, ...)",
                        d.display()
                    )
                })?;
                o.mode = Mode::RunJob(d, k);
            }
            other => bail!("unknown option {other}; {USAGE}"),
        }
    }
    // collected and single jobs take their scenes from the jobs' list
    if !matches!(o.mode, Mode::Collect(_) | Mode::RunJob(..)) {
        o.check_scene()?;
    }
    Ok(o)
}
