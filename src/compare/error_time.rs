//! Error against run time: how the statistical error of the headline stop
//! quantities falls with averaging time. Each stop is also measured on the
//! first [`FRACTIONS`] of its record window (the run record's `partial`
//! stops); at each fraction, over the flowing stops (native ensemble ρ <
//! 0.9 over the full window), the mean of: one run's block error (each
//! engine), the native seed-to-seed spread, the native bias (|ensemble mean
//! at the fraction − at the full window|) and the engine difference of the
//! ensemble means. Wall seconds are one run's wall time × the fraction (the
//! settle phases scale with it).
//!
//! Computes numbers only; the report formats and plots them.

use super::ensemble::ensemble;
use super::quantity::StopQuantity;
use super::suite::{RunRecord, FRACTIONS};
use crate::measure::stats::Estimate;
use crate::scene::{Scene, SegmentKind};

/// The quantities of the error-against-time table.
pub const QUANTITIES: [StopQuantity; 4] = [
    StopQuantity::Rho,
    StopQuantity::Delta,
    StopQuantity::GammaDot,
    StopQuantity::Q,
];

/// A stop counts as flowing below this native ensemble ρ.
pub const FLOWING_RHO: f64 = 0.9;

/// One (scene, quantity, fraction) row; NaN where no stop qualified.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorTimeRow {
    /// Scene name.
    pub scene: String,
    /// Quantity.
    pub quantity: StopQuantity,
    /// Fraction of the record window.
    pub fraction: f64,
    /// Averaging time per stop (τ): the record window × the fraction.
    pub averaging_tau: Option<f64>,
    /// Mean block error of one native run.
    pub block_native: f64,
    /// Mean block error of one reference run.
    pub block_reference: f64,
    /// Native seed-to-seed spread.
    pub spread_native: f64,
    /// Native bias against the full window.
    pub bias_native: f64,
    /// |native − reference| of the ensemble means.
    pub engine_diff: f64,
    /// Native wall seconds of one run at this fraction.
    pub native_wall_s: f64,
    /// Reference wall seconds of one run at this fraction.
    pub reference_wall_s: f64,
}

/// The record window of one stop of a scene, in τ (its first record segment).
pub fn record_window(scene: &Scene) -> Option<f64> {
    scene
        .segments
        .iter()
        .find(|g| g.kind == SegmentKind::Record)
        .map(|g| g.steps as f64 * scene.dt)
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Quantity `q` of stop `segment` of each record: from the partial window
/// `part` (index into [`FRACTIONS`]) or, with `None`, the full window.
fn at(recs: &[RunRecord], part: Option<usize>, segment: usize, q: StopQuantity) -> Vec<Estimate> {
    recs.iter()
        .filter_map(|r| {
            let list = match part {
                Some(k) => r.partial.get(k)?,
                None => &r.stops,
            };
            list.iter()
                .find(|s| s.segment == segment)
                .map(|s| q.of(&s.result))
        })
        .collect()
}

/// Per-stop terms at one fraction, summed into the row's means.
#[derive(Default)]
struct Terms {
    block_native: Vec<f64>,
    block_reference: Vec<f64>,
    spread: Vec<f64>,
    bias: Vec<f64>,
    diff: Vec<f64>,
}

fn terms(native: &[RunRecord], reference: &[RunRecord], q: StopQuantity, k: usize) -> Terms {
    let segments: Vec<usize> = native
        .first()
        .map_or(Vec::new(), |r| r.stops.iter().map(|s| s.segment).collect());
    let mut t = Terms::default();
    for seg in segments {
        let Some(flow) = ensemble(&at(native, None, seg, StopQuantity::Rho)) else {
            continue;
        };
        if flow.mean >= FLOWING_RHO {
            continue;
        }
        let (Some(a), Some(full), Some(b)) = (
            ensemble(&at(native, Some(k), seg, q)),
            ensemble(&at(native, None, seg, q)),
            ensemble(&at(reference, Some(k), seg, q)),
        ) else {
            continue;
        };
        t.block_native.push(a.block_err);
        t.block_reference.push(b.block_err);
        t.spread.push(a.spread);
        t.bias.push((a.mean - full.mean).abs());
        t.diff.push((a.mean - b.mean).abs());
    }
    t
}

/// The rows of one ramp scene: every quantity of [`QUANTITIES`] at every
/// fraction of [`FRACTIONS`].
pub fn rows(
    scene: &str,
    record_tau: Option<f64>,
    native: &[RunRecord],
    reference: &[RunRecord],
) -> Vec<ErrorTimeRow> {
    let wall = |recs: &[RunRecord]| mean(&recs.iter().map(|r| r.wall_s).collect::<Vec<_>>());
    let mut out = Vec::new();
    for q in QUANTITIES {
        for (k, &fraction) in FRACTIONS.iter().enumerate() {
            let t = terms(native, reference, q, k);
            out.push(ErrorTimeRow {
                scene: scene.into(),
                quantity: q,
                fraction,
                averaging_tau: record_tau.map(|t| t * fraction),
                block_native: mean(&t.block_native),
                block_reference: mean(&t.block_reference),
                spread_native: mean(&t.spread),
                bias_native: mean(&t.bias),
                engine_diff: mean(&t.diff),
                native_wall_s: wall(native) * fraction,
                reference_wall_s: wall(reference) * fraction,
            });
        }
    }
    out
}
