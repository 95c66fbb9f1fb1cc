//! Trajectory-level agreement of two grain dumps (the deterministic tier):
//! frame by frame and grain by grain (by id); positions modulo the periodic
//! box relative to the mean diameter, velocities relative to the largest
//! speed of the run, spins to speed/radius, forces to the largest force
//! (torques to force × radius).

use std::path::Path;

use crate::dump::reader::{read_all, Frame};
use crate::error::{Error, Result};

/// Scales that make differences relative.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Scales {
    /// Length (mean grain diameter).
    pub length: f64,
    /// Speed.
    pub speed: f64,
    /// Spin (speed / mean radius).
    pub spin: f64,
    /// Force.
    pub force: f64,
}

/// Max relative differences of one frame (or of a whole run).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Diff {
    /// Step of the frame.
    pub step: u64,
    /// Positions (modulo the periodic x length) / length.
    pub pos: f64,
    /// Velocities / speed.
    pub vel: f64,
    /// Spins / spin scale.
    pub spin: f64,
    /// Forces / force scale (and torques / force·radius).
    pub force: f64,
}

impl Diff {
    /// Largest of the kinematic differences (positions, velocities, spins).
    pub fn kinematic(&self) -> f64 {
        self.pos.max(self.vel).max(self.spin)
    }

    /// Component-wise maximum with another.
    pub fn max_with(&mut self, o: &Diff) {
        self.pos = self.pos.max(o.pos);
        self.vel = self.vel.max(o.vel);
        self.spin = self.spin.max(o.spin);
        self.force = self.force.max(o.force);
    }
}

/// Comparison of two grain dumps frame by frame.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Comparison {
    /// Per-frame differences.
    pub frames: Vec<Diff>,
    /// Max over all frames.
    pub max: Diff,
}

impl Comparison {
    /// The comparison of these per-frame differences (`max` their
    /// component-wise maximum).
    pub fn new(frames: Vec<Diff>) -> Self {
        let mut max = Diff::default();
        frames.iter().for_each(|f| max.max_with(f));
        Comparison { frames, max }
    }

    /// Max over frames up to (excluding) the first whose kinematic difference
    /// exceeds `tol`, and the step of that frame.
    pub fn until_divergence(&self, tol: f64) -> (Diff, Option<u64>) {
        let mut m = Diff::default();
        for f in &self.frames {
            if f.kinematic() > tol {
                return (m, Some(f.step));
            }
            m.max_with(f);
        }
        (m, None)
    }
}

fn col(f: &Frame, name: &str, path: &Path) -> Result<usize> {
    f.col(name).ok_or_else(|| Error::Dump {
        file: path.to_path_buf(),
        line: f.line,
        message: format!("no column `{name}` in the frame at step {}", f.step),
    })
}

fn sorted_by_id(f: &Frame, path: &Path) -> Result<Vec<usize>> {
    let id = col(f, "id", path)?;
    let mut idx: Vec<usize> = (0..f.rows).collect();
    idx.sort_by(|&a, &b| f.get(a, id).total_cmp(&f.get(b, id)));
    Ok(idx)
}

/// Scales of a run: the mean diameter, the largest speed and force seen.
pub fn scales(frames: &[Frame], path: &Path) -> Result<Scales> {
    let Some(f0) = frames.first() else {
        return Err(Error::Dump {
            file: path.to_path_buf(),
            line: 0,
            message: "no frames".into(),
        });
    };
    let rc = col(f0, "radius", path)?;
    let rmean = (0..f0.rows).map(|r| f0.get(r, rc)).sum::<f64>() / f0.rows.max(1) as f64;
    let mut vmax: f64 = 0.0;
    let mut fmax: f64 = 0.0;
    for f in frames {
        let (vx, vy) = (col(f, "vx", path)?, col(f, "vy", path)?);
        let (fx, fy) = (col(f, "fx", path)?, col(f, "fy", path)?);
        for r in 0..f.rows {
            vmax = vmax.max(f.get(r, vx).hypot(f.get(r, vy)));
            fmax = fmax.max(f.get(r, fx).hypot(f.get(r, fy)));
        }
    }
    let speed = if vmax > 0.0 { vmax } else { 1.0 };
    Ok(Scales {
        length: 2.0 * rmean,
        speed,
        spin: speed / rmean,
        force: if fmax > 0.0 { fmax } else { 1.0 },
    })
}

/// Compare two grain dumps (same frames, same ids, same masses and radii),
/// x periodic with length `lx`; `forces` also compares forces and torques.
pub fn compare_grains(a: &Path, b: &Path, lx: f64, forces: bool) -> Result<Comparison> {
    let fa = read_all(a)?;
    let fb = read_all(b)?;
    let mismatch = |message: String| Error::Dump {
        file: b.to_path_buf(),
        line: 0,
        message,
    };
    let steps_a: Vec<u64> = fa.iter().map(|f| f.step).collect();
    let steps_b: Vec<u64> = fb.iter().map(|f| f.step).collect();
    if steps_a != steps_b {
        return Err(mismatch(format!(
            "frames at different steps than {} ({} vs {} frames)",
            a.display(),
            steps_b.len(),
            steps_a.len()
        )));
    }
    let s = scales(&fa, a)?;
    let mut out = Vec::with_capacity(fa.len());
    for (x, y) in fa.iter().zip(&fb) {
        if x.rows != y.rows {
            return Err(mismatch(format!("grain count differs at step {}", x.step)));
        }
        let (ia, ib) = (sorted_by_id(x, a)?, sorted_by_id(y, b)?);
        let fx = Columns::of(x, a, forces)?.with_rows(x, ia);
        let fy = Columns::of(y, b, forces)?.with_rows(y, ib);
        out.push(fx.diff(&fy, lx, &s).map_err(mismatch)?);
    }
    Ok(Comparison::new(out))
}

/// The columns of a grain frame that a comparison reads (forces and
/// torque only when compared).
struct Columns {
    id: usize,
    mass: usize,
    radius: usize,
    x: usize,
    y: usize,
    vx: usize,
    vy: usize,
    omega: usize,
    force: Option<(usize, usize, usize)>,
}

/// A frame with its columns and its rows in id order.
struct Sorted<'a> {
    f: &'a Frame,
    c: Columns,
    rows: Vec<usize>,
}

impl Columns {
    fn of(f: &Frame, path: &Path, forces: bool) -> Result<Columns> {
        let c = |n: &str| col(f, n, path);
        Ok(Columns {
            id: c("id")?,
            mass: c("mass")?,
            radius: c("radius")?,
            x: c("x")?,
            y: c("y")?,
            vx: c("vx")?,
            vy: c("vy")?,
            omega: c("omegaz")?,
            force: if forces {
                Some((c("fx")?, c("fy")?, c("tqz")?))
            } else {
                None
            },
        })
    }

    /// Frame `f` read through these columns, its rows in id order `rows`.
    fn with_rows(self, f: &Frame, rows: Vec<usize>) -> Sorted<'_> {
        Sorted { f, c: self, rows }
    }
}

impl Sorted<'_> {
    /// The largest differences between this frame and `o` (the same ids,
    /// masses and radii; x periodic with length `lx`), each relative to
    /// its scale in `s`; the message of a mismatch.
    fn diff(&self, o: &Sorted, lx: f64, s: &Scales) -> std::result::Result<Diff, String> {
        let (x, y, cx, cy) = (self.f, o.f, &self.c, &o.c);
        let mut d = Diff {
            step: x.step,
            ..Default::default()
        };
        for (&ra, &rb) in self.rows.iter().zip(&o.rows) {
            if x.get(ra, cx.id) != y.get(rb, cy.id) {
                return Err(format!(
                    "atom ids differ at step {} (a dump from another scene?)",
                    x.step
                ));
            }
            if x.get(ra, cx.mass) != y.get(rb, cy.mass)
                || x.get(ra, cx.radius) != y.get(rb, cy.radius)
            {
                return Err(format!(
                    "grain {} has a different mass or radius at step {}: not the same initial state",
                    x.get(ra, cx.id),
                    x.step
                ));
            }
            let mut dx = x.get(ra, cx.x) - y.get(rb, cy.x);
            dx -= lx * (dx / lx).round();
            let dy = x.get(ra, cx.y) - y.get(rb, cy.y);
            d.pos = d.pos.max(dx.hypot(dy) / s.length);
            let dvx = x.get(ra, cx.vx) - y.get(rb, cy.vx);
            let dvy = x.get(ra, cx.vy) - y.get(rb, cy.vy);
            d.vel = d.vel.max(dvx.hypot(dvy) / s.speed);
            d.spin = d
                .spin
                .max((x.get(ra, cx.omega) - y.get(rb, cy.omega)).abs() / s.spin);
            if let (Some((afx, afy, at)), Some((bfx, bfy, bt))) = (cx.force, cy.force) {
                let dfx = x.get(ra, afx) - y.get(rb, bfx);
                let dfy = x.get(ra, afy) - y.get(rb, bfy);
                let dt = x.get(ra, at) - y.get(rb, bt);
                d.force = d
                    .force
                    .max(dfx.hypot(dfy) / s.force)
                    .max(dt.abs() / (s.force * 0.5 * s.length));
            }
        }
        Ok(d)
    }
}
