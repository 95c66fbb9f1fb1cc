//! The Letter's constitutive relations fitted to calibration points
//! (docs/calibration.md §3): q, q_x, q_y against ρ; μ_f from the fluid shear
//! stress at low γ̇; (ρ*, A, δ*) of F from the fluid branch ρ−(δ).
//!
//! Owns the model forms and the rules that choose data within a fit (the
//! low-γ̇ window, the jam bracket's bound on δ*). Its fits run on the fitting
//! core (`crate::fit`, and `measure::fit` for μ_f) over the points of
//! [`super::select`].

use super::select::{branch_points, q_points, viscosity_points, CalPoint};
use crate::fit::{
    best_of, least_squares, least_squares_1d, profile_scan, FitResult, Fitted, FnModel, Model,
    NoFit, Point, ProfileScan,
};
use crate::measure::branch::{branch_bounds, fit_branch_from};
pub use crate::measure::branch::{branch_model, fit_branch};
use crate::measure::stats::Estimate;

/// q = (1 − ρ)^a (Letter Fig. 2; also q_x with exponent b).
pub fn power_model() -> impl Model {
    FnModel::new(&["a"], |rho: f64, p: &[f64]| {
        (1.0 - rho).clamp(0.0, 1.0).powf(p[0])
    })
}

/// q = (1 − ρ^c)^b (Letter Fig. 2b's form of q_y; tried for q and q_x too);
/// exponents in (0, ∞), NaN outside (negative exponents have spurious minima).
pub fn two_exponent_model() -> impl Model {
    FnModel::new(&["c", "b"], |rho: f64, p: &[f64]| {
        if p[0] > 0.0 && p[1] > 0.0 {
            (1.0 - rho.clamp(0.0, 1.0).powf(p[0]))
                .clamp(0.0, 1.0)
                .powf(p[1])
        } else {
            f64::NAN
        }
    })
}

/// The exponent of a power law, on [0.05, 20] (log scan, then Brent).
pub fn fit_power(points: &[Point]) -> FitResult {
    least_squares_1d(&power_model(), points, 0.05, 20.0, true)
}

/// Best of the converged (1 − ρ^c)^b fits from three start values.
pub fn fit_two_exponent(points: &[Point]) -> FitResult {
    let m = two_exponent_model();
    let fits: Vec<FitResult> = [[1.0, 2.0], [1.5, 3.0], [0.7, 1.5]]
        .iter()
        .map(|p0| least_squares(&m, points, p0))
        .collect();
    best_of(fits)
}

/// Drift of the local exponent a(ρ) = ln q / ln(1 − ρ) with ρ: the slope of
/// a weighted straight line through the local exponents, and its z. A
/// power law has no drift; |z| > [`DRIFT_Z`] says it does not describe the data.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ExponentDrift {
    /// Slope da/dρ with its error.
    pub slope: Estimate,
    /// |slope| / error.
    pub z: f64,
    /// Local exponent at the smallest and the largest ρ of the data.
    pub range: (f64, f64),
}

/// z beyond which the local exponent is said to drift (3σ).
pub const DRIFT_Z: f64 = 3.0;

/// The local-exponent drift of (ρ, q) points.
pub fn exponent_drift(points: &[Point]) -> Result<ExponentDrift, NoFit> {
    let local: Vec<Point> = points
        .iter()
        .filter(|p| p.y.mean > 0.0 && p.y.mean < 1.0 && p.x.mean > 0.0 && p.x.mean < 1.0)
        .map(|p| {
            let (rho, q) = (p.x.mean, p.y.mean);
            let l1 = (1.0 - rho).ln();
            let a = q.ln() / l1;
            let da_dq = 1.0 / (q * l1);
            let da_drho = q.ln() / (l1 * l1 * (1.0 - rho));
            Point {
                x: Estimate {
                    mean: rho,
                    err: 0.0,
                },
                y: Estimate {
                    mean: a,
                    err: ((da_dq * p.y.err).powi(2) + (da_drho * p.x.err).powi(2)).sqrt(),
                },
            }
        })
        .collect();
    let line = FnModel::new(&["a0", "slope"], |x: f64, p: &[f64]| p[0] + p[1] * x);
    let f = least_squares(&line, &local, &[2.0, 0.0])?;
    let slope = f.params[1];
    let (lo, hi) = local
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.x.mean), b.max(p.x.mean))
        });
    let at = |x: f64| f.params[0].mean + slope.mean * x;
    Ok(ExponentDrift {
        slope,
        z: slope.mean.abs() / slope.err,
        range: (at(lo), at(hi)),
    })
}

pub use crate::measure::fit::{fit_mu_f_typed as fit_mu_f, low_rate_window, LINEAR_P};

/// The Cross law −σ^f_yx = μ∞ γ̇ + (μ0 − μ∞) γ̇ / (1 + γ̇/γ̇_c) on all points
/// (μ0 the low-rate viscosity; μ∞ < μ0 thins).
pub fn fit_cross(points: &[Point], mu0: f64) -> FitResult {
    let m = FnModel::new(&["mu_0", "mu_inf", "gdot_c"], |g: f64, p: &[f64]| {
        p[1] * g + (p[0] - p[1]) * g / (1.0 + g / p[2])
    });
    let gmax = points.iter().map(|p| p.x.mean).fold(0.0, f64::max);
    let fits = [0.3, 1.0, 3.0]
        .iter()
        .map(|&share| least_squares(&m, points, &[mu0, 0.5 * mu0, share * gmax]))
        .collect();
    let f = best_of(fits)?;
    let gc = f.params[2];
    // a crossover is measured only if γ̇_c is known to better than 100 %
    // (one standard error below its value) and lies within 3× the largest
    // rate measured: beyond that the data see only the law's linear part,
    // which fixes no γ̇_c (on the committed full-tier records γ̇_c came out
    // at 370–2,800 with errors of 10⁴, or negative for native's pooled fit:
    // 2026-12-24)
    let determined = gc.err.is_finite() && gc.err < gc.mean;
    if gc.mean <= 0.0 || gc.mean > 3.0 * gmax || !determined {
        return Err(NoFit::new(format!(
            "γ̇_c = {:.3e} ± {:.1e} against data up to γ̇ = {gmax:.2}: no crossover within the data (the law reduces to a line)",
            gc.mean, gc.err
        )));
    }
    Ok(f)
}

/// μ_f(P) = μ_20 (P/20)^β through per-pressure values (P, μ_f ± err).
pub fn fit_mu_law(points: &[Point]) -> FitResult {
    let m = FnModel::new(&["mu_20", "beta"], |p: f64, q: &[f64]| {
        q[0] * (p / 20.0).powf(q[1])
    });
    let mu0 = points.first().map_or(10.0, |p| p.y.mean);
    least_squares(&m, points, &[mu0, 0.5])
}

/// Grid values of the profile scans of F's parameters (their ends are then
/// refined by bisection, so the grid sets only which minima are seen).
const PROFILE_GRID: usize = 25;

/// The profile likelihood of each of F's parameters scanned over its bounds
/// (the others re-minimised inside theirs): the fluid branch can leave ρ*
/// and δ* trading off between separate minima (docs/calibration.md §3.3).
pub fn branch_profiles(points: &[Point], fit: &Fitted, bracket: (f64, f64)) -> Vec<ProfileScan> {
    let bounds = branch_bounds(bracket);
    let m = branch_model();
    (0..3)
        .map(|k| profile_scan(&m, points, fit, k, &bounds, PROFILE_GRID))
        .collect()
}

/// The profiles of `fit`; if one finds a lower χ² than the fit's, the fit
/// is redone from there (once; the grid of starts missed that minimum) and
/// profiled again.
fn profiled_branch(
    points: &[Point],
    fit: Fitted,
    bracket: (f64, f64),
) -> (FitResult, Vec<ProfileScan>) {
    let prof = branch_profiles(points, &fit, bracket);
    let Some(lower) = prof.iter().find_map(|p| p.lower.clone()) else {
        return (Ok(fit), prof);
    };
    match fit_branch_from(points, bracket, Some(&lower)) {
        Ok(better) if better.chi2 < fit.chi2 => {
            let prof = branch_profiles(points, &better, bracket);
            (Ok(better), prof)
        }
        _ => (Ok(fit), prof),
    }
}

/// Every relation fitted to one group of calibration points.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Relations {
    /// Points used.
    pub n: usize,
    /// q = (1 − ρ)^a.
    pub q_power: FitResult,
    /// q = (1 − ρ^c)^b.
    pub q_two: FitResult,
    /// Local-exponent drift of q.
    pub q_drift: Result<ExponentDrift, NoFit>,
    /// q_x = (1 − ρ)^b.
    pub qx_power: FitResult,
    /// q_x = (1 − ρ^c)^b.
    pub qx_two: FitResult,
    /// Local-exponent drift of q_x.
    pub qx_drift: Result<ExponentDrift, NoFit>,
    /// q_y = (1 − ρ^c)^b'.
    pub qy_two: FitResult,
    /// μ_f on the low-γ̇ window, and the largest γ̇ in it.
    pub mu_f: FitResult,
    /// Largest γ̇ of the window.
    pub mu_f_gdot_max: f64,
    /// Cross law on all points.
    pub cross: FitResult,
    /// F's fluid branch.
    pub branch: FitResult,
    /// Profile likelihoods of (ρ*, A, δ*) over their bounds (empty when
    /// not computed).
    pub branch_profiles: Vec<ProfileScan>,
    /// The jam bracket bounding δ*.
    pub bracket: Option<(f64, f64)>,
}

/// Fit every relation to `points`; δ* bounded by `bracket`; with the
/// profile-likelihood intervals of F's parameters.
pub fn fit_all(points: &[CalPoint], bracket: Option<(f64, f64)>) -> Relations {
    fit_with(points, bracket, Profiles::Scan)
}

/// [`fit_all`] without the profile intervals (for the jackknife refits).
pub fn fit_all_fast(
    points: &[CalPoint],
    bracket: Option<(f64, f64)>,
    branch_start: Option<&[f64]>,
) -> Relations {
    fit_with(points, bracket, Profiles::Skip(branch_start))
}

/// Whether [`fit_with`] scans F's profiles, or skips them and starts F's
/// fit also from the given parameters (a leave-one-seed-out refit starts
/// from the full data's minimum, which the grid of starts may miss).
#[derive(Clone, Copy)]
enum Profiles<'a> {
    Scan,
    Skip(Option<&'a [f64]>),
}

fn fit_with(points: &[CalPoint], bracket: Option<(f64, f64)>, profiles: Profiles) -> Relations {
    let q = q_points(points, 0);
    let qx = q_points(points, 1);
    let qy = q_points(points, 2);
    let visc = viscosity_points(points);
    let mu_f = fit_mu_f(&visc);
    let mu0 = mu_f.as_ref().map_or(10.0, |f| f.params[0].mean);
    let bp = branch_points(points);
    let start = match profiles {
        Profiles::Skip(start) => start,
        Profiles::Scan => None,
    };
    let branch = match bracket {
        Some(b) => fit_branch_from(&bp, b, start),
        None => Err(NoFit::new("no jam bracket: no down ramp re-jammed")),
    };
    let (branch, branch_profiles) = match (branch, bracket, profiles) {
        (Ok(f), Some(b), Profiles::Scan) => profiled_branch(&bp, f, b),
        (branch, _, _) => (branch, Vec::new()),
    };
    Relations {
        n: points.len(),
        q_power: fit_power(&q),
        q_two: fit_two_exponent(&q),
        q_drift: exponent_drift(&q),
        qx_power: fit_power(&qx),
        qx_two: fit_two_exponent(&qx),
        qx_drift: exponent_drift(&qx),
        qy_two: fit_two_exponent(&qy),
        mu_f_gdot_max: low_rate_window(&visc).last().map_or(f64::NAN, |p| p.x.mean),
        mu_f,
        cross: fit_cross(&visc, mu0),
        branch,
        branch_profiles,
        bracket,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn gauss(rng: &mut SplitMix64) -> f64 {
        let u1 = rng.uniform().max(1e-300);
        let u2 = rng.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    fn letter_branch(d: f64) -> f64 {
        0.6 * (1.0 - (1.0 - (-25.0 * (d * d - 0.26 * 0.26)).exp()).sqrt())
    }

    #[test]
    fn fluid_branch_is_recovered_with_delta_star_in_the_bracket() {
        let mut rng = SplitMix64::new(17);
        let pts: Vec<Point> = (0..14)
            .map(|k| {
                let d = 0.28 + 0.014 * k as f64;
                Point {
                    x: Estimate {
                        mean: d + 2e-4 * gauss(&mut rng),
                        err: 2e-4,
                    },
                    y: Estimate {
                        mean: letter_branch(d) + 0.004 * gauss(&mut rng),
                        err: 0.004,
                    },
                }
            })
            .collect();
        let f = fit_branch(&pts, (0.24, 0.28)).expect("fit");
        for (k, truth) in [0.6, 25.0, 0.26].iter().enumerate() {
            let p = f.params[k];
            assert!(
                (p.mean - truth).abs() < 4.0 * p.err,
                "{}: {p:?}",
                f.names[k]
            );
        }
        let prof = branch_profiles(&pts, &f, (0.24, 0.28));
        for (k, truth) in [0.6, 25.0, 0.26].iter().enumerate() {
            let (lo, hi) = prof[k].interval;
            assert!(
                lo <= *truth && *truth <= hi,
                "{}: {:?}",
                f.names[k],
                prof[k]
            );
            assert_eq!(prof[k].runs, 1, "{}: one minimum", f.names[k]);
        }
        let (lo, hi) = prof[2].interval;
        assert!(lo >= 0.24 && hi <= 0.28, "δ* inside the bracket: {lo} {hi}");
    }

    #[test]
    fn fluid_branch_never_leaves_its_bounds() {
        // data that an unbounded fit would explain with δ* < 0 and ρ* > 1
        // (a nearly straight ρ(δ)): the result respects the bounds or fails
        let pts: Vec<Point> = (0..10)
            .map(|k| {
                let d = 0.30 + 0.02 * k as f64;
                Point {
                    x: Estimate { mean: d, err: 1e-4 },
                    y: Estimate {
                        mean: 0.5 - 2.0 * (d - 0.30),
                        err: 0.005,
                    },
                }
            })
            .collect();
        if let Ok(f) = fit_branch(&pts, (0.26, 0.28)) {
            assert!(f.params[0].mean > 0.0 && f.params[0].mean <= 1.0, "{f:?}");
            assert!((0.26..=0.28).contains(&f.params[2].mean), "{f:?}");
        }
    }

    #[test]
    fn mu_f_window_is_the_linear_low_rate_prefix_and_ignores_thinning() {
        // σ = 8 γ̇ up to 0.6, thinning beyond; 12 points
        let mut rng = SplitMix64::new(2);
        let pts: Vec<Point> = (1..=12)
            .map(|k| {
                let g = 0.1 * k as f64;
                let s = if g <= 0.6 {
                    8.0 * g
                } else {
                    4.8 + 3.0 * (g - 0.6)
                };
                Point {
                    x: Estimate {
                        mean: g,
                        err: 0.005,
                    },
                    y: Estimate {
                        mean: s + 0.03 * gauss(&mut rng),
                        err: 0.03,
                    },
                }
            })
            .collect();
        let f = fit_mu_f(&pts).expect("fit");
        assert!(
            (f.params[0].mean - 8.0).abs() < 4.0 * f.params[0].err,
            "{f:?}"
        );
        assert_eq!(f.n, 6);
        // the start value of the old fit (10) is not an answer
        assert!((f.params[0].mean - 10.0).abs() > 0.5);
    }

    #[test]
    fn drifting_exponent_is_flagged_and_a_power_law_is_not() {
        let mut rng = SplitMix64::new(6);
        let rhos: Vec<f64> = (1..15).map(|k| 0.04 * k as f64).collect();
        let make = |rng: &mut SplitMix64, f: &dyn Fn(f64) -> f64| -> Vec<Point> {
            rhos.iter()
                .map(|&r| Point {
                    x: Estimate { mean: r, err: 0.0 },
                    y: Estimate {
                        mean: f(r) + 0.003 * gauss(rng),
                        err: 0.003,
                    },
                })
                .collect()
        };
        let power = make(&mut rng, &|r| (1.0 - r).powf(2.0));
        let d = exponent_drift(&power).expect("drift");
        assert!(d.z < DRIFT_Z, "{d:?}");
        let two = make(&mut rng, &|r| (1.0 - r.powf(1.4)).powf(3.4));
        let d = exponent_drift(&two).expect("drift");
        assert!(d.z > DRIFT_Z, "{d:?}");
        let f2 = fit_two_exponent(&two).expect("two");
        let fp = fit_power(&two).expect("power");
        assert!(f2.chi2_red() < 2.0 && fp.chi2_red() > 5.0, "{f2:?} {fp:?}");
    }
}
