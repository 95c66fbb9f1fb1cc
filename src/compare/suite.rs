//! The validation set and the runs behind `cargo xtask validate`: each scene
//! run natively (measured in memory) and in LAMMPS (deck, `lmp`, measured
//! from its dumps), or with the LAMMPS side taken from the committed golden
//! results when `lmp` is absent. Runs are resumable: a run directory with a
//! complete `record.json` for the same scene and the same build is not run
//! again.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::dump::reader::Frame;
use crate::dump::writer::write_atomic;
use crate::error::{Error, Result};
use crate::measure::pipeline::{settings_for, RunMeasure, StopRow};
use crate::reference::runner::{run_deck_with, Launcher};
use crate::reference::{run_deck, write_deck, write_deck_with, DeckOptions, Engine};
use crate::run::{run_scene_with, RunOptions};
use crate::scene::Scene;

use super::roundoff;
use super::trajectory::{compare_grains, Comparison, Diff};

/// Size of the validation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Tier {
    /// Minutes on 2 cores (scenes/letter/quick).
    Quick,
    /// The Letter's scale (scenes/letter).
    Full,
}

impl Tier {
    /// "quick" / "full".
    pub fn name(self) -> &'static str {
        match self {
            Tier::Quick => "quick",
            Tier::Full => "full",
        }
    }
}

/// A deterministic-tier scene.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DetScene {
    /// Name (also the golden directory).
    pub name: &'static str,
    /// Scene path relative to the repository.
    pub path: &'static str,
    /// Reference engine.
    pub engine: Engine,
    /// Agreement tolerance (relative).
    pub tol: f64,
    /// Chaotic: agreement is required until divergence only.
    pub chaotic: bool,
}

/// The deterministic tier (tolerances of golden/README.md: 1e-10 on the impact-level
/// scenes, whose trajectories agree to round-off; 1e-8 until divergence on
/// the 200-grain chaotic ones).
pub fn deterministic_set() -> Vec<DetScene> {
    let d = |name, path, engine, tol, chaotic| DetScene {
        name,
        path,
        engine,
        tol,
        chaotic,
    };
    vec![
        d(
            "head-on",
            "scenes/verify/head-on.toml",
            Engine::Lammps,
            1e-10,
            false,
        ),
        d(
            "oblique",
            "scenes/verify/oblique.toml",
            Engine::Lammps,
            1e-10,
            false,
        ),
        d(
            "wall-bounce",
            "scenes/verify/wall-bounce.toml",
            Engine::Lammps,
            1e-10,
            false,
        ),
        d(
            "rolling",
            "scenes/verify/rolling.toml",
            Engine::Lammps,
            1e-10,
            false,
        ),
        d(
            "stack",
            "scenes/verify/stack.toml",
            Engine::Lammps,
            1e-10,
            false,
        ),
        d(
            "settle-200",
            "scenes/verify/settle-200.toml",
            Engine::Lammps,
            1e-8,
            true,
        ),
        d(
            "shear-200",
            "scenes/verify/shear-200.toml",
            Engine::Lammps,
            1e-8,
            true,
        ),
        d(
            "liggghts-head-on",
            "scenes/verify/liggghts/head-on.toml",
            Engine::Liggghts,
            1e-10,
            false,
        ),
        d(
            "liggghts-oblique",
            "scenes/verify/liggghts/oblique.toml",
            Engine::Liggghts,
            1e-10,
            false,
        ),
    ]
}

/// Result of one deterministic-tier comparison.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DetResult {
    /// Scene name.
    pub scene: String,
    /// Reference engine.
    pub engine: String,
    /// "live" or "golden".
    pub source: String,
    /// Max differences over the compared frames (until divergence if chaotic).
    pub max: Diff,
    /// Step of divergence (chaotic scenes).
    pub divergence_step: Option<u64>,
    /// Step at which a native run perturbed by 1e-15 leaves the tolerance
    /// (chaotic scenes: the round-off time scale, [`super::roundoff`]).
    pub perturbed_divergence_step: Option<u64>,
    /// Why it failed (None when it passes).
    pub reason: Option<String>,
    /// Frames compared.
    pub frames: usize,
    /// Tolerance.
    pub tol: f64,
    /// Pass.
    pub pass: bool,
    /// Native wall seconds.
    pub native_wall_s: f64,
    /// Reference wall seconds (live only).
    pub reference_wall_s: Option<f64>,
}

fn native_dumps(scene_path: &Path, out: &Path) -> Result<f64> {
    let scene = Scene::load(scene_path)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let t = Instant::now();
    crate::run::run_scene(&scene, &RunOptions::new(out))?;
    Ok(t.elapsed().as_secs_f64())
}

/// Golden copy of the reference grain dump of a deterministic scene.
pub fn golden_det_dump(root: &Path, d: &DetScene) -> PathBuf {
    root.join("golden/verify")
        .join(d.name)
        .join(format!("{}.grains.dump", d.engine.name()))
}

/// Run one deterministic-tier scene in both engines (or against its golden
/// reference dump) and compare trajectories.
pub fn run_deterministic(root: &Path, d: &DetScene, live: bool, work: &Path) -> Result<DetResult> {
    let scene_path = root.join(d.path);
    let scene = Scene::load(&scene_path)?;
    let dir = work.join("det").join(d.name);
    let native = dir.join("native");
    let native_wall_s = native_dumps(&scene_path, &native)?;
    let (reference, reference_wall_s, source) = if live {
        let rdir = dir.join(d.engine.name());
        write_deck(&scene, d.engine, &rdir, d.path)?;
        let run = run_deck(d.engine, &rdir, |_| {});
        let rep = crate::reference::check::check_run(&scene, d.engine, &rdir, run)?;
        (rdir.join("grains.dump"), Some(rep.wall_s), "live")
    } else {
        (golden_det_dump(root, d), None, "golden")
    };
    let c: Comparison = compare_grains(
        &native.join("grains.dump"),
        &reference,
        scene.domain.lx,
        true,
    )?;
    // forces are reported; the tolerance is on the trajectory (golden/README.md)
    let (max, divergence_step, verdict) = if d.chaotic {
        let perturbed = roundoff::perturbed_run(&scene, roundoff::PERTURBATION)?;
        let v = roundoff::judge(&c, d.tol, &perturbed);
        (v.max, v.divergence_step, Some(v))
    } else {
        (c.max, None, None)
    };
    let (pass, reason) = match &verdict {
        Some(v) => (v.pass, v.reason.clone()),
        None => {
            let pass = max.kinematic() <= d.tol;
            (
                pass,
                (!pass).then(|| format!("differs by more than {:e}", d.tol)),
            )
        }
    };
    Ok(DetResult {
        scene: d.name.into(),
        engine: d.engine.name().into(),
        source: source.into(),
        pass,
        max,
        divergence_step,
        perturbed_divergence_step: verdict.and_then(|v| v.perturbed_step),
        reason,
        frames: c.frames.len(),
        tol: d.tol,
        native_wall_s,
        reference_wall_s,
    })
}

/// A statistical-tier scene.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StatScene {
    /// Name (golden directory).
    pub name: String,
    /// Scene path relative to the repository.
    pub path: String,
    /// Seeds run per engine.
    pub seeds: Vec<u64>,
    /// What the scene measures.
    pub kind: StatKind,
}

/// The kind of a statistical scene: what is checked and fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum StatKind {
    /// A Couette ramp: stops, jump points, the Letter's fits.
    Ramp,
    /// A thick layer: ρ(y), Vx(y) profiles.
    Layer,
    /// OP relaxation after steps in δ: stops and relaxation times.
    Relax,
}

/// The statistical tier of a validation size (≥ 3 seeds per engine for the
/// Couette ramp; two for the thick layer in quick: with
/// one seed per engine the first validation could not tell chaos from an
/// engine difference in ρ(y), golden/README.md).
pub fn statistical_set(tier: Tier) -> Vec<StatScene> {
    use StatKind::{Layer, Ramp, Relax};
    let s = |name: &str, path: &str, seeds: Vec<u64>, kind| StatScene {
        name: name.into(),
        path: path.into(),
        seeds,
        kind,
    };
    match tier {
        Tier::Quick => vec![
            s(
                "couette-p20-quick",
                "scenes/letter/quick/couette-p20.toml",
                vec![1, 2, 3],
                Ramp,
            ),
            s(
                "couette-p30-quick",
                "scenes/letter/quick/couette-p30.toml",
                vec![1, 2, 3],
                Ramp,
            ),
            s(
                "couette-p40-quick",
                "scenes/letter/quick/couette-p40.toml",
                vec![1, 2, 3],
                Ramp,
            ),
            s(
                "relax-p20-quick",
                "scenes/letter/quick/relax-p20.toml",
                vec![1, 2, 3],
                Relax,
            ),
            s(
                "thick-a-quick",
                "scenes/letter/quick/thick-a.toml",
                vec![1, 2],
                Layer,
            ),
            s(
                "thick-b-quick",
                "scenes/letter/quick/thick-b.toml",
                vec![1, 2],
                Layer,
            ),
        ],
        Tier::Full => vec![
            s(
                "couette-p20",
                "scenes/letter/couette-p20.toml",
                vec![1, 2, 3, 4, 5],
                Ramp,
            ),
            s(
                "couette-p30",
                "scenes/letter/couette-p30.toml",
                vec![1, 2, 3, 4, 5],
                Ramp,
            ),
            s(
                "couette-p40",
                "scenes/letter/couette-p40.toml",
                vec![1, 2, 3, 4, 5],
                Ramp,
            ),
            s("thick-a", "scenes/letter/thick-a.toml", vec![1, 2], Layer),
            s("thick-b", "scenes/letter/thick-b.toml", vec![1, 2], Layer),
            // the 20,000-grain variant: two seeds (≈ 1.5 h of LAMMPS each;
            // seed 2 run as emitted jobs)
            s(
                "thick-a-20k",
                "scenes/letter/thick-a-20k.toml",
                vec![1, 2],
                Layer,
            ),
            s(
                "relax-p20",
                "scenes/letter/relax-p20.toml",
                vec![1, 2, 3],
                Relax,
            ),
        ],
    }
}

/// Fractions of each stop's record window measured for error-vs-time.
pub const FRACTIONS: [f64; 4] = [0.125, 0.25, 0.5, 1.0];

/// One measured run.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RunRecord {
    /// Scene name.
    pub scene: String,
    /// "native" or the reference engine.
    pub engine: String,
    /// Seed.
    pub seed: u64,
    /// Wall seconds of the run (integration + output).
    pub wall_s: f64,
    /// Stops measured on all their frames.
    #[serde(serialize_with = "stops_sorted")]
    pub stops: Vec<StopRow>,
    /// Stops measured on each of [`FRACTIONS`] of their frames (means only:
    /// their profiles and ρ(t) windows are neither kept nor written).
    #[serde(serialize_with = "partial_sorted")]
    pub partial: Vec<Vec<StopRow>>,
    /// MPI ranks of a reference run (from its log; absent in native records
    /// and in records written before ranks were noted, which ran serially).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ranks: Option<u32>,
}

impl RunRecord {
    /// Drop the per-bin profiles and ρ(t) windows from the partial-window
    /// stops: the error-against-time analysis uses only their stop means,
    /// and the profiles made golden records three times larger.
    pub fn compact_partial(&mut self) {
        for stop in self.partial.iter_mut().flatten() {
            stop.result.profile.clear();
            stop.result.rho_t.clear();
        }
    }

    /// The stop of a segment.
    pub fn stop(&self, segment: usize) -> Option<&StopRow> {
        self.stops.iter().find(|s| s.segment == segment)
    }

    /// The record's JSON text as `record.json` and golden/ hold it (pretty,
    /// keys in the struct's order; golden/ adds a final newline).
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec_pretty(self).expect("a run record serialises")
    }

    /// A record from its JSON text.
    pub fn from_json(text: &str) -> std::result::Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }
}

/// A stop as a JSON object with its keys in sorted order: the layout of
/// every record written so far (golden/ diffs stay readable and stable).
fn sorted_value<E: serde::ser::Error>(row: &StopRow) -> std::result::Result<serde_json::Value, E> {
    serde_json::to_value(row).map_err(E::custom)
}

fn stops_sorted<S: serde::Serializer>(
    rows: &[StopRow],
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    use serde::Serialize;
    let v = rows
        .iter()
        .map(sorted_value::<S::Error>)
        .collect::<std::result::Result<Vec<_>, _>>()?;
    v.serialize(s)
}

/// Partial stops without `profile` and `rho_t` (see [`RunRecord::compact_partial`]).
fn partial_sorted<S: serde::Serializer>(
    parts: &[Vec<StopRow>],
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    use serde::Serialize;
    let mut out = Vec::with_capacity(parts.len());
    for part in parts {
        let mut vals = Vec::with_capacity(part.len());
        for row in part {
            let mut v = sorted_value::<S::Error>(row)?;
            if let Some(m) = v.as_object_mut() {
                m.remove("profile");
                m.remove("rho_t");
            }
            vals.push(v);
        }
        out.push(vals);
    }
    out.serialize(s)
}

/// A seeded copy of a scene: `extends` the original with `seed = k`.
pub fn seeded_scene(root: &Path, path: &str, seed: u64, dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let orig = root.join(path);
    let abs = std::fs::canonicalize(&orig).map_err(|e| Error::io(&orig, e))?;
    let p = dir.join("seeded.toml");
    write_atomic(
        &p,
        format!("extends = {:?}\nseed = {seed}\n", abs.display().to_string()).as_bytes(),
    )?;
    Ok(p)
}

fn load_record(path: &Path) -> Option<RunRecord> {
    let text = std::fs::read_to_string(path).ok()?;
    RunRecord::from_json(&text).ok()
}

/// Where one seed of a statistical scene runs in one engine:
/// `work/<scene>/s<seed>/<engine>`, with its seeded scene.
struct RunDir {
    out: PathBuf,
    scene_path: PathBuf,
    scene: Scene,
    hash: String,
}

impl RunDir {
    fn new(root: &Path, s: &StatScene, seed: u64, engine: &str, work: &Path) -> Result<Self> {
        let out = work.join(&s.name).join(format!("s{seed}")).join(engine);
        // one seeded copy per engine directory: jobs of one seed run concurrently
        let scene_path = seeded_scene(root, &s.path, seed, &out)?;
        let scene = Scene::load(&scene_path)?;
        // a finished run is reused only for the same scene (the hash of the
        // resolved scene with its seed) and the same record-making code
        // (engine, decks and measurement): editing either reruns it
        let hash = format!(
            "{} {}",
            crate::checkpoint::scene_hash(&scene),
            crate::checkpoint::build_id()
        );
        Ok(RunDir {
            out,
            scene_path,
            scene,
            hash,
        })
    }

    /// The key written beside a record: [`RunDir::hash`], then for a
    /// reference engine its identity as started (runner::engine_id).
    fn key(&self, engine_id: Option<&str>) -> String {
        match engine_id {
            Some(id) => format!("{} {id}", self.hash),
            None => self.hash.clone(),
        }
    }

    /// The record of a finished run with this scene and code; with
    /// `engine_id`, also by that reference engine (a run collected from
    /// jobs may have run on another host's engine, so `None` accepts any).
    fn finished(&self, engine_id: Option<&str>) -> Option<RunRecord> {
        let h = std::fs::read_to_string(self.out.join("scene.hash")).ok()?;
        let h = h.trim();
        let same = match engine_id {
            Some(_) => h == self.key(engine_id),
            None => h == self.hash || h.rsplit_once(' ').is_some_and(|(k, _)| k == self.hash),
        };
        same.then(|| load_record(&self.out.join("record.json")))
            .flatten()
    }
}

/// The record of a finished run of this scene, seed and engine in `work`
/// made by this build (what [`run_stat`] would reuse), if any.
pub fn finished_record(
    root: &Path,
    s: &StatScene,
    seed: u64,
    engine: &str,
    work: &Path,
) -> Result<Option<RunRecord>> {
    Ok(RunDir::new(root, s, seed, engine, work)?.finished(None))
}

/// Run (or resume) one seed of a statistical scene in one engine
/// ("native" or "lammps") and return its record. `work/<scene>/s<seed>/<engine>`.
/// The reference engine runs serially.
pub fn run_stat(
    root: &Path,
    s: &StatScene,
    seed: u64,
    engine: &str,
    work: &Path,
) -> Result<RunRecord> {
    let launcher = Engine::parse(engine).map(Launcher::serial);
    run_stat_with(root, s, seed, engine, work, launcher.as_ref())
}

/// [`run_stat`] with the reference engine started by `launcher` (e.g.
/// `mpirun -np 8 lmp`; `None`: serial). The record notes the rank count.
pub fn run_stat_with(
    root: &Path,
    s: &StatScene,
    seed: u64,
    engine: &str,
    work: &Path,
    launcher: Option<&Launcher>,
) -> Result<RunRecord> {
    let dir = RunDir::new(root, s, seed, engine, work)?;
    // a reference engine and how it starts (serial unless given a launcher)
    let started = Engine::parse(engine)
        .map(|e| (e, launcher.cloned().unwrap_or_else(|| Launcher::serial(e))));
    let engine_id = started
        .as_ref()
        .map(|(e, l)| crate::reference::runner::engine_id(*e, l));
    if let Some(r) = dir.finished(engine_id.as_deref()) {
        return Ok(r);
    }
    let (out, scene) = (&dir.out, &dir.scene);
    let record_path = out.join("record.json");
    let _ = std::fs::remove_file(&record_path);
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let t = Instant::now();
    let (rows, partial, ranks) = match engine {
        "native" => {
            let mut meas = RunMeasure::new(scene, settings_for(scene)).with_fractions(&FRACTIONS);
            run_scene_with(
                scene,
                &RunOptions {
                    no_dumps: true,
                    ..RunOptions::new(out)
                },
                &mut meas,
            )?;
            let (rows, partial) = meas.finish_all();
            (rows, partial, None)
        }
        name => {
            let (eng, started) = started.as_ref().ok_or_else(|| Error::SceneInvalid {
                file: dir.scene_path.clone(),
                field: "engine".into(),
                message: format!("unknown engine {name:?}"),
            })?;
            let eng = *eng;
            // only the columns the measurement and the output check read
            write_deck_with(
                scene,
                eng,
                out,
                &s.path,
                DeckOptions::measurement_for(scene),
            )?;
            // lost atoms / NaN / deep overlaps in the output stop the tier
            // here, with step and grains, instead of as NaN means later
            let run = run_deck_with(eng, started, out, |_| {});
            let report = crate::reference::check::check_run_log(scene, eng, out, run)?;
            // the dumps' check rides on the measurement's one read of them
            let mut scan = crate::reference::check::FrameScan::new(scene, out, true);
            let mut inspect = |p: &Path, g: &Frame, c: &Frame| match scan.frame(p, g, Some(c))? {
                None => Ok(()),
                Some(f) => Err(f.into_error(eng, out)),
            };
            let (rows, partial) = crate::measure::files::measure_dir_inspected(
                scene,
                out,
                &FRACTIONS,
                Some(&mut inspect),
            )?;
            // the dumps are large and fully summarised by the record
            let _ = crate::reference::remove_dumps(out);
            (rows, partial, Some(report.ranks))
        }
    };
    let mut record = RunRecord {
        scene: s.name.clone(),
        engine: engine.into(),
        seed,
        wall_s: t.elapsed().as_secs_f64(),
        stops: rows,
        partial,
        ranks,
    };
    record.compact_partial();
    write_atomic(&record_path, &record.to_json())?;
    write_atomic(
        &out.join("scene.hash"),
        format!("{}\n", dir.key(engine_id.as_deref())).as_bytes(),
    )?;
    Ok(record)
}

/// Golden record of a statistical run: `golden/<tier>/<scene>/<engine>-s<seed>.json`.
pub fn golden_record_path(
    root: &Path,
    tier: Tier,
    scene: &str,
    engine: &str,
    seed: u64,
) -> PathBuf {
    root.join("golden")
        .join(tier.name())
        .join(scene)
        .join(format!("{engine}-s{seed}.json"))
}

/// Read a golden record.
pub fn load_golden(
    root: &Path,
    tier: Tier,
    scene: &str,
    engine: &str,
    seed: u64,
) -> Result<RunRecord> {
    let p = golden_record_path(root, tier, scene, engine, seed);
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
    RunRecord::from_json(&text).map_err(|e| Error::SceneParse {
        file: p.clone(),
        message: format!("not a golden run record: {e}; regenerate with `cargo xtask reference`"),
    })
}
