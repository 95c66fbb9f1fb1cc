//! The output of a reference run checked the way the native monitor checks a
//! native run (docs/stability.md). LAMMPS does not stop on NaN: a NaN force
//! makes NaN velocities and positions, the neighbour check never triggers
//! (NaN comparisons are false) and the run completes with `-nan` in the
//! thermo output and the dumps (`tests/suite/lammps_extreme.rs` confirms it). It
//! stops only on lost atoms (`thermo_modify lost error`, the default our
//! decks keep), at the first thermo output after the loss. So after every
//! run the harness reads what the run wrote:
//!
//! - the thermo block of the log: every value finite;
//! - every grain frame: every value finite, every grain of the scene present
//!   (LAMMPS drops atoms that leave a non-periodic side), y inside a bounded
//!   box;
//! - every contact frame: every value finite, overlap at most
//!   [`OVERLAP_LIMIT`] of the smaller radius;
//! - between consecutive grain frames, when nothing drives the system, the
//!   total energy (kinetic + ½ kn δ² + ½ |ft|²/kt per contact, + ½ kn δ² per
//!   wall contact) grows by at most [`ENERGY_GROWTH_LIMIT`]; only with a
//!   contact dump and the `gran/hooke/history` parameter set (LAMMPS decks:
//!   LIGGGHTS decks write no contact dump and take kn from the material).
//!
//! The native monitor looks at every step; these checks see the steps the
//! run wrote (dump frames, thermo outputs). A problem that comes and goes
//! between two outputs (a deep overlap that peaks inside a settle segment,
//! which writes no frames) is not seen here.

use std::path::Path;

use crate::dump::reader::{ContactFrames, DumpSeries, Frame};
use crate::error::{Error, Result};
use crate::math::INERTIA_FACTOR;
use crate::monitor::{
    undriven, Problem, ProblemKind, ENERGY_FLOOR, ENERGY_GROWTH_LIMIT, OVERLAP_LIMIT,
};
use crate::scene::{ContactModel, Domain, Scene};

use super::{Engine, CONTACT_DUMP};

/// How many grains or pairs a message lists (as the native monitor).
const SHOW: usize = 8;

/// The first problem found in a reference run's output.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    /// Step of the output that shows it.
    pub step: u64,
    /// Grain ids involved (1-based, as in the dumps), most severe first.
    pub grains: Vec<u32>,
    /// What was found and in which file.
    pub what: String,
    /// Kind (for the likely cause); `None` for an engine error of another kind.
    pub kind: Option<ProblemKind>,
}

impl Finding {
    /// The error reported for this finding.
    pub fn into_error(self, engine: Engine, dir: &Path) -> Error {
        let cause = self.kind.map_or(
            "see the engine's ERROR line and docs/stability.md",
            Problem::cause_of,
        );
        Error::ReferenceUnstable {
            binary: engine.binary().into(),
            dir: dir.to_path_buf(),
            step: self.step,
            message: format!(
                "{}; likely cause: {cause}. Check the scene natively with `granflow run` \
                 (its monitor stops at the first bad step) and `granflow check`.",
                self.what
            ),
        }
    }
}

/// One thermo output of the log.
#[derive(Debug, Clone)]
pub struct ThermoRow {
    /// Step.
    pub step: u64,
    /// 1-based line in the log.
    pub line: usize,
    /// Column names (`Step Time KinEng Atoms`).
    pub names: Vec<String>,
    /// Values (NaN/Inf as printed: `nan`, `-nan`, `inf`).
    pub values: Vec<f64>,
}

/// The thermo outputs of a LAMMPS/LIGGGHTS log: the lines under a `Step …`
/// header with as many numbers as the header has names.
pub fn thermo_rows(log: &str) -> Vec<ThermoRow> {
    let mut names: Vec<String> = Vec::new();
    let mut rows = Vec::new();
    for (k, line) in log.lines().enumerate() {
        let toks: Vec<&str> = line.split_ascii_whitespace().collect();
        if toks.first() == Some(&"Step") {
            names = toks.iter().map(|s| s.to_string()).collect();
            continue;
        }
        if names.is_empty() || toks.len() != names.len() {
            continue;
        }
        let values: Option<Vec<f64>> = toks.iter().map(|t| t.parse::<f64>().ok()).collect();
        let Some(values) = values else { continue };
        let step = values[0];
        if step.is_finite() && step >= 0.0 && step.fract() == 0.0 {
            rows.push(ThermoRow {
                step: step as u64,
                line: k + 1,
                names: names.clone(),
                values,
            });
        }
    }
    rows
}

/// Log file of a deck directory.
pub fn log_path(engine: Engine, dir: &Path) -> std::path::PathBuf {
    dir.join(format!("log.{}", engine.name()))
}

fn list(ids: &[u32]) -> String {
    let mut s = ids
        .iter()
        .take(SHOW)
        .map(|i| format!("grain {i}"))
        .collect::<Vec<_>>()
        .join(", ");
    if ids.len() > SHOW {
        s.push_str(&format!(" and {} more", ids.len() - SHOW));
    }
    s
}

fn col(f: &Frame, name: &str, file: &Path, line: u64) -> Result<usize> {
    f.col(name).ok_or_else(|| Error::Dump {
        file: file.to_path_buf(),
        line,
        message: format!(
            "frame at step {} has no column `{name}`; the check needs the deck's column set \
             (regenerate the deck with `granflow deck`)",
            f.step
        ),
    })
}

/// Per-grain data of one frame, indexed by id − 1.
struct Grains {
    present: Vec<bool>,
    y: Vec<f64>,
    radius: Vec<f64>,
    kinetic: f64,
}

/// Checks of one grain frame; returns the grains data for the contact check.
fn grain_frame(
    scene: &Scene,
    f: &Frame,
    file: &Path,
    line: u64,
) -> Result<(Grains, Option<Finding>)> {
    let (g, nonfinite) = read_grains(scene.total_grains(), f, file, line)?;
    let at = FrameAt {
        step: f.step,
        name: file.display().to_string(),
        line,
    };
    let finding = at
        .nonfinite(nonfinite)
        .or_else(|| at.missing(&g, f.rows))
        .or_else(|| at.outside(&g, &scene.domain));
    Ok((g, finding))
}

/// The grains of a frame of a scene of `n` grains, by id, and the ids of
/// those with a non-finite value; an id outside 1..n is an error.
fn read_grains(n: usize, f: &Frame, file: &Path, line: u64) -> Result<(Grains, Vec<u32>)> {
    let (id, y, vx, vy, w, r, m) = (
        col(f, "id", file, line)?,
        col(f, "y", file, line)?,
        col(f, "vx", file, line)?,
        col(f, "vy", file, line)?,
        col(f, "omegaz", file, line)?,
        col(f, "radius", file, line)?,
        col(f, "mass", file, line)?,
    );
    let mut g = Grains {
        present: vec![false; n],
        y: vec![f64::NAN; n],
        radius: vec![f64::NAN; n],
        kinetic: 0.0,
    };
    let mut nonfinite = Vec::new();
    for k in 0..f.rows {
        let row = f.row(k);
        let gid = row[id];
        if !(gid >= 1.0 && gid <= n as f64 && gid.fract() == 0.0) {
            return Err(Error::Dump {
                file: file.to_path_buf(),
                line,
                message: format!(
                    "frame at step {}: atom id {gid} outside 1..{n} (a dump from another scene?)",
                    f.step
                ),
            });
        }
        let i = gid as usize - 1;
        if row.iter().any(|v| !v.is_finite()) {
            nonfinite.push(gid as u32);
        }
        g.present[i] = true;
        g.y[i] = row[y];
        g.radius[i] = row[r];
        g.kinetic += 0.5 * row[m] * (row[vx] * row[vx] + row[vy] * row[vy])
            + 0.5 * INERTIA_FACTOR * row[m] * row[r] * row[r] * row[w] * row[w];
    }
    Ok((g, nonfinite))
}

/// Where a grain frame lies (its step, file and line), for its findings.
struct FrameAt {
    step: u64,
    name: String,
    line: u64,
}

impl FrameAt {
    fn finding(&self, grains: Vec<u32>, what: String, kind: ProblemKind) -> Option<Finding> {
        Some(Finding {
            step: self.step,
            grains,
            what,
            kind: Some(kind),
        })
    }

    /// Grains with a non-finite value.
    fn nonfinite(&self, ids: Vec<u32>) -> Option<Finding> {
        if ids.is_empty() {
            return None;
        }
        let what = format!(
            "non-finite values (NaN/Inf) in the frame at step {} of {} (line {}): {}",
            self.step,
            self.name,
            self.line,
            list(&ids)
        );
        self.finding(ids, what, ProblemKind::NonFinite)
    }

    /// Grains absent from the frame (of `rows` rows).
    fn missing(&self, g: &Grains, rows: usize) -> Option<Finding> {
        let n = g.present.len();
        let missing: Vec<u32> = (0..n)
            .filter(|&i| !g.present[i])
            .map(|i| i as u32 + 1)
            .collect();
        if missing.is_empty() {
            return None;
        }
        let what = format!(
            "the frame at step {} of {} (line {}) holds {rows} of {n} grains; lost by the \
             engine: {}",
            self.step,
            self.name,
            self.line,
            list(&missing)
        );
        self.finding(missing, what, ProblemKind::LeftBox)
    }

    /// Grains outside a box that is not periodic in y.
    fn outside(&self, g: &Grains, d: &Domain) -> Option<Finding> {
        if d.periodic_y {
            return None;
        }
        let out: Vec<u32> = (0..g.y.len())
            .filter(|&i| !(g.y[i] >= d.ylo && g.y[i] <= d.yhi))
            .map(|i| i as u32 + 1)
            .collect();
        if out.is_empty() {
            return None;
        }
        let what = format!(
            "left the box through a non-periodic side in the frame at step {} of {} \
             (line {}): {}",
            self.step,
            self.name,
            self.line,
            out.iter()
                .take(SHOW)
                .map(|&i| format!("grain {i} at y = {:.6}", g.y[i as usize - 1]))
                .collect::<Vec<_>>()
                .join(", ")
        );
        self.finding(out, what, ProblemKind::LeftBox)
    }
}

/// Checks of one contact frame; returns the elastic energy of its contacts.
fn contact_frame(
    scene: &Scene,
    g: &Grains,
    f: &Frame,
    file: &Path,
    line: u64,
) -> Result<(f64, Option<Finding>)> {
    let scan = scan_contacts(scene, g, f, file, line)?;
    let at = FrameAt {
        step: f.step,
        name: file.display().to_string(),
        line,
    };
    let finding = at
        .contact_nonfinite(scan.nonfinite)
        .or_else(|| at.overlaps(scan.deep));
    Ok((scan.elastic, finding))
}

/// What one pass over a contact frame finds: the contacts' elastic energy,
/// the grains of contacts with a non-finite value, and the contacts
/// pressed beyond [`OVERLAP_LIMIT`] (grain ids and overlap / smaller radius).
struct ContactScan {
    elastic: f64,
    nonfinite: Vec<u32>,
    deep: Vec<(u32, u32, f64)>,
}

/// [`ContactScan`] of frame `f`, whose grains are `g`; a grain id outside
/// the scene's is an error.
fn scan_contacts(
    scene: &Scene,
    g: &Grains,
    f: &Frame,
    file: &Path,
    line: u64,
) -> Result<ContactScan> {
    let n = g.present.len();
    let (i1, i2, dist) = (
        col(f, "id1", file, line)?,
        col(f, "id2", file, line)?,
        col(f, "dist", file, line)?,
    );
    let (fx, fy) = (f.col("ftx"), f.col("fty"));
    let (kn, kt) = (scene.contact.kn, scene.contact.kt);
    let mut scan = ContactScan {
        elastic: 0.0,
        nonfinite: Vec::new(),
        deep: Vec::new(),
    };
    for k in 0..f.rows {
        let row = f.row(k);
        let (a, b) = (row[i1], row[i2]);
        let valid = |x: f64| x >= 1.0 && x <= n as f64 && x.fract() == 0.0;
        if !valid(a) || !valid(b) {
            return Err(Error::Dump {
                file: file.to_path_buf(),
                line,
                message: format!(
                    "contact frame at step {} names grain ids {a}, {b} outside 1..{n} (a dump \
                     from another scene?)",
                    f.step
                ),
            });
        }
        let (a, b) = (a as u32, b as u32);
        if row.iter().any(|v| !v.is_finite()) {
            scan.nonfinite.push(a);
            scan.nonfinite.push(b);
            continue;
        }
        let (ra, rb) = (g.radius[a as usize - 1], g.radius[b as usize - 1]);
        let overlap = ra + rb - row[dist];
        let frac = overlap / ra.min(rb);
        if frac > OVERLAP_LIMIT {
            scan.deep.push((a, b, frac));
        }
        if overlap > 0.0 {
            scan.elastic += 0.5 * kn * overlap * overlap;
        }
        if let (Some(x), Some(y)) = (fx, fy) {
            if kt > 0.0 {
                // ½ kt |shear|² with |ft| = kt |shear| (exact without
                // tangential damping and sliding; an estimate otherwise)
                scan.elastic += 0.5 * (row[x] * row[x] + row[y] * row[y]) / kt;
            }
        }
    }
    Ok(scan)
}

impl FrameAt {
    /// Grains of contacts with a non-finite value.
    fn contact_nonfinite(&self, mut ids: Vec<u32>) -> Option<Finding> {
        if ids.is_empty() {
            return None;
        }
        ids.dedup();
        let what = format!(
            "non-finite values (NaN/Inf) in the contact frame at step {} of {} (line {}): {}",
            self.step,
            self.name,
            self.line,
            list(&ids)
        );
        self.finding(ids, what, ProblemKind::NonFinite)
    }

    /// Contacts pressed beyond [`OVERLAP_LIMIT`], deepest first.
    fn overlaps(&self, mut deep: Vec<(u32, u32, f64)>) -> Option<Finding> {
        if deep.is_empty() {
            return None;
        }
        deep.sort_by(|x, y| y.2.total_cmp(&x.2));
        let what = format!(
            "overlap beyond {OVERLAP_LIMIT} of the smaller radius in the contact frame at step {} \
             of {} (line {}): {}",
            self.step,
            self.name,
            self.line,
            deep.iter()
                .take(SHOW)
                .map(|(a, b, r)| format!("grain {a} – grain {b} at {r:.3} r"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let grains = deep.iter().flat_map(|&(a, b, _)| [a, b]).collect();
        self.finding(grains, what, ProblemKind::Overlap)
    }
}

/// Elastic energy of the grains pressed into the flat walls.
fn wall_energy(scene: &Scene, g: &Grains) -> f64 {
    let Some(w) = scene.walls else { return 0.0 };
    let mut e = 0.0;
    for i in 0..g.y.len() {
        let (y, r) = (g.y[i], g.radius[i]);
        for d in [w.ylo.map(|lo| r - (y - lo)), w.yhi.map(|hi| r - (hi - y))]
            .into_iter()
            .flatten()
        {
            if d > 0.0 {
                e += 0.5 * w.contact.kn * d * d;
            }
        }
    }
    e
}

/// The thermo block of the log: the first non-finite value.
fn scan_log(engine: Engine, dir: &Path) -> Option<Finding> {
    let log = log_path(engine, dir);
    let text = std::fs::read_to_string(&log).ok()?;
    thermo_rows(&text).into_iter().find_map(|r| {
        let k = r.values.iter().position(|v| !v.is_finite())?;
        Some(Finding {
            step: r.step,
            grains: Vec::new(),
            what: format!(
                "thermo output at step {} ({}, line {}): {} = {}",
                r.step,
                log.display(),
                r.line,
                r.names[k],
                r.values[k]
            ),
            kind: Some(ProblemKind::NonFinite),
        })
    })
}

/// The dump checks of a reference run, one grain frame (with the contact
/// frame of its step) at a time: [`scan`] reads the dumps for it, and the
/// measurement of a statistical run feeds it the frames it reads anyway
/// (`compare::suite`), so that the dumps are parsed once.
pub struct FrameScan<'a> {
    scene: &'a Scene,
    cpath: std::path::PathBuf,
    /// The energy-growth test applies (see [`scan`]).
    check_energy: bool,
    /// (step, total energy) of the last frame.
    energy: Option<(u64, f64)>,
}

impl<'a> FrameScan<'a> {
    /// Checks of the dumps in `dir`; `contacts`: a contact dump exists.
    pub fn new(scene: &'a Scene, dir: &Path, contacts: bool) -> Self {
        // the elastic energy needs the contact frames and the scene's kn
        // being the engine's (gran/hooke/history); kinetic energy alone
        // drops in every collision and comes back, which a growth test
        // would flag
        let check_energy =
            undriven(scene) && contacts && scene.contact.model == ContactModel::LammpsHooke;
        FrameScan {
            scene,
            cpath: dir.join(CONTACT_DUMP),
            check_energy,
            energy: None,
        }
    }

    /// Check grain frame `gf` (read from `gpath`) and, if given, the
    /// contact frame of its step.
    pub fn frame(
        &mut self,
        gpath: &Path,
        gf: &Frame,
        cf: Option<&Frame>,
    ) -> Result<Option<Finding>> {
        let (g, bad) = grain_frame(self.scene, gf, gpath, gf.line)?;
        if bad.is_some() {
            return Ok(bad);
        }
        let mut elastic = wall_energy(self.scene, &g);
        // an ids-only burst frame (`contact_ids.dump`) has no distances:
        // its overlaps are checked at the samples around it, and it is not
        // an energy point
        if cf.is_some_and(Frame::ids_only) {
            return Ok(None);
        }
        if let Some(cf) = cf {
            let (e, bad) = contact_frame(self.scene, &g, cf, &self.cpath, cf.line)?;
            if bad.is_some() {
                return Ok(bad);
            }
            elastic += e;
        }
        let now = g.kinetic + elastic;
        if !self.check_energy {
            return Ok(None);
        }
        if let Some((s0, before)) = self.energy {
            if now > ENERGY_GROWTH_LIMIT * before.max(ENERGY_FLOOR) {
                return Ok(Some(Finding {
                    step: gf.step,
                    grains: Vec::new(),
                    what: format!(
                        "total energy grew from {before:.6e} (step {s0}) to {now:.6e} \
                         (step {}, {}) (more than ×{ENERGY_GROWTH_LIMIT}) between dump \
                         frames although nothing drives the system",
                        gf.step,
                        gpath.display()
                    ),
                    kind: Some(ProblemKind::EnergyGrowth),
                }));
            }
        }
        self.energy = Some((gf.step, now));
        Ok(None)
    }
}

/// Check what a reference run wrote in `dir` (log, grain and contact
/// dumps). `Ok(None)`: nothing the native monitor would have stopped on, at
/// the steps the run wrote. Malformed dumps are an [`Error::Dump`].
pub fn scan(scene: &Scene, engine: Engine, dir: &Path) -> Result<Option<Finding>> {
    let mut found: Vec<Finding> = scan_log(engine, dir).into_iter().collect();
    let gfiles = super::grain_dump_files(dir);
    let cpath = dir.join(CONTACT_DUMP);
    if !gfiles.is_empty() {
        let mut grains = DumpSeries::new(gfiles);
        let mut contacts = if cpath.exists() {
            Some(ContactFrames::open(dir, false)?.peekable())
        } else {
            None
        };
        let mut frames = FrameScan::new(scene, dir, contacts.is_some());
        while let Some(gf) = grains.next() {
            let gf = gf?;
            // the contact frame of this step, if there is one; a frame of
            // an earlier step (no grain frame of its own) is passed over
            let mut cf = None;
            while let Some(c) = contacts
                .as_mut()
                .and_then(|c| c.next_if(|f| f.as_ref().map_or(true, |f| f.step <= gf.step)))
            {
                cf = Some(c?).filter(|c| c.step == gf.step);
            }
            if let Some(b) = frames.frame(grains.path(), &gf, cf.as_ref())? {
                found.push(b);
                break;
            }
        }
    }
    // the earliest; at equal steps a dump finding (it names grains)
    Ok(found
        .into_iter()
        .min_by_key(|f| (f.step, f.grains.is_empty())))
}

/// The error for a failed or finished reference run: `run` is what
/// [`super::run_deck`] returned. A run that stopped with LAMMPS' `Lost atoms`
/// error, or finished with output [`scan`] flags, becomes an
/// [`Error::ReferenceUnstable`] naming the step, the grains and a likely
/// cause; any other failure is returned unchanged.
pub fn check_run<T>(scene: &Scene, engine: Engine, dir: &Path, run: Result<T>) -> Result<T> {
    check_run_with(scene, engine, dir, run, true)
}

/// [`check_run`] without reading the dumps of a run that finished with a
/// clean log: the caller feeds the frames it reads to a [`FrameScan`]
/// (a finding in the log, or a failed run, still reads them here, for the
/// earliest finding).
pub fn check_run_log<T>(scene: &Scene, engine: Engine, dir: &Path, run: Result<T>) -> Result<T> {
    check_run_with(scene, engine, dir, run, false)
}

fn check_run_with<T>(
    scene: &Scene,
    engine: Engine,
    dir: &Path,
    run: Result<T>,
    dumps: bool,
) -> Result<T> {
    match run {
        Ok(v) if !dumps && scan_log(engine, dir).is_none() => Ok(v),
        Ok(v) => match scan(scene, engine, dir)? {
            None => Ok(v),
            Some(f) => Err(f.into_error(engine, dir)),
        },
        Err(Error::EngineFailed {
            binary,
            dir: d,
            status,
            error_line,
            context,
        }) => {
            if !error_line.contains("Lost atoms") {
                return Err(Error::EngineFailed {
                    binary,
                    dir: d,
                    status,
                    error_line,
                    context,
                });
            }
            // NaN before the loss, or a frame that already lacks the grains
            if let Some(mut f) = scan(scene, engine, dir)? {
                f.what = format!("{}; then the engine stopped: {error_line}", f.what);
                return Err(f.into_error(engine, dir));
            }
            let log = log_path(engine, dir);
            let last = std::fs::read_to_string(&log)
                .map(|t| thermo_rows(&t))
                .unwrap_or_default()
                .last()
                .map(|r| r.step);
            let step = last.unwrap_or(0);
            let what = format!(
                "{error_line}: grains left the box after the last complete thermo output \
                 (step {step}, {}) and were dropped by the engine, which stopped at the next \
                 thermo output; no dump frame was written in between to name them",
                log.display()
            );
            Err(Finding {
                step,
                grains: Vec::new(),
                what,
                kind: Some(ProblemKind::LeftBox),
            }
            .into_error(engine, dir))
        }
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::GRAIN_DUMP;

    fn pair_scene(dir: &Path) -> Scene {
        let text = "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[[grains.list]]\nx = 4.5\ny = 5.0\n\
                    [[grains.list]]\nx = 5.6\ny = 5.0\n[[protocol]]\nkind = \"hold\"\n\
                    duration = 0.01\ndump_every = 10\n";
        Scene::from_toml(text, &dir.join("pair.toml")).expect("scene")
    }

    fn frame(step: u64, kind: &str, cols: &str, rows: &[&str]) -> String {
        format!(
            "ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF {kind}\n{}\nITEM: BOX BOUNDS pp ff pp\n\
             0 10\n0 10\n-0.5 0.5\nITEM: {kind} {cols}\n{}",
            rows.len(),
            rows.iter().map(|r| format!("{r}\n")).collect::<String>()
        )
    }

    const G: &str = "id type x y vx vy omegaz radius mass fx fy tqz";
    const C: &str = "id1 id2 dist fn ftx fty ft";

    /// The measurement's one read of the dumps, with a [`FrameScan`] as its
    /// inspector, stops on the finding [`scan`] reports (a deep overlap;
    /// NaN in a grain row, which the inspector sees before a reader would
    /// refuse it, so the report names the grain).
    #[test]
    fn frame_scan_in_the_measurement_reports_what_scan_does() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let sc = pair_scene(tmp.path());
        let g1 = "1 1 4.5 5 0 0 0 0.5 0.785 0 0 0";
        let g2 = "2 1 5.6 5 0 0 0 0.5 0.785 0 0 0";
        let nan2 = "2 1 5.6 5 -nan 0 0 0.5 0.785 0 0 0";
        // at step 0: the inspector sees a frame before the measurement's own
        // rules do (these rows' masses would not pass them)
        let cases = [
            (
                frame(0, "ATOMS", G, &[g1, g2]) + &frame(10, "ATOMS", G, &[g1, g2]),
                frame(0, "ENTRIES", C, &["1 2 0.7 1 0 0 0"]) + &frame(10, "ENTRIES", C, &[]),
            ),
            (
                frame(0, "ATOMS", G, &[g1, nan2]) + &frame(10, "ATOMS", G, &[g1, g2]),
                frame(0, "ENTRIES", C, &[]) + &frame(10, "ENTRIES", C, &[]),
            ),
        ];
        for (g, c) in cases {
            std::fs::write(tmp.path().join(GRAIN_DUMP), g).expect("write");
            std::fs::write(tmp.path().join(CONTACT_DUMP), c).expect("write");
            let expected = scan(&sc, Engine::Lammps, tmp.path())
                .expect("read")
                .expect("found")
                .into_error(Engine::Lammps, tmp.path())
                .to_string();
            let mut frames = FrameScan::new(&sc, tmp.path(), true);
            let mut inspect = |p: &Path, g: &Frame, c: &Frame| match frames.frame(p, g, Some(c))? {
                None => Ok(()),
                Some(f) => Err(f.into_error(Engine::Lammps, tmp.path())),
            };
            let e = crate::measure::files::measure_dir_inspected(
                &sc,
                tmp.path(),
                &[],
                Some(&mut inspect),
            )
            .expect_err("found")
            .to_string();
            assert_eq!(e, expected);
            assert!(
                e.contains("unstable at step 0") && e.contains("grain 2"),
                "{e}"
            );
        }
    }

    /// Scan synthetic dumps (no engine needed): lost grain, deep overlap, NaN.
    #[test]
    fn scan_names_step_grains_and_line() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let sc = pair_scene(tmp.path());
        let g1 = "1 1 4.5 5 0 0 0 0.5 0.785 0 0 0";
        let g2 = "2 1 5.6 5 0 0 0 0.5 0.785 0 0 0";
        let write = |g: String, c: String| {
            std::fs::write(tmp.path().join(GRAIN_DUMP), g).expect("write");
            std::fs::write(tmp.path().join(CONTACT_DUMP), c).expect("write");
        };
        let no_contacts = frame(0, "ENTRIES", C, &[]) + &frame(10, "ENTRIES", C, &[]);
        // clean
        write(
            frame(0, "ATOMS", G, &[g1, g2]) + &frame(10, "ATOMS", G, &[g1, g2]),
            no_contacts.clone(),
        );
        assert_eq!(scan(&sc, Engine::Lammps, tmp.path()).expect("read"), None);
        // grain 2 missing at step 10 (line 12 of the file)
        write(
            frame(0, "ATOMS", G, &[g1, g2]) + &frame(10, "ATOMS", G, &[g1]),
            no_contacts.clone(),
        );
        let f = scan(&sc, Engine::Lammps, tmp.path())
            .expect("read")
            .expect("found");
        assert_eq!((f.step, f.grains.clone()), (10, vec![2]));
        assert!(
            f.what.contains("line 12") && f.what.contains("1 of 2"),
            "{}",
            f.what
        );
        // overlap 0.6 r at step 10
        write(
            frame(0, "ATOMS", G, &[g1, g2]) + &frame(10, "ATOMS", G, &[g1, g2]),
            frame(0, "ENTRIES", C, &[]) + &frame(10, "ENTRIES", C, &["1 2 0.7 1 0 0 0"]),
        );
        let f = scan(&sc, Engine::Lammps, tmp.path())
            .expect("read")
            .expect("found");
        assert_eq!((f.step, f.kind), (10, Some(ProblemKind::Overlap)));
        assert!(
            f.what.contains("grain 1 – grain 2 at 0.600 r"),
            "{}",
            f.what
        );
        // NaN velocity at step 0
        write(
            frame(0, "ATOMS", G, &[g1, "2 1 5.6 5 -nan 0 0 0.5 0.785 0 0 0"]),
            frame(0, "ENTRIES", C, &[]),
        );
        let f = scan(&sc, Engine::Lammps, tmp.path())
            .expect("read")
            .expect("found");
        assert_eq!(
            (f.step, f.grains.clone(), f.kind),
            (0, vec![2], Some(ProblemKind::NonFinite))
        );
        let e = f.into_error(Engine::Lammps, tmp.path()).to_string();
        assert!(
            e.contains("unstable at step 0") && e.contains("likely cause"),
            "{e}"
        );
    }

    #[test]
    fn thermo_rows_read_nan_as_printed() {
        let log = "Step Time KinEng Atoms \n       0            0            0        2 \n\
                   10 0.001 -nan 2\nLoop time of 0.0001 on 1 procs for 50 steps with 2 atoms\n";
        let r = thermo_rows(log);
        assert_eq!(r.len(), 2);
        assert_eq!(r[1].step, 10);
        assert_eq!(r[1].line, 3);
        assert!(r[1].values[2].is_nan());
    }
}
