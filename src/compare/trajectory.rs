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
    let mut max = Diff::default();
    for (x, y) in fa.iter().zip(&fb) {
        if x.rows != y.rows {
            return Err(mismatch(format!("grain count differs at step {}", x.step)));
        }
        let (ia, ib) = (sorted_by_id(x, a)?, sorted_by_id(y, b)?);
        let cx = |n: &str| col(x, n, a);
        let cy = |n: &str| col(y, n, b);
        let (xid, xm, xr, xx, xy, xvx, xvy, xw) = (
            cx("id")?,
            cx("mass")?,
            cx("radius")?,
            cx("x")?,
            cx("y")?,
            cx("vx")?,
            cx("vy")?,
            cx("omegaz")?,
        );
        let (yid, ym, yr, yx, yy, yvx, yvy, yw) = (
            cy("id")?,
            cy("mass")?,
            cy("radius")?,
            cy("x")?,
            cy("y")?,
            cy("vx")?,
            cy("vy")?,
            cy("omegaz")?,
        );
        let fcols = if forces {
            Some((
                (cx("fx")?, cx("fy")?, cx("tqz")?),
                (cy("fx")?, cy("fy")?, cy("tqz")?),
            ))
        } else {
            None
        };
        let mut d = Diff {
            step: x.step,
            ..Default::default()
        };
        for (&ra, &rb) in ia.iter().zip(&ib) {
            if x.get(ra, xid) != y.get(rb, yid) {
                return Err(mismatch(format!(
                    "atom ids differ at step {} (a dump from another scene?)",
                    x.step
                )));
            }
            if x.get(ra, xm) != y.get(rb, ym) || x.get(ra, xr) != y.get(rb, yr) {
                return Err(mismatch(format!(
                    "grain {} has a different mass or radius at step {}: not the same initial state",
                    x.get(ra, xid),
                    x.step
                )));
            }
            let mut dx = x.get(ra, xx) - y.get(rb, yx);
            dx -= lx * (dx / lx).round();
            let dy = x.get(ra, xy) - y.get(rb, yy);
            d.pos = d.pos.max(dx.hypot(dy) / s.length);
            let dvx = x.get(ra, xvx) - y.get(rb, yvx);
            let dvy = x.get(ra, xvy) - y.get(rb, yvy);
            d.vel = d.vel.max(dvx.hypot(dvy) / s.speed);
            d.spin = d.spin.max((x.get(ra, xw) - y.get(rb, yw)).abs() / s.spin);
            if let Some(((afx, afy, at), (bfx, bfy, bt))) = fcols {
                let dfx = x.get(ra, afx) - y.get(rb, bfx);
                let dfy = x.get(ra, afy) - y.get(rb, bfy);
                let dt = x.get(ra, at) - y.get(rb, bt);
                d.force = d
                    .force
                    .max(dfx.hypot(dfy) / s.force)
                    .max(dt.abs() / (s.force * 0.5 * s.length));
            }
        }
        max.max_with(&d);
        out.push(d);
    }
    Ok(Comparison { frames: out, max })
}
