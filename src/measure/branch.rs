//! The fluid branch of the Letter's F, ρ−(δ), and its bounded fit for
//! (ρ*, A, δ*) (docs/calibration.md §3.3): a grid of starts, the best one
//! inside the bounds (ρ* ∈ (0, 1], A ∈ (0, 10⁴], δ* in the jam bracket), a
//! parameter held at its bound when none is inside. The calibration
//! (`crate::calibrate::relations`, with its profiles) and the quick report
//! (`super::fit::fit_fluid_branch`) fit F with it.

use super::stats::Estimate;
use crate::fit::{best_of, least_squares, FitResult, Fitted, FnModel, Held, Model, NoFit, Point};

/// The fluid branch of F: ρ−(δ) = ρ*(1 − sqrt(1 − e^{−A(δ²−δ*²)})) for δ ≥ δ*
/// (below δ* it is continued by its end value ρ*, which the bounded δ*
/// keeps away from the data).
pub fn branch_model() -> impl Model {
    FnModel::new(&["rho_star", "A", "delta_star"], |d: f64, p: &[f64]| {
        if p[1] <= 0.0 {
            return f64::NAN;
        }
        let s = (-p[1] * (d * d - p[2] * p[2])).exp();
        if s >= 1.0 {
            p[0]
        } else {
            p[0] * (1.0 - (1.0 - s).sqrt())
        }
    })
}

/// Bounds of F's parameters: ρ* ∈ (0, 1], A ∈ (0, 10⁴], δ* in the jam bracket.
pub fn branch_bounds(bracket: (f64, f64)) -> [(f64, f64); 3] {
    [(1e-6, 1.0), (1e-6, 1e4), bracket]
}

fn inside(p: &[Estimate], bounds: &[(f64, f64); 3]) -> bool {
    p.iter()
        .zip(bounds)
        .all(|(e, (lo, hi))| e.mean >= *lo && e.mean <= *hi)
}

/// F's (ρ*, A, δ*) fitted to fluid-branch points with δ* bounded by the jam
/// bracket. Unconstrained fits from a grid of starts; if none lands inside
/// the bounds, δ* is held at each end of the bracket and ρ* at 1 in turn
/// (an active bound), and the best constrained fit is returned with the held
/// parameter's error NaN.
pub fn fit_branch(points: &[Point], bracket: (f64, f64)) -> FitResult {
    fit_branch_from(points, bracket, None)
}

/// [`fit_branch`] with one more start (where a profile scan found a lower
/// χ² than the fit from the grid of starts, or the full data's minimum for
/// a leave-one-seed-out refit).
pub fn fit_branch_from(points: &[Point], bracket: (f64, f64), extra: Option<&[f64]>) -> FitResult {
    let m = branch_model();
    let bounds = branch_bounds(bracket);
    let w = bracket.1 - bracket.0;
    let mut fits = Vec::new();
    for ds in [0.25, 0.5, 0.75] {
        for rs in [0.5, 0.8] {
            for a in [10.0, 25.0, 60.0] {
                fits.push(least_squares(&m, points, &[rs, a, bracket.0 + ds * w]));
            }
        }
    }
    if let Some(p0) = extra {
        fits.push(least_squares(&m, points, p0));
    }
    let interior: Vec<FitResult> = fits
        .into_iter()
        .filter(|f| f.as_ref().is_ok_and(|f| inside(&f.params, &bounds)))
        .collect();
    if !interior.is_empty() {
        return best_of(interior);
    }
    let mut held = Vec::new();
    for (k, v) in [(2, bracket.0), (2, bracket.1), (0, 1.0)] {
        held.push(fit_held(&m, points, k, v, &bounds, extra));
    }
    best_of(held).map_err(|e| NoFit::new(format!("no fit inside the bounds: {}", e.reason)))
}

/// A fit with parameter `k` held at `value`, reported with all three names.
fn fit_held<M: Model>(
    m: &M,
    points: &[Point],
    k: usize,
    value: f64,
    bounds: &[(f64, f64); 3],
    extra: Option<&[f64]>,
) -> FitResult {
    let held = Held { model: m, k, value };
    let mut starts = vec![[0.6, 25.0, value], [0.9, 10.0, value], [0.5, 60.0, value]];
    if let Some(&[r, a, d]) = extra {
        starts.push([r, a, d]);
    }
    let fits = starts
        .iter()
        .map(|s| least_squares(&held, points, &held.others(s)))
        .collect();
    let f = best_of(fits)?;
    let mut params = f.params.clone();
    params.insert(
        k,
        Estimate {
            mean: value,
            err: f64::NAN,
        },
    );
    if !inside(&params, bounds) {
        return Err(NoFit::new("the constrained fit leaves the bounds too"));
    }
    Ok(Fitted {
        names: m.names(),
        params,
        covariance: Vec::new(),
        dof: f.dof,
        held: Some(k),
        method: format!(
            "{} with {} held at its bound {value}",
            f.method,
            m.names()[k]
        ),
        ..f
    })
}
