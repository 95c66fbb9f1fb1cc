//! The quick report's fits of the Letter's relations (q(ρ) = (1−ρ)^a,
//! q_x = (1−ρ)^b, q_y = (1−ρ^c)^b', μ_f, ρ*, A, δ* of F), the jump points δ1
//! (up) and δ2 (down), and the OP relaxation ρ(t), as `Option<Fit>`.
//!
//! Every fit runs on the fitting core ([`crate::fit`], docs/calibration.md
//! §1: effective variance, convergence required, errors scaled by
//! sqrt(χ²/ν) when > 1); a fit that did not converge is Err with the
//! fitting core's reason. The calibration proper, with χ², dof and seed
//! errors, is [`crate::calibrate`].

use super::stats::Estimate;

/// A fitted model.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Fit {
    /// Parameter names.
    pub names: Vec<&'static str>,
    /// Best values with standard errors.
    pub params: Vec<Estimate>,
    /// χ² per degree of freedom.
    pub chi2_red: f64,
    /// Points used.
    pub n: usize,
}

pub use crate::fit::Point;

/// Weighted least squares for y = f(x; p) by the fitting core
/// ([`crate::fit::least_squares`]): Err with its reason when it did not
/// converge.
pub fn levenberg_marquardt(
    names: Vec<&'static str>,
    points: &[Point],
    p0: &[f64],
    model: impl Fn(f64, &[f64]) -> f64,
) -> Result<Fit, String> {
    let m = crate::fit::FnModel::new(&names, model);
    let f = crate::fit::least_squares(&m, points, p0).map_err(|e| e.reason)?;
    Ok(Fit {
        names,
        chi2_red: f.chi2_red(),
        n: f.n,
        params: f.params,
    })
}

/// q(ρ) = (1 − ρ)^a (also q_x with exponent b).
pub fn fit_one_minus_rho_pow(points: &[Point]) -> Result<Fit, String> {
    levenberg_marquardt(vec!["a"], points, &[2.0], |rho, p| {
        (1.0 - rho).max(0.0).powf(p[0])
    })
}

/// q_y(ρ) = (1 − ρ^c)^b'.
pub fn fit_qy(points: &[Point]) -> Result<Fit, String> {
    levenberg_marquardt(vec!["c", "b_prime"], points, &[1.0, 2.0], |rho, p| {
        (1.0 - rho.max(0.0).powf(p[0])).max(0.0).powf(p[1])
    })
}

/// γ̇ must exceed this many standard errors for a stop to count as flowing:
/// creeping stops (γ̇ ≈ 1e-3) carry no viscosity information and leave
/// μ_f's χ² flat (also the calibration's selection rule).
pub const FLOW_Z: f64 = 5.0;

/// p-value at which a low-γ̇ prefix counts as linear: the χ² survival
/// probability of a straight line through the origin on the prefix. 1 %:
/// a prefix is cut only when its curvature is unlikely to be noise (a
/// 1-in-100 false cut per prefix tried; docs/calibration.md §3.2).
pub const LINEAR_P: f64 = 0.01;

fn origin_line() -> impl crate::fit::Model {
    crate::fit::FnModel::new(&["mu_f"], |g: f64, p: &[f64]| p[0] * g)
}

/// The low-γ̇ window of μ_f: the points sorted by γ̇, the longest prefix of
/// at least 3 whose line through the origin has p ≥ [`LINEAR_P`] (every
/// prefix is tried: one failing prefix does not end the search); if none
/// passes, the lower half (at least 3), whose fit then carries the scatter
/// in its error (docs/calibration.md §3.2).
pub fn low_rate_window(points: &[Point]) -> Vec<Point> {
    let mut pts = points.to_vec();
    pts.sort_by(|a, b| a.x.mean.total_cmp(&b.x.mean));
    let line = origin_line();
    let linear = (3..=pts.len()).rev().find(|&k| {
        crate::fit::least_squares_1d(&line, &pts[..k], 0.1, 1000.0, true)
            .is_ok_and(|f| f.p_value() >= LINEAR_P)
    });
    let k = linear.unwrap_or_else(|| pts.len().div_ceil(2).max(3).min(pts.len()));
    pts.truncate(k);
    pts
}

/// −σ^f_yx = μ_f γ̇ through the origin (effective variance: γ̇ has errors
/// too) on the low-γ̇ window, an exact one-dimensional minimisation on
/// μ_f ∈ [0.1, 1000].
pub fn fit_mu_f_typed(points: &[Point]) -> crate::fit::FitResult {
    crate::fit::least_squares_1d(&origin_line(), &low_rate_window(points), 0.1, 1000.0, true)
}

/// Points whose strain rate is significantly positive (γ̇ > 5σ_γ̇, as the
/// calibration's selection): a stop
/// whose γ̇ is indistinguishable from zero (a jammed or creeping layer)
/// carries no viscosity information, and its tiny errors would dominate a
/// weighted fit (on the quick Couette ramps such a stop, γ̇ = 3e-4 with
/// −σ^f_yx = −0.02, drove the fitted μ_f negative). A stop without errors
/// (fewer frames than errors need) is left out: its weight is unknown, and
/// the fit refuses a non-finite error (`f64::max` would have made it 0).
fn flowing(points: &[Point]) -> Vec<Point> {
    points
        .iter()
        .copied()
        .filter(|p| p.x.err.is_finite() && p.y.err.is_finite())
        .filter(|p| p.x.mean > 0.0 && p.x.mean > FLOW_Z * p.x.err.max(0.0))
        .collect()
}

/// μ_f from −σ^f_yx = μ_f γ̇ through the origin on the flowing points'
/// lower half in γ̇ ([`fit_mu_f_typed`], the calibration's rule).
/// Returns the fit and the largest γ̇ used.
pub fn fit_mu_f(points: &[Point]) -> Result<(Fit, f64), String> {
    let pts = flowing(points);
    let gmax = low_rate_window(&pts)
        .last()
        .map(|p| p.x.mean)
        .ok_or("no flowing stop")?;
    let f = fit_mu_f_typed(&pts).map_err(|e| e.reason)?;
    Ok((
        Fit {
            names: vec!["mu_f"],
            chi2_red: f.chi2_red(),
            n: f.n,
            params: f.params,
        },
        gmax,
    ))
}

/// Rate-dependent fluid stress (beyond the Letter, docs/physics.md §5.5):
/// −σ^f_yx = μ∞ γ̇ + (μ0 − μ∞) γ̇ / (1 + γ̇/γ̇_c) — shear-thinning for
/// μ∞ < μ0, shear-thickening for μ∞ > μ0 (the fit decides) — the law of
/// `theory::model::ShearThinning` with n = 1 (the Cross law: three
/// parameters for a few tens of noisy stops, n is not fitted), fitted for
/// (μ0, μ∞, γ̇_c) to all flowing stops. Starting values: μ0 from the
/// low-γ̇ linear fit, μ∞ from the largest-γ̇ point, γ̇_c the median γ̇.
pub fn fit_shear_thinning(points: &[Point]) -> Option<Fit> {
    let mut pts = flowing(points);
    if pts.len() < 5 {
        return None;
    }
    pts.sort_by(|a, b| a.x.mean.total_cmp(&b.x.mean));
    let mu0 = fit_mu_f(&pts)
        .map_or(10.0, |(f, _)| f.params[0].mean)
        .max(1e-6);
    let last = pts[pts.len() - 1];
    let mu_inf = (last.y.mean / last.x.mean).max(0.0);
    let gc = pts[pts.len() / 2].x.mean;
    let fit = levenberg_marquardt(
        vec!["mu_0", "mu_inf", "gdot_c"],
        &pts,
        &[mu0, mu_inf, gc],
        |g, p| p[1] * g + (p[0] - p[1]) * g / (1.0 + g / p[2].abs().max(1e-12)),
    )
    .ok()?;
    let ok = fit.params[0].mean > 0.0 && fit.params[1].mean >= 0.0 && fit.params[2].mean > 0.0;
    ok.then_some(fit)
}

/// The fluid branch of the Letter's F, ρ−(δ) = ρ*(1 − sqrt(1 − e^{−A(δ²−δ*²)}))
/// for δ > δ*, fitted for (ρ*, A, δ*) to fluid-branch stops (ρ < `solid`) by
/// the calibration's bounded fit ([`super::branch::fit_branch`]) with δ* below
/// the smallest flowing δ (the branch exists at every flowing stop). Not the
/// jam bracket, as the calibration's stationary stops have: the quick tier's
/// short holds flow on below δ* (its δ2 is 0.15–0.19 against the full
/// tier's 0.27), so where it jams bounds nothing. Err with the reason when
/// no fit lies inside the bounds (a parameter held at its bound counts as
/// none: the report then uses the Letter's F and says so).
pub fn fit_fluid_branch(points: &[Point], solid: f64) -> Result<Fit, String> {
    let pts: Vec<Point> = points
        .iter()
        .copied()
        .filter(|p| p.y.mean < solid)
        .collect();
    let lowest = pts
        .iter()
        .map(|p| p.x.mean)
        .reduce(f64::min)
        .ok_or("no flowing stop")?;
    let f = super::branch::fit_branch(&pts, (1e-6, lowest)).map_err(|e| e.reason)?;
    if let Some(k) = f.held {
        return Err(format!("{} held at its bound", f.names[k]));
    }
    Ok(Fit {
        names: vec!["rho_star", "A", "delta_star"],
        chi2_red: f.chi2_red(),
        n: f.n,
        params: f.params,
    })
}

/// Relaxation of ρ after a step in δ: ρ(t) = ρ∞ + (ρ0 − ρ∞) e^{−t/τ},
/// fitted for (ρ∞, ρ0, τ) to the windows of a stop's ρ(t). Starting values
/// from the data: ρ0 the first window, ρ∞ the mean of the last quarter, τ the
/// first time |ρ − ρ∞| falls below 1/e of its initial value. None when the
/// step changed ρ by less than `min_change` (τ is then undetermined) or the
/// fit does not converge to a positive τ within the window.
pub fn fit_relaxation(points: &[Point], min_change: f64) -> Option<Fit> {
    if points.len() < 8 {
        return None;
    }
    let n = points.len();
    let tail = &points[3 * n / 4..];
    let r_inf = tail.iter().map(|p| p.y.mean).sum::<f64>() / tail.len() as f64;
    let r0 = points[0].y.mean;
    if (r0 - r_inf).abs() < min_change {
        return None;
    }
    let t_end = points[n - 1].x.mean;
    let tau0 = points
        .iter()
        .find(|p| (p.y.mean - r_inf).abs() < (r0 - r_inf).abs() / std::f64::consts::E)
        .map_or(0.3 * t_end, |p| p.x.mean.max(1e-3 * t_end));
    let fit = levenberg_marquardt(
        vec!["rho_inf", "rho_0", "tau"],
        points,
        &[r_inf, r0, tau0],
        |t, p| p[0] + (p[1] - p[0]) * (-t / p[2].max(1e-9)).exp(),
    )
    .ok()?;
    let tau = fit.params[2];
    (tau.mean > 0.0 && tau.mean < t_end && tau.err.is_finite()).then_some(fit)
}

/// A jump of a ramp: the last stop on one branch and the first on the other.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Jump {
    /// δ of the last stop before the jump.
    pub before: f64,
    /// δ of the first stop after it.
    pub after: f64,
    /// Midpoint with the standard deviation of a uniform distribution over the bracket.
    pub delta: Estimate,
}

/// Jumps of a ramp given as (δ, ρ) in protocol order: δ1 where ρ first falls
/// below `threshold` while δ rises, δ2 where it first rises above it while δ falls.
pub fn jumps(stops: &[(f64, f64)], threshold: f64) -> (Option<Jump>, Option<Jump>) {
    let jump = |a: f64, b: f64| Jump {
        before: a,
        after: b,
        delta: Estimate {
            mean: 0.5 * (a + b),
            err: (b - a).abs() / 12f64.sqrt(),
        },
    };
    let mut up = None;
    let mut down = None;
    for w in stops.windows(2) {
        let ((d0, r0), (d1, r1)) = (w[0], w[1]);
        if d1 > d0 && r0 >= threshold && r1 < threshold && up.is_none() {
            up = Some(jump(d0, d1));
        }
        if d1 < d0 && r0 < threshold && r1 >= threshold && down.is_none() {
            down = Some(jump(d0, d1));
        }
    }
    (up, down)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn noisy(rng: &mut SplitMix64, v: f64, e: f64) -> Estimate {
        // uniform noise of the same standard deviation as a Gaussian of width e
        Estimate {
            mean: v + e * 3f64.sqrt() * (2.0 * rng.uniform() - 1.0),
            err: e,
        }
    }

    #[test]
    fn shear_thinning_law_is_recovered() {
        // μ0 = 12, μ∞ = 3, γ̇_c = 0.8 on γ̇ ∈ (0.05, 3), 2% noise
        let mut rng = SplitMix64::new(5);
        let law = |g: f64| 3.0 * g + 9.0 * g / (1.0 + g / 0.8);
        let pts: Vec<Point> = (1..=40)
            .map(|k| {
                let g = 0.075 * k as f64;
                Point {
                    x: Estimate { mean: g, err: 0.0 },
                    y: noisy(&mut rng, law(g), 0.02 * law(g)),
                }
            })
            .collect();
        let f = fit_shear_thinning(&pts).expect("fit");
        for (k, truth) in [12.0, 3.0, 0.8].iter().enumerate() {
            let p = f.params[k];
            assert!(
                (p.mean - truth).abs() < 4.0 * p.err,
                "{}: {} ± {} vs {truth}",
                f.names[k],
                p.mean,
                p.err
            );
        }
        // a Newtonian fluid gives μ∞ ≈ μ0 or no fit, never a spurious thinning
        let newton: Vec<Point> = (1..=40)
            .map(|k| {
                let g = 0.075 * k as f64;
                Point {
                    x: Estimate { mean: g, err: 0.0 },
                    y: noisy(&mut rng, 12.0 * g, 0.02 * 12.0 * g),
                }
            })
            .collect();
        if let Some(f) = fit_shear_thinning(&newton) {
            let (m0, mi) = (f.params[0], f.params[1]);
            let thin = m0.mean - mi.mean;
            let err = (m0.err.powi(2) + mi.err.powi(2)).sqrt();
            assert!(
                thin < 4.0 * err || f.params[2].mean > 3.0,
                "spurious thinning {f:?}"
            );
        }
    }

    #[test]
    fn relaxation_time_is_recovered_within_its_error() {
        // ρ(t) = 0.35 + (0.15 − 0.35) e^{−t/1.7} sampled as 40 windows of 10 τ
        let mut rng = SplitMix64::new(21);
        let mut pulls = Vec::new();
        for _ in 0..100 {
            let pts: Vec<Point> = (0..40)
                .map(|k| {
                    let t = 0.125 + 0.25 * k as f64;
                    Point {
                        x: Estimate { mean: t, err: 0.0 },
                        y: noisy(&mut rng, 0.35 - 0.2 * (-t / 1.7).exp(), 0.02),
                    }
                })
                .collect();
            let f = fit_relaxation(&pts, 0.01).expect("fit");
            pulls.push((f.params[2].mean - 1.7) / f.params[2].err);
        }
        let m = pulls.iter().sum::<f64>() / pulls.len() as f64;
        let sd = (pulls.iter().map(|p| (p - m).powi(2)).sum::<f64>() / pulls.len() as f64).sqrt();
        // 100 fits: the mean pull is within 3/sqrt(100) of 0 and the spread near 1
        assert!(m.abs() < 0.3, "mean pull {m}");
        assert!((0.75..1.3).contains(&sd), "pull sd {sd}");
        // no change, no τ
        let flat: Vec<Point> = (0..40)
            .map(|k| Point {
                x: Estimate {
                    mean: k as f64,
                    err: 0.0,
                },
                y: Estimate {
                    mean: 0.3,
                    err: 0.01,
                },
            })
            .collect();
        assert!(fit_relaxation(&flat, 0.01).is_none());
    }

    #[test]
    fn power_law_exponent_is_recovered_within_its_error() {
        let mut rng = SplitMix64::new(9);
        let mut pulls = Vec::new();
        for _ in 0..50 {
            let pts: Vec<Point> = (1..15)
                .map(|k| {
                    let rho = k as f64 / 16.0;
                    Point {
                        x: Estimate {
                            mean: rho,
                            err: 0.0,
                        },
                        y: noisy(&mut rng, (1.0 - rho).powf(2.5), 0.01),
                    }
                })
                .collect();
            let f = fit_one_minus_rho_pow(&pts).expect("fit");
            pulls.push((f.params[0].mean - 2.5) / f.params[0].err);
        }
        let m = pulls.iter().sum::<f64>() / 50.0;
        let sd = (pulls.iter().map(|p| (p - m) * (p - m)).sum::<f64>() / 49.0).sqrt();
        assert!(
            m.abs() < 0.4 && (sd - 1.0).abs() < 0.3,
            "pull mean {m}, sd {sd}"
        );
    }

    #[test]
    fn qy_and_fluid_branch_fits_recover_the_letter_values() {
        let mut rng = SplitMix64::new(4);
        let pts: Vec<Point> = (1..20)
            .map(|k| {
                let rho = k as f64 / 20.0;
                Point {
                    x: Estimate {
                        mean: rho,
                        err: 0.0,
                    },
                    y: noisy(&mut rng, (1.0 - rho.powf(1.2)).powf(1.9), 0.005),
                }
            })
            .collect();
        let f = fit_qy(&pts).expect("fit");
        assert!(
            (f.params[0].mean - 1.2).abs() < 3.0 * f.params[0].err,
            "{f:?}"
        );
        assert!(
            (f.params[1].mean - 1.9).abs() < 3.0 * f.params[1].err,
            "{f:?}"
        );

        // away from the fit's start (the Letter's 0.6, 25, 0.26), so that a
        // fit that did not move fails
        let branch = |d: f64| 0.72 * (1.0 - (1.0 - (-18.0 * (d * d - 0.22 * 0.22)).exp()).sqrt());
        let pts: Vec<Point> = (0..15)
            .map(|k| {
                let d = 0.23 + 0.015 * k as f64;
                Point {
                    x: Estimate { mean: d, err: 0.0 },
                    y: noisy(&mut rng, branch(d), 0.003),
                }
            })
            .collect();
        let f = fit_fluid_branch(&pts, 0.9).expect("fit");
        for (k, truth) in [0.72, 18.0, 0.22].iter().enumerate() {
            let start: f64 = [0.6, 25.0, 0.26][k];
            assert!((truth - start).abs() > 5.0 * f.params[k].err, "{f:?}");
            assert!(
                (f.params[k].mean - truth).abs() < 3.0 * f.params[k].err,
                "{}: {:?}",
                f.names[k],
                f.params[k]
            );
        }
    }

    #[test]
    fn mu_f_uses_the_linear_low_rate_points() {
        // σ = 12 γ̇ up to γ̇ = 0.5, shear-thinning beyond
        let pts: Vec<Point> = (1..12)
            .map(|k| {
                let g = 0.1 * k as f64;
                let s = if g <= 0.5 {
                    12.0 * g
                } else {
                    12.0 * 0.5 + 4.0 * (g - 0.5)
                };
                Point {
                    x: Estimate {
                        mean: g,
                        err: 0.001,
                    },
                    y: Estimate { mean: s, err: 0.05 },
                }
            })
            .collect();
        let (f, gmax) = fit_mu_f(&pts).expect("fit");
        assert!((f.params[0].mean - 12.0).abs() < 0.05, "{f:?}");
        assert!(gmax <= 0.61, "used up to {gmax}");
        // a stop without errors (too few frames) is left out, not the fit
        let mut with_unestimated = pts.clone();
        with_unestimated[2].x.err = f64::NAN;
        with_unestimated[3].y.err = f64::NAN;
        let (g, _) = fit_mu_f(&with_unestimated).expect("fit without them");
        assert!((g.params[0].mean - 12.0).abs() < 0.05, "{g:?}");
    }

    #[test]
    fn jumps_bracket_the_transitions() {
        let ramp = [
            (0.1, 1.0),
            (0.2, 0.99),
            (0.3, 0.98),
            (0.34, 0.15),
            (0.4, 0.05),
            (0.3, 0.1),
            (0.24, 0.12),
            (0.2, 0.97),
            (0.1, 1.0),
        ];
        let (up, down) = jumps(&ramp, 0.5);
        let up = up.expect("up");
        let down = down.expect("down");
        assert_eq!((up.before, up.after), (0.3, 0.34));
        assert_eq!((down.before, down.after), (0.24, 0.2));
        assert!((up.delta.mean - 0.32).abs() < 1e-12);
    }
}
