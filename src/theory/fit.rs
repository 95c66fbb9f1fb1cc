//! Least-squares fit of the OP diffusion coefficient D (the Letter's only free parameter)
//! to measured thick-layer profiles ρ(y) and Vx(y).
//!
//! Residuals `r_k = (model_k(D) − data_k)/σ_k` (σ_k = 1 when no error bars are given);
//! the model is the steady layer solution ([`super::layer`]) at the measured drive
//! (τ, or plate velocity V), linearly interpolated to the data heights. The minimum of
//! `χ²(D) = Σ r_k²` is found in ln D (log-spaced scan, then Brent). Uncertainty:
//! - Gauss–Newton: `σ_D² = s² / Σ_k (∂r_k/∂D)²` (central differences),
//! - curvature: `σ_D² = 2 s² / χ²''(D)`,
//!
//! with `s² = χ²/(N − 1)` if any series lacks error bars (errors estimated from the
//! scatter), else `s² = 1`.

use serde::{Deserialize, Serialize};

use super::error::{TheoryError, TheoryResult};
use super::layer::{Branch, Layer, LayerSolution};
use super::numeric::{brent_min, interp_linear};

/// How the plate is driven in the measurement.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "lowercase")]
pub enum Drive {
    /// Shear stress τ imposed (force-driven plate); the most fluid steady state is used.
    Force(f64),
    /// Plate velocity V imposed.
    Velocity(f64),
}

/// Measured profiles (either series may be empty).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ProfileData {
    /// Heights of the ρ samples.
    pub y_rho: Vec<f64>,
    /// Measured ρ.
    pub rho: Vec<f64>,
    /// Standard errors of ρ (None: unit weights, scale from the scatter).
    pub rho_err: Option<Vec<f64>>,
    /// Heights of the Vx samples.
    pub y_vx: Vec<f64>,
    /// Measured Vx.
    pub vx: Vec<f64>,
    /// Standard errors of Vx.
    pub vx_err: Option<Vec<f64>>,
}

/// Options of the D fit.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct FitOptions {
    /// Lower end of the D search range.
    pub d_min: f64,
    /// Upper end of the D search range.
    pub d_max: f64,
    /// Points of the initial log-spaced scan.
    pub scan: usize,
    /// Relative step for the derivatives in D.
    pub rel_step: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            d_min: 0.05,
            d_max: 100.0,
            scan: 13,
            rel_step: 1e-3,
        }
    }
}

/// Result of the D fit.
#[derive(Clone, Debug, Serialize)]
pub struct DFit {
    /// Best-fit D.
    pub d: f64,
    /// Gauss–Newton standard error of D.
    pub sigma_gn: f64,
    /// Curvature standard error of D (NaN where χ² is infinite on either side of the
    /// step: no fluid state there).
    pub sigma_curvature: f64,
    /// χ² at the minimum.
    pub chi2: f64,
    /// Degrees of freedom N − 1.
    pub dof: usize,
    /// χ²/dof.
    pub reduced_chi2: f64,
    /// True if the errors were scaled by the scatter (some series had no error bars).
    pub scaled: bool,
    /// Model τ at the best fit.
    pub tau: f64,
    /// Model plate velocity at the best fit.
    pub v_top: f64,
    /// Model solves performed.
    pub evaluations: usize,
}

fn check_series(name: &str, y: &[f64], v: &[f64], e: &Option<Vec<f64>>) -> TheoryResult<()> {
    if y.len() != v.len() || e.as_ref().is_some_and(|e| e.len() != v.len()) {
        return Err(TheoryError::InvalidInput(format!(
            "{name}: heights, values and errors differ in length"
        )));
    }
    if y.iter().chain(v).any(|x| !x.is_finite()) {
        return Err(TheoryError::NonFinite("profile data"));
    }
    if let Some(e) = e {
        if e.iter().any(|&x| !(x > 0.0 && x.is_finite())) {
            return Err(TheoryError::InvalidInput(format!(
                "{name}: error bars must be > 0"
            )));
        }
    }
    Ok(())
}

/// Solve the layer model at diffusion coefficient D for the given drive.
pub fn model_at(template: &Layer, drive: Drive, d: f64) -> TheoryResult<LayerSolution> {
    let l = layer_at(template, d)?;
    match drive {
        Drive::Velocity(v) => l.solve_velocity(v),
        Drive::Force(tau) => {
            let fs = l.solve_force(tau)?;
            Ok(fs.fluid.unwrap_or(fs.solid))
        }
    }
}

/// `template` with diffusion coefficient D.
fn layer_at(template: &Layer, d: f64) -> TheoryResult<Layer> {
    Layer::new(
        template.model.clone(),
        template.geom.clone(),
        template.p_ext,
        d,
    )
}

/// The (ρ, τ) of the last fluid solution of a velocity-driven D fit, the start of the
/// next solve: the fit's evaluations are at neighbouring D on one grid
/// (the scan's, then Brent's closing in), where Newton from the
/// neighbour's (ρ, τ) converges in a few iterations, while a start from
/// the Maxwell-front guess falls back to continuation in V for the
/// calibrated q(ρ) about one time in four (≈ 100× the cost). The
/// velocity-driven fluid state is unique ([`Layer::solve_velocity`]), so
/// the start changes the solution only within Newton's tolerance; a start
/// that fails, or converges to a solid layer, is retried from scratch.
/// A force-driven fit takes "the most fluid" of several states, which a
/// warm start could miss: it always solves from scratch.
#[derive(Default)]
struct WarmStart {
    last: std::cell::RefCell<Option<(Vec<f64>, f64)>>,
}

impl WarmStart {
    fn model_at(&self, template: &Layer, drive: Drive, d: f64) -> TheoryResult<LayerSolution> {
        let Drive::Velocity(v) = drive else {
            return model_at(template, drive, d);
        };
        let l = layer_at(template, d)?;
        let start = self.last.borrow().clone();
        let warm = start
            .and_then(|(rho, tau)| l.solve_velocity_from(v, rho, tau).ok())
            .filter(|s| s.branch == Branch::Fluid);
        let sol = match warm {
            Some(s) => s,
            None => l.solve_velocity(v)?,
        };
        if sol.branch == Branch::Fluid {
            *self.last.borrow_mut() = Some((sol.rho.clone(), sol.tau));
        }
        Ok(sol)
    }
}

/// Weighted residuals of the data against the model solution `sol`.
fn residuals_of(sol: &LayerSolution, data: &ProfileData) -> Vec<f64> {
    let mut r = Vec::with_capacity(data.rho.len() + data.vx.len());
    for (k, (&y, &v)) in data.y_rho.iter().zip(&data.rho).enumerate() {
        let e = data.rho_err.as_ref().map_or(1.0, |e| e[k]);
        r.push((interp_linear(&sol.y, &sol.rho, y) - v) / e);
    }
    for (k, (&y, &v)) in data.y_vx.iter().zip(&data.vx).enumerate() {
        let e = data.vx_err.as_ref().map_or(1.0, |e| e[k]);
        r.push((interp_linear(&sol.y, &sol.vx, y) - v) / e);
    }
    r
}

/// Fit D to the profiles by least squares, with Gauss–Newton and curvature uncertainties.
pub fn fit_d(
    template: &Layer,
    drive: Drive,
    data: &ProfileData,
    opts: &FitOptions,
) -> TheoryResult<DFit> {
    let npts = check_fit_input(data, opts)?;
    let evals = std::cell::Cell::new(0usize);
    let warm = WarmStart::default();
    let chi2 = |d: f64| -> f64 {
        evals.set(evals.get() + 1);
        match warm.model_at(template, drive, d) {
            Ok(sol) if sol.branch == Branch::Fluid => {
                residuals_of(&sol, data).iter().map(|x| x * x).sum()
            }
            _ => f64::INFINITY,
        }
    };
    let d = minimise_log_d(&chi2, opts)?;
    let sol = warm.model_at(template, drive, d)?;
    let r0 = residuals_of(&sol, data);
    let c0: f64 = r0.iter().map(|x| x * x).sum();
    let hd = opts.rel_step * d;
    // the derivative is of the fluid state's residuals: a neighbour that fell
    // back to the solid (model_at's fallback) would make it a jump
    let fluid_at = |d: f64| -> TheoryResult<Vec<f64>> {
        let s = warm.model_at(template, drive, d)?;
        if s.branch != Branch::Fluid {
            return Err(TheoryError::NoSolution(format!(
                "no fluid state at D = {d:.4e} beside the best fit: its error is undefined"
            )));
        }
        Ok(residuals_of(&s, data))
    };
    let rp = fluid_at(d + hd)?;
    let rm = fluid_at(d - hd)?;
    evals.set(evals.get() + 3);
    let jtj: f64 = rp
        .iter()
        .zip(&rm)
        .map(|(p, m)| ((p - m) / (2.0 * hd)).powi(2))
        .sum();
    let dof = npts - 1;
    let scaled = data.rho_err.is_none() && !data.rho.is_empty()
        || data.vx_err.is_none() && !data.vx.is_empty();
    let s2 = if scaled { c0 / dof as f64 } else { 1.0 };
    let sigma_gn = (s2 / jtj).sqrt();
    // curvature with a larger step (χ² is flat to second order)
    let hc = 20.0 * hd;
    let cp = chi2(d + hc);
    let cm = chi2(d - hc);
    let curv = (cp - 2.0 * c0 + cm) / (hc * hc);
    // an infinite χ² on either side (no fluid state there) is no curvature:
    // NaN, not an error of 0
    let sigma_curvature = if !(cp.is_finite() && cm.is_finite()) {
        f64::NAN
    } else if curv > 0.0 {
        (2.0 * s2 / curv).sqrt()
    } else {
        f64::INFINITY
    };
    if !sigma_gn.is_finite() {
        return Err(TheoryError::NonFinite(
            "D uncertainty (data insensitive to D?)",
        ));
    }
    Ok(DFit {
        d,
        sigma_gn,
        sigma_curvature,
        chi2: c0,
        dof,
        reduced_chi2: c0 / dof as f64,
        scaled,
        tau: sol.tau,
        v_top: sol.v_top,
        evaluations: evals.get(),
    })
}

/// The data and the D range of a fit: finite series with their errors, at
/// least two points, 0 < d_min < d_max; returns the number of points.
fn check_fit_input(data: &ProfileData, opts: &FitOptions) -> TheoryResult<usize> {
    check_series("rho", &data.y_rho, &data.rho, &data.rho_err)?;
    check_series("vx", &data.y_vx, &data.vx, &data.vx_err)?;
    let npts = data.rho.len() + data.vx.len();
    if npts < 2 {
        return Err(TheoryError::InvalidInput(
            "need at least 2 data points to fit D".into(),
        ));
    }
    if !(opts.d_min > 0.0 && opts.d_max > opts.d_min && opts.d_max.is_finite()) {
        return Err(TheoryError::InvalidParam {
            name: "d_min",
            value: opts.d_min,
            reason: "need 0 < d_min < d_max",
        });
    }
    Ok(npts)
}

/// The D of least `chi2` in [d_min, d_max]: a scan of `opts.scan` points
/// evenly in ln D, then Brent's method in ln D between the neighbours of
/// the scan's best (an infinite χ², no fluidized solution, counts as
/// 1e300); an error when no D has a solution or the least lies on an edge
/// of the range.
fn minimise_log_d(chi2: &dyn Fn(f64) -> f64, opts: &FitOptions) -> TheoryResult<f64> {
    let (l0, l1) = (opts.d_min.ln(), opts.d_max.ln());
    let k = opts.scan.max(3);
    let grid: Vec<f64> = (0..k)
        .map(|i| l0 + (l1 - l0) * i as f64 / (k - 1) as f64)
        .collect();
    let vals: Vec<f64> = grid.iter().map(|&l| chi2(l.exp())).collect();
    let (ib, best) = vals
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or(TheoryError::NoBracket("χ²(D) minimum"))?;
    if !best.is_finite() {
        return Err(TheoryError::NoSolution(
            "no fluidized model solution anywhere in [d_min, d_max]".into(),
        ));
    }
    let a = grid[ib.saturating_sub(1)];
    let b = grid[(ib + 1).min(k - 1)];
    let (ld, _) = brent_min(
        |l| {
            let c = chi2(l.exp());
            if c.is_finite() {
                c
            } else {
                1e300
            }
        },
        a,
        b,
        1e-7,
        200,
    )?;
    // a minimum on the edge of the range is the range, not a fit
    if (ld - l0).abs() < 1e-6 || (l1 - ld).abs() < 1e-6 {
        return Err(TheoryError::NoSolution(format!(
            "χ²(D) is smallest at the edge of [{}, {}]: the data want D outside the range",
            opts.d_min, opts.d_max
        )));
    }
    Ok(ld.exp())
}

#[cfg(test)]
mod tests {
    use super::super::layer::LayerParams;
    use super::super::model::ModelParams;
    use super::super::numeric::Rng;
    use super::*;

    /// A warm-started solve is the cold one, near and far along D: both
    /// stop at a residual below 1e-10 (LayerParams::tol), so two converged
    /// solutions of the one state agree to about that; 1e-9 allows the
    /// layer's conditioning (seen: 3e-14 in ρ, 6e-14 in τ).
    #[test]
    fn warm_started_solves_are_the_cold_ones() {
        let model = ModelParams {
            q_exp: 2.85,
            q_inner_exp: Some(1.316),
            ..Default::default()
        };
        let geom = LayerParams::default();
        let template = Layer::new(model, geom, 50.0, 1.0).unwrap();
        let drive = Drive::Velocity(5.0);
        for path in [[5.0, 6.0, 5.5], [0.01, 1000.0, 30.0]] {
            let warm = WarmStart::default();
            for d in path {
                let w = warm.model_at(&template, drive, d).unwrap();
                let c = model_at(&template, drive, d).unwrap();
                assert_eq!(w.branch, c.branch, "D = {d}");
                let drho = w.rho.iter().zip(&c.rho).map(|(a, b)| (a - b).abs());
                assert!(drho.fold(0.0, f64::max) < 1e-9, "ρ at D = {d}");
                assert!((w.tau - c.tau).abs() < 1e-9 * c.tau, "τ at D = {d}");
            }
        }
    }

    #[test]
    fn recovers_d_from_noisy_synthetic_profiles() {
        let geom = LayerParams {
            n: 201,
            ..Default::default()
        };
        let template = Layer::new(ModelParams::default(), geom, 50.0, 1.0).unwrap();
        let d_true = 5.0;
        let v = 5.0;
        let truth = model_at(&template, Drive::Velocity(v), d_true).unwrap();
        let mut rng = Rng::new(42);
        let (sr, sv) = (0.02, 0.05);
        let mut data = ProfileData::default();
        for k in 0..40 {
            let y = 40.0 + 1.5 * k as f64;
            data.y_rho.push(y);
            data.rho
                .push(interp_linear(&truth.y, &truth.rho, y) + sr * rng.normal());
            data.y_vx.push(y);
            data.vx
                .push(interp_linear(&truth.y, &truth.vx, y) + sv * rng.normal());
        }
        data.rho_err = Some(vec![sr; 40]);
        data.vx_err = Some(vec![sv; 40]);
        let fit = fit_d(&template, Drive::Velocity(v), &data, &FitOptions::default()).unwrap();
        assert!((fit.d - d_true).abs() < 3.0 * fit.sigma_gn, "{fit:?}");
        assert!(fit.sigma_gn < 0.5 && fit.sigma_gn > 0.0, "{fit:?}");
        assert!(
            (fit.sigma_curvature / fit.sigma_gn - 1.0).abs() < 0.3,
            "{fit:?}"
        );
        assert!(fit.reduced_chi2 > 0.5 && fit.reduced_chi2 < 2.0, "{fit:?}");
        // without error bars: scaled by the scatter, same D
        data.rho_err = None;
        data.vx_err = None;
        let fit2 = fit_d(&template, Drive::Velocity(v), &data, &FitOptions::default()).unwrap();
        assert!(
            fit2.scaled && (fit2.d - d_true).abs() < 3.0 * fit2.sigma_gn,
            "{fit2:?}"
        );
    }
}
