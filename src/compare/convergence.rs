//! Error against time step on the deterministic scenes: the final state of a
//! scene run at several dt against a run at a much smaller dt (the
//! integrator's own error; LAMMPS at equal dt is the deterministic tier).

use std::path::Path;

use crate::dump::writer::write_atomic;
use crate::engine::System;
use crate::error::{Error, Result};
use crate::scene::Scene;

/// Time steps of the sweep (the default dt and three halvings).
pub const DTS: [f64; 4] = [1e-4, 5e-5, 2.5e-5, 1.25e-5];
/// Reference time step.
pub const DT_REF: f64 = 2.5e-7;

/// One row: dt, max position error, max velocity error at the end of the protocol.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct DtRow {
    /// Time step.
    pub dt: f64,
    /// Max |Δx| over grains (modulo the periodic box).
    pub err_x: f64,
    /// Max |Δv| over grains.
    pub err_v: f64,
}

fn at_dt(scene: &Path, dt: f64, dir: &Path) -> Result<Scene> {
    let parent = std::fs::canonicalize(scene).map_err(|e| Error::io(scene, e))?;
    let p = dir.join(format!("dt-{dt:e}.toml"));
    write_atomic(
        &p,
        format!(
            "extends = {:?}\ndt = {dt:e}\nallow_large_dt = true\n",
            parent.display().to_string()
        )
        .as_bytes(),
    )?;
    Scene::load(&p)
}

/// Positions, velocities and time at the end of a run.
type FinalState = (Vec<[f64; 2]>, Vec<[f64; 2]>, f64);

/// Positions, velocities and time at the end of the protocol.
fn final_state(sc: &Scene) -> Result<FinalState> {
    let mut sys = System::new(sc)?;
    for seg in &sc.segments {
        sys.setup(seg.delta);
        for _ in 0..seg.steps {
            sys.step();
        }
    }
    let g = &sys.grains;
    Ok((
        g.x.iter().map(|v| [v.x, v.y]).collect(),
        g.v.iter().map(|v| [v.x, v.y]).collect(),
        sys.time(),
    ))
}

fn max_diff(a: &[[f64; 2]], b: &[[f64; 2]], lx: f64) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            let mut dx = p[0] - q[0];
            if lx.is_finite() {
                dx -= lx * (dx / lx).round();
            }
            let dy = p[1] - q[1];
            (dx * dx + dy * dy).sqrt()
        })
        .fold(0.0, f64::max)
}

/// Run `scene` at every dt of [`DTS`] and at [`DT_REF`] (scene variants are
/// written into `dir`), returning the errors of the final state. The runs
/// are independent and run in parallel (rayon); an error is the first in
/// the order DT_REF, DTS.
pub fn dt_sweep(scene: &Path, dir: &Path) -> Result<Vec<DtRow>> {
    use rayon::prelude::*;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let dts: Vec<f64> = std::iter::once(DT_REF).chain(DTS).collect();
    let runs: Vec<Result<(Scene, FinalState)>> = dts
        .par_iter()
        .map(|&dt| {
            let sc = at_dt(scene, dt, dir)?;
            let state = final_state(&sc)?;
            Ok((sc, state))
        })
        .collect();
    let mut runs = runs.into_iter();
    let (reference, (xr, vr, tr)) = runs.next().expect("the reference run")?;
    let lx = reference.domain.lx;
    let mut rows = Vec::new();
    for (dt, run) in DTS.into_iter().zip(runs) {
        let (_, (x, v, t)) = run?;
        if (t - tr).abs() > 1e-9 {
            return Err(Error::SceneInvalid {
                file: scene.to_path_buf(),
                field: "protocol".into(),
                message: format!("the protocol ends at {t} with dt = {dt} but at {tr} with dt = {DT_REF}: durations must be multiples of every dt of the sweep"),
            });
        }
        rows.push(DtRow {
            dt,
            err_x: max_diff(&x, &xr, lx),
            err_v: max_diff(&v, &vr, f64::INFINITY),
        });
    }
    Ok(rows)
}

/// Least-squares slope of log error against log dt (the observed order).
pub fn fitted_order(rows: &[DtRow], velocity: bool) -> f64 {
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.dt.ln(), if velocity { r.err_v } else { r.err_x }.ln()))
        .collect();
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
        / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>()
}
