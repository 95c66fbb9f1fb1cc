//! Measurement of a run directory of either engine from its dumps
//! (`grains.dump` + `contacts.dump`, LAMMPS format): frames are paired by
//! time step, turned into [`Snapshot`]s and tagged with the protocol segment
//! that wrote them, by the same rule as the native run loop.

use std::path::Path;

use crate::dump::reader::{DumpReader, Frame};
use crate::error::{Error, Result};
use crate::scene::Scene;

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
pub fn snapshot(
    grains: &Frame,
    contacts: &Frame,
    periodic_y: bool,
    files: (&Path, &Path),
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
    let (i1, i2, fnn, ftx, fty) = (cc("id1")?, cc("id2")?, cc("fn")?, cc("ftx")?, cc("fty")?);
    let (age, sliding) = (contacts.col("age"), contacts.col("sliding"));
    let n = rows.len() as u32;
    let mut list = Vec::with_capacity(contacts.rows);
    for k in 0..contacts.rows {
        let (a, b) = (contacts.get(k, i1) as u32, contacts.get(k, i2) as u32);
        if a == 0 || b == 0 || a > n || b > n {
            return Err(Error::Dump {
                file: files.1.to_path_buf(),
                line: contacts.line,
                message: format!(
                    "contact frame at step {} names grain ids {a}, {b} outside 1..{n} (a dump from another scene?)",
                    contacts.step
                ),
            });
        }
        list.push(ContactRow {
            id1: a,
            id2: b,
            normal: contacts.get(k, fnn),
            ft: [contacts.get(k, ftx), contacts.get(k, fty)],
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
    let gpath = dir.join("grains.dump");
    let cpath = dir.join("contacts.dump");
    let mut grains = DumpReader::open(&gpath)?;
    let mut contacts = DumpReader::open(&cpath)?;
    let mut meas = RunMeasure::new(scene, settings_for(scene)).with_fractions(fractions);
    loop {
        let (g, c) = (grains.next(), contacts.next());
        let (g, c) = match (g, c) {
            (None, None) => break,
            (Some(g), Some(c)) => (g?, c?),
            (Some(_), None) | (None, Some(_)) => {
                return Err(Error::Dump {
                    file: cpath.clone(),
                    line: 0,
                    message: "grains.dump and contacts.dump hold different numbers of frames (a truncated run?)".into(),
                })
            }
        };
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
        if let Some(seg) = segment_of(scene, g.step) {
            let snap = snapshot(&g, &c, scene.domain.periodic_y, (&gpath, &cpath))?;
            meas.push(seg, &snap);
        }
    }
    Ok(meas.finish_all())
}
