//! The OP relaxation runs (the Letter's small perturbations in the hysteretic
//! region, docs/physics.md §4.3): after each step in δ, ρ(t) is fitted
//! as ρ∞ + (ρ0 − ρ∞) e^{−t/τ} (measure::fit::fit_relaxation) for every run,
//! and the relaxation times of a step are pooled over seeds; the pooled τ
//! is compared between engines and with the theory's linear relaxation time
//! 1/|∂F/∂ρ| on the branch the step ends on.

use super::ensemble::{ensemble, EnsembleEstimate};
use super::suite::RunRecord;
use crate::measure::fit::{fit_relaxation, Fit, Point};
use crate::measure::pipeline::StopRow;
use crate::measure::stats::Estimate;

/// Smallest change of ρ across a step for which τ is fitted: twice the
/// mean error of one ρ(t) window measured on the quick relaxation runs
/// (0.02–0.03 on fluid stops, seed 1 of both engines); below it the decay
/// is lost in the window noise and τ is undetermined.
pub const MIN_CHANGE: f64 = 0.06;

/// Absolute floor of the engine check on τ: the ρ(t) windows are 0.25 τ
/// wide, so relaxation times closer than one window cannot be told apart.
pub const TAU_FLOOR: f64 = 0.25;

/// One step of a relaxation run, over the runs of one engine.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RelaxStep {
    /// Segment of the stop after the step.
    pub segment: usize,
    /// δ before the step.
    pub delta_from: f64,
    /// δ after the step.
    pub delta_to: f64,
    /// ρ of the stop before the step (ensemble).
    pub rho_before: Option<EnsembleEstimate>,
    /// ρ of the stop after the step (ensemble).
    pub rho_after: Option<EnsembleEstimate>,
    /// The fit of each run (None: no measurable change or no convergence).
    pub fits: Vec<Option<Fit>>,
    /// τ pooled over the runs with a fit.
    pub tau: Option<EnsembleEstimate>,
}

impl RelaxStep {
    /// (runs whose fit gave a finite τ, runs): the runs behind [`Self::tau`].
    pub fn fitted(&self) -> (usize, usize) {
        let k = self.fits.iter().flatten();
        (
            k.filter(|f| f.params[2].mean.is_finite()).count(),
            self.fits.len(),
        )
    }
}

/// The ρ(t) windows of a stop as fit points.
pub fn rho_t_points(stop: &StopRow) -> Vec<Point> {
    stop.result
        .rho_t
        .iter()
        .map(|w| Point {
            x: Estimate {
                mean: w.t,
                err: 0.0,
            },
            y: Estimate {
                mean: w.rho,
                err: w.err,
            },
        })
        .filter(|p| p.x.mean.is_finite() && p.y.mean.is_finite())
        .collect()
}

/// Every step of the runs (stops after the first), with fits per run.
pub fn relax_steps(records: &[&RunRecord]) -> Vec<RelaxStep> {
    let Some(first) = records.first() else {
        return Vec::new();
    };
    (1..first.stops.len())
        .map(|k| {
            let prev = &first.stops[k - 1];
            let cur = &first.stops[k];
            let pick = |j: usize| -> Vec<&StopRow> {
                records.iter().filter_map(|r| r.stops.get(j)).collect()
            };
            let ens =
                |j: usize| ensemble(&pick(j).iter().map(|s| s.result.rho).collect::<Vec<_>>());
            let fits: Vec<Option<Fit>> = pick(k)
                .iter()
                .map(|s| fit_relaxation(&rho_t_points(s), MIN_CHANGE))
                .collect();
            let taus: Vec<Estimate> = fits.iter().flatten().map(|f| f.params[2]).collect();
            RelaxStep {
                segment: cur.segment,
                delta_from: prev.delta_set,
                delta_to: cur.delta_set,
                rho_before: ens(k - 1),
                rho_after: ens(k),
                fits,
                tau: ensemble(&taus),
            }
        })
        .collect()
}

/// All fitted τ of the runs pooled (the headline relaxation time).
pub fn pooled_tau(steps: &[RelaxStep]) -> Option<EnsembleEstimate> {
    let taus: Vec<Estimate> = steps
        .iter()
        .flat_map(|s| s.fits.iter().flatten().map(|f| f.params[2]))
        .collect();
    ensemble(&taus)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::stop::{RhoWindow, StopResult};

    /// A record whose stops relax exponentially from the previous stop's ρ
    /// to their own with time constant `tau`, with deterministic ±0.01 noise.
    fn record(seed: u64, levels: &[(f64, f64)], tau: f64) -> RunRecord {
        let mut prev = levels[0].1;
        let stops = levels
            .iter()
            .enumerate()
            .map(|(k, &(delta, rho))| {
                let windows: Vec<RhoWindow> = (0..40)
                    .map(|w| {
                        let t = 0.125 + 0.25 * w as f64;
                        let noise = if (w + seed as usize).is_multiple_of(2) {
                            0.01
                        } else {
                            -0.01
                        };
                        RhoWindow {
                            t,
                            rho: rho + (prev - rho) * (-t / tau).exp() + noise,
                            err: 0.01,
                        }
                    })
                    .collect();
                prev = rho;
                StopRow {
                    segment: k + 2,
                    stage: 0,
                    stop: Some(k),
                    delta_set: delta,
                    result: StopResult {
                        rho: Estimate {
                            mean: rho,
                            err: 0.01,
                        },
                        rho_t: windows,
                        ..StopResult::blank()
                    },
                }
            })
            .collect();
        RunRecord {
            scene: "synthetic".into(),
            engine: "native".into(),
            seed,
            wall_s: 1.0,
            stops,
            partial: Vec::new(),
            ranks: None,
        }
    }

    #[test]
    fn steps_recover_the_relaxation_time_and_skip_unchanged_stops() {
        // 0.28 → 0.32 (ρ 0.5 → 0.3), 0.32 → 0.28 (back to 0.5), a step with no change
        let levels = [(0.28, 0.5), (0.32, 0.3), (0.28, 0.5), (0.28, 0.5)];
        let runs: Vec<RunRecord> = (1..=3).map(|s| record(s, &levels, 1.5)).collect();
        let refs: Vec<&RunRecord> = runs.iter().collect();
        let steps = relax_steps(&refs);
        assert_eq!(steps.len(), 3);
        assert_eq!((steps[0].delta_from, steps[0].delta_to), (0.28, 0.32));
        assert_eq!(steps[0].segment, 3);
        for s in &steps[..2] {
            let tau = s.tau.expect("fitted");
            assert_eq!(tau.n, 3);
            // noise of ±0.01 on a change of 0.2: τ within 5% and within 4 errors
            assert!((tau.mean - 1.5).abs() < 0.075, "τ = {tau:?}");
            assert!((tau.mean - 1.5).abs() < 4.0 * tau.err, "τ = {tau:?}");
        }
        // the last step changes nothing: no fit, no τ
        assert!(steps[2].tau.is_none());
        assert!(steps[2].fits.iter().all(|f| f.is_none()));
        let pooled = pooled_tau(&steps).expect("pooled");
        assert_eq!(pooled.n, 6);
        assert!((pooled.mean - 1.5).abs() < 0.075);
    }
}
