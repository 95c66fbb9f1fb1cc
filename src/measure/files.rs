//! Measurement of a run directory of either engine from its dumps
//! (`grains.dump` + `contacts.dump`, LAMMPS format): frames are paired by
//! time step, turned into [`Snapshot`]s and tagged with the protocol segment
//! that wrote them, by the same rule as the native run loop.

use std::path::Path;

use crate::dump::reader::{ContactFrames, DumpSeries, Frame};
use crate::error::{Error, Result};
use crate::scene::{Scene, SegmentKind};

use super::pipeline::{settings_for, RunMeasure, StopRow};
use super::snapshot::{BoxGeom, ContactRow, GrainRow, Snapshot};

fn column(frame: &Frame, name: &str, file: &Path) -> Result<usize> {
    frame.col(name).ok_or_else(|| Error::Dump {
        file: file.to_path_buf(),
        line: frame.line,
        message: format!(
            "frame at step {} has no column `{name}` (columns: {}); the measurement needs the \
             native column set (docs/reference.md)",
            frame.step,
            frame.columns.join(" ")
        ),
    })
}

/// A snapshot from one per-grain and one per-contact frame of the same step.
/// With `ids_may_do` (a frame the measurement reads only for the contact
/// ages, docs/physics.md §3.1), a contact frame of ids alone is accepted,
/// and its contacts' forces are NaN.
pub fn snapshot(
    grains: &Frame,
    contacts: &Frame,
    periodic_y: bool,
    files: (&Path, &Path),
    ids_may_do: bool,
) -> Result<Snapshot> {
    let c = |n| column(grains, n, files.0);
    let (id, ty, x, y, vx, vy, r, m) = (
        c("id")?,
        c("type")?,
        c("x")?,
        c("y")?,
        c("vx")?,
        c("vy")?,
        c("radius")?,
        c("mass")?,
    );
    // ids are whole numbers: a fractional one (a corrupted column) would
    // truncate onto a valid id
    let whole = |v: f64| v.fract() == 0.0 && v >= 0.0 && v <= u32::MAX as f64;
    if let Some(k) = (0..grains.rows).find(|&k| !whole(grains.get(k, id))) {
        return Err(Error::Dump {
            file: files.0.to_path_buf(),
            line: grains.line,
            message: format!(
                "frame at step {}: atom id {} in row {} is not a whole number (a corrupted dump?)",
                grains.step,
                grains.get(k, id),
                k + 1
            ),
        });
    }
    let mut rows: Vec<GrainRow> = (0..grains.rows)
        .map(|k| GrainRow {
            id: grains.get(k, id) as u32,
            kind: grains.get(k, ty) as u32,
            x: [grains.get(k, x), grains.get(k, y)],
            v: [grains.get(k, vx), grains.get(k, vy)],
            radius: grains.get(k, r),
            mass: grains.get(k, m),
        })
        .collect();
    rows.sort_by_key(|g| g.id);
    if rows.iter().enumerate().any(|(k, g)| g.id as usize != k + 1) {
        return Err(Error::Dump {
            file: files.0.to_path_buf(),
            line: grains.line,
            message: format!(
                "frame at step {}: atom ids are not 1..{} (a dump from another scene?)",
                grains.step, grains.rows
            ),
        });
    }
    let cc = |n| column(contacts, n, files.1);
    let (i1, i2) = (cc("id1")?, cc("id2")?);
    let forces = if ids_may_do && contacts.ids_only() {
        None
    } else {
        Some([cc("fn")?, cc("ftx")?, cc("fty")?])
    };
    // force component `c` (normal, tangential x, y) of row `k`
    let force = |k: usize, c: usize| forces.map_or(f64::NAN, |f| contacts.get(k, f[c]));
    let (age, sliding) = (contacts.col("age"), contacts.col("sliding"));
    let n = rows.len() as u32;
    let mut list = Vec::with_capacity(contacts.rows);
    for k in 0..contacts.rows {
        let (fa, fb) = (contacts.get(k, i1), contacts.get(k, i2));
        let (a, b) = (fa as u32, fb as u32);
        if !whole(fa) || !whole(fb) || a == 0 || b == 0 || a > n || b > n {
            return Err(Error::Dump {
                file: files.1.to_path_buf(),
                line: contacts.line,
                message: format!(
                    "contact frame at step {} names grain ids {fa}, {fb}, not whole numbers in 1..{n} (a dump from another scene?)",
                    contacts.step
                ),
            });
        }
        list.push(ContactRow {
            id1: a,
            id2: b,
            normal: force(k, 0),
            ft: [force(k, 1), force(k, 2)],
            age: age.map(|c| contacts.get(k, c)),
            sliding: sliding.map(|c| contacts.get(k, c) != 0.0),
        });
    }
    Ok(Snapshot {
        step: grains.step,
        geom: BoxGeom {
            lx: grains.bounds[0][1] - grains.bounds[0][0],
            ylo: grains.bounds[1][0],
            yhi: grains.bounds[1][1],
            periodic_y,
        },
        grains: rows,
        contacts: list,
    })
}

/// The recorded segment that wrote the frame at `step`, by the native run
/// loop's rule: a segment writes the steps in (start, end] on its schedule,
/// and its setup step `start` if no earlier segment wrote it.
pub fn segment_of(scene: &Scene, step: u64) -> Option<usize> {
    let mut start = 0u64;
    let mut setup_candidate = None;
    for (k, seg) in scene.segments.iter().enumerate() {
        let end = start + seg.steps;
        if step > start && step <= end && seg.dumps_at(step) {
            return Some(k);
        }
        if step == start && seg.dumps_at(step) && setup_candidate.is_none() {
            setup_candidate = Some(k);
        }
        start = end;
    }
    setup_candidate
}

/// What a grain frame of a run of `scene` must satisfy: its grain count,
/// its box, and per grain a type of the scene, radius and mass of that type,
/// a position inside the box and a speed a contact can resolve. Cheap
/// invariants that catch a dump of another scene and swapped columns.
struct FrameRules<'a> {
    scene: &'a Scene,
    /// Positions may lie this far outside the box: LAMMPS remaps periodic
    /// coordinates only at a rebuild, after moving up to half the skin.
    reach: f64,
    /// |v| · dt below the smallest radius: a grain moving farther in a step
    /// passes through its neighbours (the native run stops long before).
    v_max: f64,
    /// The scene's range of flowing-grain radii (computed once: for listed
    /// grains it is a pass over all of them).
    radii: (f64, f64),
}

/// Relative tolerance of radii, masses and box bounds read back from a dump:
/// both engines write 17 significant digits, so 1e-9 is round-off headroom.
const REL_TOL: f64 = 1e-9;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= REL_TOL * a.abs().max(b.abs()).max(1.0)
}

impl<'a> FrameRules<'a> {
    fn new(scene: &'a Scene) -> Self {
        let radii = scene.radius_range();
        let (rmin, rmax) =
            (scene.plates.iter()).fold(radii, |(lo, hi), p| (lo.min(p.radius), hi.max(p.radius)));
        Self {
            scene,
            reach: scene.skin + 2.0 * rmax,
            v_max: rmin / scene.dt,
            radii,
        }
    }

    /// The radius and mass of a grain of `kind` (1 flowing, 2 + p plate p)
    /// may take: a range of radii for flowing grains, whose mass follows.
    fn type_ok(&self, kind: f64, radius: f64, mass: f64) -> Option<&'static str> {
        let s = self.scene;
        if kind == 1.0 {
            let (lo, hi) = self.radii;
            if !(radius >= lo * (1.0 - REL_TOL) && radius <= hi * (1.0 + REL_TOL)) {
                return Some("radius outside the scene's range of grain radii");
            }
            return (!close(mass, s.grain_mass(radius)))
                .then_some("mass ≠ density · area of its radius");
        }
        let p = kind - 2.0;
        match s
            .plates
            .get(p as usize)
            .filter(|_| p >= 0.0 && p.fract() == 0.0)
        {
            None => Some("type is not one of the scene's (1 flowing, 2… plates)"),
            Some(pl) if !close(radius, pl.radius) => Some("radius ≠ its plate's"),
            Some(pl) if !close(mass, pl.grain_mass) => Some("mass ≠ its plate's grain mass"),
            Some(_) => None,
        }
    }

    /// [`FrameRules::check`] and no overlap beyond the instability limit
    /// (the first frame of a dump: its header, and so a swap of columns,
    /// repeats in every frame).
    fn check_first(&self, f: &Frame, file: &Path) -> Result<()> {
        self.check(f, file)?;
        let col = |n| column(f, n, file);
        let cols = [col("type")?, col("x")?, col("y")?, col("radius")?];
        match deep_overlap(f, cols) {
            None => Ok(()),
            Some((a, b, depth)) => Err(Error::Dump {
                file: file.to_path_buf(),
                line: f.line,
                message: format!(
                    "frame at step {}: rows {} and {} overlap by {depth:.2} of the smaller radius \
                     (more than {}: no run gets there); columns swapped or a dump of another scene?",
                    f.step,
                    a + 1,
                    b + 1,
                    crate::monitor::OVERLAP_LIMIT
                ),
            }),
        }
    }

    fn check(&self, f: &Frame, file: &Path) -> Result<()> {
        let s = self.scene;
        let d = &s.domain;
        let refuse = |message: String| Error::Dump {
            file: file.to_path_buf(),
            line: f.line,
            message: format!("frame at step {}: {message}", f.step),
        };
        if f.rows != s.total_grains() {
            return Err(refuse(format!(
                "{} grains, the scene {} has {} (flowing + plate): a dump of another scene? \
                 measure with the scene that made the run",
                f.rows,
                s.source.display(),
                s.total_grains()
            )));
        }
        let want = [[0.0, d.lx], [d.ylo, d.yhi]];
        for (axis, (got, want)) in f.bounds.iter().zip(want).enumerate() {
            if !close(got[0], want[0]) || !close(got[1], want[1]) {
                return Err(refuse(format!(
                    "box {} ∈ [{}, {}], the scene's is [{}, {}]: a dump of another scene?",
                    ["x", "y"][axis],
                    got[0],
                    got[1],
                    want[0],
                    want[1]
                )));
            }
        }
        let col = |n| column(f, n, file);
        let id = col("id")?;
        let (ty, x, y, vx, vy, r, m) = (
            col("type")?,
            col("x")?,
            col("y")?,
            col("vx")?,
            col("vy")?,
            col("radius")?,
            col("mass")?,
        );
        let (ylo, yhi) = (d.ylo - self.reach, d.yhi + self.reach);
        for k in 0..f.rows {
            let row = |what: &str, detail: String| {
                refuse(format!(
                    "row {} (grain id {}): {what} ({detail}); columns swapped or a dump of another \
                     scene?",
                    k + 1,
                    f.get(k, id)
                ))
            };
            let (px, py) = (f.get(k, x), f.get(k, y));
            if !(px >= -self.reach && px <= d.lx + self.reach && py >= ylo && py <= yhi) {
                return Err(row(
                    "position outside the box",
                    format!("x = {px}, y = {py}"),
                ));
            }
            let speed = f.get(k, vx).hypot(f.get(k, vy));
            if speed.is_nan() || speed > self.v_max {
                return Err(row(
                    "speed above r_min/dt",
                    format!("|v| = {speed:e} > {:e}", self.v_max),
                ));
            }
            let (kind, radius, mass) = (f.get(k, ty), f.get(k, r), f.get(k, m));
            if let Some(what) = self.type_ok(kind, radius, mass) {
                return Err(row(
                    what,
                    format!("type {kind}, radius {radius}, mass {mass}"),
                ));
            }
        }
        Ok(())
    }
}

/// Refuse a run directory without dumps to measure: say that there are
/// none, or that it holds an interrupted run and how to finish it.
pub fn require_dumps(dir: &Path) -> Result<()> {
    let gpath = dir.join("grains.dump");
    if !crate::dump::grain_dump_files(dir).is_empty() {
        return Ok(());
    }
    let how = if crate::checkpoint::path_in(dir).exists() {
        "it holds an interrupted run: continue it with `granflow run SCENE --out DIR --resume`, \
         then measure"
    } else if dir.join("grains.dump.partial").exists() {
        "it holds an interrupted run without checkpoint: keep its complete frames with \
         `granflow salvage DIR`, then measure"
    } else if !dir.is_dir() {
        "no such run directory: give the --out directory of `granflow run` or `granflow deck --run`"
    } else {
        "no dumps here: `granflow run SCENE --out DIR` or `granflow deck SCENE --out DIR --run` \
         writes them"
    };
    Err(Error::io(gpath, std::io::Error::other(how)))
}

/// Refuse a scene that differs from the one the run directory recorded
/// (`scene.toml`, written by `run` and `deck`) or from its executed
/// protocol (`protocol.json`, written by `run`); each compared in its
/// serialized form, the scene without its name and source.
pub fn check_recorded(scene: &Scene, dir: &Path) -> Result<()> {
    let recorded_path = dir.join("scene.toml");
    if recorded_path.exists() && scene.source != recorded_path {
        let recorded = Scene::load(&recorded_path)?;
        let fields = |s: &Scene| {
            let mut v = serde_json::to_value(s).unwrap_or_default();
            if let Some(m) = v.as_object_mut() {
                m.remove("source");
                m.remove("name");
            }
            v
        };
        let (a, b) = (fields(scene), fields(&recorded));
        if a != b {
            let differ: Vec<&str> = a
                .as_object()
                .map(|m| {
                    m.iter()
                        .filter(|(k, v)| b.get(k.as_str()) != Some(v))
                        .map(|(k, _)| k.as_str())
                        .collect()
                })
                .unwrap_or_default();
            return Err(Error::SceneInvalid {
                file: scene.source.clone(),
                field: differ.join(", "),
                message: format!(
                    "differs from the scene the run recorded ({}); measure with that scene \
                     (omit --scene) or rerun with this one",
                    recorded_path.display()
                ),
            });
        }
    }
    let protocol_path = dir.join("protocol.json");
    let Ok(text) = std::fs::read_to_string(&protocol_path) else {
        return Ok(());
    };
    let records: Vec<serde_json::Value> = serde_json::from_str(&text).map_err(|e| {
        Error::io(
            &protocol_path,
            std::io::Error::other(format!("not a protocol record: {e}")),
        )
    })?;
    for (k, r) in records.iter().enumerate() {
        let want = scene
            .segments
            .get(k)
            .and_then(|s| serde_json::to_value(s).ok());
        let same = want
            .as_ref()
            .and_then(|w| w.as_object())
            .is_some_and(|w| w.iter().all(|(key, v)| r.get(key) == Some(v)));
        if !same {
            return Err(Error::SceneInvalid {
                file: scene.source.clone(),
                field: "protocol".into(),
                message: format!(
                    "segment {k} differs from the one the run executed ({}): {}; measure with the \
                     scene that made the run",
                    protocol_path.display(),
                    serde_json::to_string(r).unwrap_or_default()
                ),
            });
        }
    }
    Ok(())
}

/// The first pair of grains (one of them flowing) that overlaps by more
/// than the instability limit ([`crate::monitor::OVERLAP_LIMIT`] of the
/// smaller radius), found on a grid of cells 2 r_max wide; it stops at the
/// first such pair, so a frame whose positions were swapped with velocities
/// (all grains near one point) costs one row. Both engines stop a run (or
/// refuse its output) before a real frame gets there.
fn deep_overlap(f: &Frame, cols: [usize; 4]) -> Option<(usize, usize, f64)> {
    let [ty, x, y, r] = cols;
    let rmax = (0..f.rows).map(|k| f.get(k, r)).fold(0.0, f64::max);
    if rmax <= 0.0 || !rmax.is_finite() {
        return None;
    }
    let cell = 2.0 * rmax;
    let key = |k: usize| {
        (
            (f.get(k, x) / cell).floor() as i64,
            (f.get(k, y) / cell).floor() as i64,
        )
    };
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    let lim = crate::monitor::OVERLAP_LIMIT;
    for k in 0..f.rows {
        let (cx, cy) = key(k);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &j in grid
                    .get(&(cx + dx, cy + dy))
                    .map_or(&[][..], |v| v.as_slice())
                {
                    if f.get(k, ty) != 1.0 && f.get(j, ty) != 1.0 {
                        continue; // plate grains are glued, and may overlap
                    }
                    let d = (f.get(k, x) - f.get(j, x)).hypot(f.get(k, y) - f.get(j, y));
                    let (rk, rj) = (f.get(k, r), f.get(j, r));
                    if rk + rj - d > lim * rk.min(rj) {
                        return Some((j, k, (rk + rj - d) / rk.min(rj)));
                    }
                }
            }
        }
        grid.entry((cx, cy)).or_default().push(k);
    }
    None
}

/// The error for a grain and a contact dump of different lengths: it names
/// the dump that ends first (`short`), after `paired` frames (the last at
/// `last`), and the frame of `long` that has no partner.
fn unpaired(short: &Path, long: &Path, extra: &Frame, paired: usize, last: Option<u64>) -> Error {
    let after = match last {
        Some(step) => format!("after {paired} frames (the last at step {step})"),
        None => "before its first frame".into(),
    };
    let at = match extra.line {
        0 => String::new(),
        line => format!(", line {line}"),
    };
    Error::Dump {
        file: short.to_path_buf(),
        line: 0,
        message: format!(
            "ends {after}, but {} has a frame at step {}{at}: the two dumps are of different \
             lengths (a truncated or killed run: a native one keeps its whole frames with \
             `granflow salvage DIR`; otherwise rerun it)",
            long.display(),
            extra.step
        ),
    }
}

/// Measure a run directory of either engine, stop by stop.
pub fn measure_dir(scene: &Scene, dir: &Path) -> Result<Vec<StopRow>> {
    Ok(measure_dir_fractions(scene, dir, &[])?.0)
}

/// [`measure_dir`], also on the first `fractions` of each stop's frames.
pub fn measure_dir_fractions(
    scene: &Scene,
    dir: &Path,
    fractions: &[f64],
) -> Result<(Vec<StopRow>, Vec<Vec<StopRow>>)> {
    measure_dir_inspected(scene, dir, fractions, None)
}

/// A check of each (grain, contact) frame pair before it is measured.
pub type Inspect<'a> = &'a mut dyn FnMut(&Path, &Frame, &Frame) -> Result<()>;

/// [`measure_dir_fractions`] with `inspect` called on every frame pair
/// first (the output check of a reference run, `reference::check::FrameScan`:
/// one parse of the dumps for both). With an inspector the readers accept
/// non-finite values, which it is there to report with the grains they
/// belong to; without one they refuse them.
pub fn measure_dir_inspected(
    scene: &Scene,
    dir: &Path,
    fractions: &[f64],
    mut inspect: Option<Inspect>,
) -> Result<(Vec<StopRow>, Vec<Vec<StopRow>>)> {
    require_dumps(dir)?;
    let series = DumpSeries::new(crate::dump::grain_dump_files(dir));
    // with an inspector the readers accept non-finite values (see above)
    let mut contacts = ContactFrames::open(dir, inspect.is_none())?;
    let mut grains = match inspect {
        Some(_) => series,
        None => series.finite_only(),
    };
    let mut meas = RunMeasure::new(scene, settings_for(scene)).with_fractions(fractions);
    let rules = FrameRules::new(scene);
    let (mut frames, mut measured) = (0usize, 0usize);
    let mut last_step = None;
    loop {
        let (g, c) = (grains.next(), contacts.next());
        let (g, c) = match (g, c) {
            (None, None) => break,
            (Some(g), Some(c)) => (g?, c?),
            (Some(g), None) => {
                return Err(unpaired(
                    contacts.path(),
                    grains.path(),
                    &g?,
                    frames,
                    last_step,
                ))
            }
            (None, Some(c)) => {
                return Err(unpaired(
                    grains.path(),
                    contacts.path(),
                    &c?,
                    frames,
                    last_step,
                ))
            }
        };
        last_step = Some(g.step);
        let cpath = contacts.path().to_path_buf();
        if g.step != c.step {
            return Err(Error::Dump {
                file: cpath.clone(),
                line: c.line,
                message: format!(
                    "frame steps differ: grains {} vs contacts {}",
                    g.step, c.step
                ),
            });
        }
        let gpath = grains.path().to_path_buf();
        if let Some(f) = inspect.as_mut() {
            f(&gpath, &g, &c)?;
        }
        if frames == 0 {
            rules.check_first(&g, &gpath)?;
        } else {
            rules.check(&g, &gpath)?;
        }
        if g.step > scene.total_steps() {
            return Err(Error::Dump {
                file: gpath.clone(),
                line: g.line,
                message: format!(
                    "frame at step {} is past the end of the scene's protocol ({} steps): the \
                     run followed another protocol; measure with the scene that made it",
                    g.step,
                    scene.total_steps()
                ),
            });
        }
        frames += 1;
        if let Some(seg) = segment_of(scene, g.step) {
            // a burst frame that is no sample may hold only the contact ids
            let ids_only = !scene.segments[seg].samples_at(g.step);
            let snap = snapshot(&g, &c, scene.domain.periodic_y, (&gpath, &cpath), ids_only)?;
            meas.push(seg, &snap);
            measured += 1;
        }
    }
    if frames > 0
        && measured == 0
        && scene
            .segments
            .iter()
            .any(|s| s.kind == SegmentKind::Record && s.dump_every > 0)
    {
        return Err(Error::Dump {
            file: grains.path().to_path_buf(),
            line: 0,
            message: format!(
                "none of its {frames} frames falls on a recorded stop of the scene {}: the run \
                 stopped before its first stop (--steps?) or followed another protocol; measure \
                 with the scene that made it",
                scene.source.display()
            ),
        });
    }
    Ok(meas.finish_all())
}
