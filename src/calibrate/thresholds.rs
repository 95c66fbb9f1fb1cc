//! The ramps' jump points beside the calibrated F's stability limits
//! (docs/calibration.md §3.4).
//!
//! Owns no fit: δ1 and δ2 are read off each run's ramp (ρ crossing
//! `compare::analysis::JAMMED_RHO`, as the statistical tier does) and pooled
//! over seeds; the limits are the closed forms of `theory::homogeneous`
//! evaluated at the group's fitted (ρ*, A, δ*), their errors propagated
//! through the fit's covariance (× the error scale) by central differences.
//!
//! What the theory allows for a slow ramp (docs/theory.md): the solid yields
//! between the Maxwell point and its stability limit, δ_M ≤ δ1 ≤ δ_solid
//! (plus a bifurcation delay); the fluid jams between δ* and δ_M,
//! δ* ≤ δ2 ≤ δ_M (minus a delay). δ* is fitted inside the down ramp's jam
//! bracket, so δ2 against δ* is a consistency check, not a test; δ1 against
//! δ_solid is a test (no up-ramp jump enters the fit).

use super::Run;
use crate::compare::analysis::JAMMED_RHO;
use crate::compare::ensemble::ensemble;
use crate::fit::{FitResult, Fitted};
use crate::measure::fit::jumps;
use crate::measure::stats::Estimate;
use crate::theory::homogeneous::{delta_maxwell_closed, delta_solid_closed};
use crate::theory::ModelParams;

/// A measured jump against a theory limit counts as beyond it at more than
/// this many combined standard errors (the z of the checks, docs/calibration.md §5).
pub const BEYOND_Z: f64 = 4.0;

/// Jump points and stability limits of one engine at one pressure (or pooled).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Thresholds {
    /// Engine.
    pub engine: String,
    /// Pressure (None when pooled).
    pub p_ext: Option<f64>,
    /// Runs whose ramps gave the jumps.
    pub runs: usize,
    /// δ1: the solid yields on the way up (mean over seeds).
    pub delta1: Option<Estimate>,
    /// δ2: the fluid jams on the way down.
    pub delta2: Option<Estimate>,
    /// The solid's stability limit δ_solid of the fitted F (None if ρ* ≤ 1/2 or no fit).
    pub delta_solid: Option<Estimate>,
    /// The Maxwell point δ_M of the fitted F.
    pub delta_maxwell: Option<Estimate>,
    /// The end of the fluid branch, δ*.
    pub delta_star: Option<Estimate>,
    /// δ_M − zσ ≤ δ1 ≤ δ_solid + zσ (None when a side is missing).
    pub up_within: Option<bool>,
    /// δ* − zσ ≤ δ2 ≤ δ_M + zσ.
    pub down_within: Option<bool>,
    /// Why the limits are missing, if they are.
    pub reason: Option<String>,
}

/// Mean over runs of one jump (δ1 when `up`, else δ2), with the larger of
/// the seed spread's standard error and the stop spacing's (uniform over
/// the bracket: the runs' mean of their bracket errors). Every run steps
/// through the same δ grid, so where in its bracket the jump lies is common
/// to the runs: that error does not average down over them (until
/// 2026-12-24 it was divided by √n).
fn pooled_jump(runs: &[&Run], up: bool) -> Option<Estimate> {
    let per_run: Vec<Estimate> = runs
        .iter()
        .filter_map(|r| {
            let pts: Vec<(f64, f64)> = r
                .stops
                .iter()
                .map(|s| (s.delta_set, s.result.rho.mean))
                .collect();
            let (u, d) = jumps(&pts, JAMMED_RHO);
            if up {
                u
            } else {
                d
            }
        })
        .map(|j| j.delta)
        .collect();
    pool_jumps(&per_run)
}

/// The pooling of [`pooled_jump`]: per-run jumps (bracket midpoint ± its
/// uniform error) to their mean with the larger of the ensemble's error
/// and the mean bracket error.
fn pool_jumps(per_run: &[Estimate]) -> Option<Estimate> {
    let e = ensemble(per_run)?;
    let spacing = per_run.iter().map(|j| j.err).sum::<f64>() / e.n as f64;
    Some(Estimate {
        mean: e.mean,
        err: e.err.max(spacing),
    })
}

fn model_at(p: &[f64]) -> ModelParams {
    ModelParams {
        rho_star: p[0],
        big_a: p[1],
        delta_star: p[2],
        ..ModelParams::default()
    }
}

/// `f` at the fitted (ρ*, A, δ*) with its error through the covariance
/// (scaled by max(1, sqrt(χ²/ν))); err NaN when the covariance is missing
/// (a parameter held at its bound).
fn propagate(fit: &Fitted, f: impl Fn(&ModelParams) -> Option<f64>) -> Option<Estimate> {
    let p: Vec<f64> = fit.params.iter().map(|e| e.mean).collect();
    let mean = f(&model_at(&p))?;
    if fit.covariance.len() != p.len() {
        return Some(Estimate {
            mean,
            err: f64::NAN,
        });
    }
    let grad: Vec<f64> = (0..p.len())
        .map(|i| {
            let h = 1e-6 * p[i].abs().max(1e-3);
            let (mut lo, mut hi) = (p.clone(), p.clone());
            lo[i] -= h;
            hi[i] += h;
            match (f(&model_at(&lo)), f(&model_at(&hi))) {
                (Some(a), Some(b)) => (b - a) / (2.0 * h),
                _ => f64::NAN,
            }
        })
        .collect();
    let var: f64 = (0..p.len())
        .flat_map(|i| (0..p.len()).map(move |j| (i, j)))
        .map(|(i, j)| grad[i] * fit.covariance[i][j] * grad[j])
        .sum();
    Some(Estimate {
        mean,
        err: var.max(0.0).sqrt() * fit.scale(),
    })
}

/// `lo − zσ ≤ x ≤ hi + zσ`, σ the errors combined in quadrature (NaN as 0).
fn within(x: Estimate, lo: Estimate, hi: Estimate) -> bool {
    let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
    let s = |a: Estimate, b: Estimate| finite(a.err).hypot(finite(b.err));
    x.mean >= lo.mean - BEYOND_Z * s(x, lo) && x.mean <= hi.mean + BEYOND_Z * s(x, hi)
}

/// The thresholds of one group: its runs' jumps and its F fit's limits.
pub fn thresholds(
    engine: &str,
    p_ext: Option<f64>,
    runs: &[&Run],
    branch: &FitResult,
) -> Thresholds {
    let (delta1, delta2) = (pooled_jump(runs, true), pooled_jump(runs, false));
    let (delta_solid, delta_maxwell, delta_star, reason) = match branch {
        Ok(f) => {
            let solid = propagate(f, delta_solid_closed);
            (
                solid,
                propagate(f, |m| Some(delta_maxwell_closed(m))),
                propagate(f, |m| Some(m.delta_star)),
                solid
                    .is_none()
                    .then(|| "ρ* ≤ 1/2: the solid never loses stability".to_string()),
            )
        }
        Err(e) => (None, None, None, Some(format!("no F fit: {}", e.reason))),
    };
    let up_within = match (delta1, delta_maxwell, delta_solid) {
        (Some(x), Some(lo), Some(hi)) => Some(within(x, lo, hi)),
        _ => None,
    };
    let down_within = match (delta2, delta_star, delta_maxwell) {
        (Some(x), Some(lo), Some(hi)) => Some(within(x, lo, hi)),
        _ => None,
    };
    Thresholds {
        engine: engine.into(),
        p_ext,
        runs: runs.len(),
        delta1,
        delta2,
        delta_solid,
        delta_maxwell,
        delta_star,
        up_within,
        down_within,
        reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::theory::homogeneous::thresholds as theory_thresholds;

    fn fitted(p: [f64; 3], cov: Vec<Vec<f64>>) -> Fitted {
        Fitted {
            names: vec!["rho_star".into(), "A".into(), "delta_star".into()],
            params: p.iter().map(|&mean| Estimate { mean, err: 0.0 }).collect(),
            covariance: cov,
            chi2: 1.0,
            dof: 1,
            n: 4,
            method: "test".into(),
            held: None,
            evaluations: 1,
        }
    }

    #[test]
    fn limits_are_the_theory_closed_forms_at_the_fitted_parameters() {
        let f = fitted([0.6, 25.0, 0.26], vec![]);
        let t = thresholds("native", Some(20.0), &[], &Ok(f));
        let th = theory_thresholds(&ModelParams::default()).expect("Letter thresholds");
        let solid = t.delta_solid.expect("ρ* > 1/2");
        assert!((solid.mean - th.delta_solid_closed.expect("closed")).abs() < 1e-15);
        // Letter: sqrt(0.26² + ln(0.36/0.2)/25) = 0.3018
        assert!((solid.mean - (0.0676f64 + 1.8f64.ln() / 25.0).sqrt()).abs() < 1e-15);
        assert!(solid.err.is_nan(), "no covariance, no error");
        let m = t.delta_maxwell.expect("Maxwell");
        assert!(
            m.mean > 0.26 && m.mean < solid.mean,
            "δ* < δ_M < δ_solid: {m:?}"
        );
        assert_eq!(t.delta1, None);
        assert_eq!(t.up_within, None);
    }

    #[test]
    fn the_error_of_delta_star_is_its_own_and_delta_solid_propagates_all_three() {
        // diagonal covariance: δ*'s error is σ_δ* exactly; δ_solid's is the
        // gradient-weighted sum, checked against the analytic derivative in δ*
        let (s0, s1, s2) = (0.01f64, 2.0f64, 0.005f64);
        let cov = vec![
            vec![s0 * s0, 0.0, 0.0],
            vec![0.0, s1 * s1, 0.0],
            vec![0.0, 0.0, s2 * s2],
        ];
        let f = fitted([0.6, 25.0, 0.26], cov);
        let star = propagate(&f, |m| Some(m.delta_star)).expect("δ*");
        assert!((star.err - s2).abs() < 1e-9, "{star:?}");
        // only δ* uncertain: dδ_solid/dδ* = δ*/δ_solid
        let only = fitted(
            [0.6, 25.0, 0.26],
            vec![vec![0.0; 3], vec![0.0; 3], vec![0.0, 0.0, s2 * s2]],
        );
        let solid = propagate(&only, delta_solid_closed).expect("δ_solid");
        assert!(
            (solid.err - s2 * 0.26 / solid.mean).abs() < 1e-8,
            "{solid:?}"
        );
    }

    /// Three runs that jump in the same bracket (midpoint 0.30, uniform
    /// error 0.0115): no spread, and the bracket's error stays whole, as
    /// common to the runs; runs in different brackets take the spread's.
    #[test]
    fn a_common_bracket_error_does_not_average_down() {
        let e = |mean, err| Estimate { mean, err };
        let same = [e(0.30, 0.0115), e(0.30, 0.0115), e(0.30, 0.0115)];
        let p = pool_jumps(&same).expect("pooled");
        assert!(p.mean == 0.30 && (p.err - 0.0115).abs() < 1e-15, "{p:?}");
        let apart = [e(0.26, 0.0115), e(0.30, 0.0115), e(0.34, 0.0115)];
        let p = pool_jumps(&apart).expect("pooled");
        // spread 0.04 over √3
        assert!((p.err - 0.04 / 3f64.sqrt()).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn within_uses_the_combined_error() {
        let e = |mean, err| Estimate { mean, err };
        assert!(within(e(0.30, 0.01), e(0.28, 0.0), e(0.29, 0.0)));
        assert!(!within(e(0.40, 0.01), e(0.28, 0.0), e(0.29, 0.0)));
        assert!(within(e(0.30, f64::NAN), e(0.28, 0.0), e(0.31, f64::NAN)));
    }
}
