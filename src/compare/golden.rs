//! Golden files: small, diffable reference results in `golden/` (run
//! records of the quick tier per scene, engine and seed; LAMMPS trajectory
//! dumps of the deterministic scenes), compared with fresh runs.
//!
//! The native engine is deterministic (same scene, seed and binary → the
//! same bits, any thread count; only +, −, ×, ÷ and √ enter a trajectory), so
//! a fresh native run must reproduce its golden record to round-off: the
//! tolerance is 1e-9 relative (a different compiler or CPU may reorder a
//! floating-point sum; anything larger is a change of the physics or the
//! measurement and must be blessed on purpose).

use super::quantity::{StopQuantity, STOP_QUANTITIES};
use super::suite::RunRecord;

/// Relative tolerance of a fresh native run against its golden record.
pub const NATIVE_REL_TOL: f64 = 1e-9;

/// Differences between a fresh record and a golden one, as readable lines
/// (empty: they agree). Means and errors of every stop quantity are compared.
pub fn diff_records(fresh: &RunRecord, golden: &RunRecord, rel_tol: f64) -> Vec<String> {
    let mut out = Vec::new();
    if fresh.stops.len() != golden.stops.len() {
        out.push(format!(
            "{} {} seed {}: {} stops, golden has {}",
            fresh.scene,
            fresh.engine,
            fresh.seed,
            fresh.stops.len(),
            golden.stops.len()
        ));
        return out;
    }
    for (a, b) in fresh.stops.iter().zip(&golden.stops) {
        let seg = a.segment;
        let extra = [StopQuantity::QX, StopQuantity::QY, StopQuantity::Height];
        for q in STOP_QUANTITIES.iter().chain(&extra) {
            let (x, y) = (q.of(&a.result), q.of(&b.result));
            for (what, u, v) in [("mean", x.mean, y.mean), ("err", x.err, y.err)] {
                let same = (u.is_nan() && v.is_nan())
                    || (u - v).abs() <= rel_tol * u.abs().max(v.abs()).max(1e-300);
                if !same {
                    out.push(format!(
                        "{} {} seed {} stop {seg}: {q}.{what} = {u} (golden {v}, Δ = {:+.3e})",
                        fresh.scene,
                        fresh.engine,
                        fresh.seed,
                        u - v
                    ));
                }
            }
        }
    }
    out
}
