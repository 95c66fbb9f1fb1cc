//! The fitting core: weighted least squares that say whether they worked.
//!
//! Owns: the data point with errors in x and y ([`Point`]), the model
//! interface ([`Model`]), the minimisers (Levenberg–Marquardt from the
//! `levenberg-marquardt` crate, MINPACK's trust-region method; Brent on one
//! parameter), the covariance and the profile-likelihood interval. Knows
//! nothing of grains, stops or the Letter (docs/calibration.md §1).
//!
//! Rules, each tested in this module:
//! - The objective is the effective-variance χ²,
//!   `χ²(p) = Σ_i (y_i − f(x_i; p))² / (σ_yi² + (∂f/∂x σ_xi)²)`, and the
//!   minimiser's residuals and Jacobian are those of that same function
//!   (σ_i depends on p and is differentiated with it), so a step the
//!   minimiser accepts lowers the χ² that is reported.
//! - A fit returns [`Fitted`] only when the minimiser reports convergence,
//!   every parameter and the χ² are finite, the data outnumber the
//!   parameters and the covariance exists; otherwise [`NoFit`] with the
//!   reason, never the start value as a result.
//! - Errors: `sqrt(diag(JᵀJ)⁻¹)` at the minimum, multiplied by
//!   `sqrt(χ²/ν)` when χ²/ν > 1 (the model does not describe the data within
//!   their errors: the scatter sets the uncertainty). [`profile_interval`]
//!   gives the Δχ² = s² interval where the χ² surface is not parabolic.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{storage::Owned, DMatrix, DVector, Dyn};

use crate::measure::stats::Estimate;

/// One data point (x ± σx, y ± σy).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Point {
    /// Abscissa.
    pub x: Estimate,
    /// Ordinate.
    pub y: Estimate,
}

/// Smallest error admitted on a point: a point quoted with zero error
/// (e.g. ρ = 1 exactly) would otherwise get infinite weight.
pub const ERR_FLOOR: f64 = 1e-6;

/// A model y = f(x; p).
pub trait Model {
    /// Parameter names, in the order of `p`.
    fn names(&self) -> Vec<String>;
    /// The model at x (NaN outside its domain).
    fn eval(&self, x: f64, p: &[f64]) -> f64;
}

/// A model from a closure and its parameter names.
pub struct FnModel<F: Fn(f64, &[f64]) -> f64> {
    names: Vec<String>,
    f: F,
}

impl<F: Fn(f64, &[f64]) -> f64> FnModel<F> {
    /// Wrap `f` with the names of its parameters.
    pub fn new(names: &[&str], f: F) -> Self {
        FnModel {
            names: names.iter().map(|s| s.to_string()).collect(),
            f,
        }
    }
}

impl<F: Fn(f64, &[f64]) -> f64> Model for FnModel<F> {
    fn names(&self) -> Vec<String> {
        self.names.clone()
    }
    fn eval(&self, x: f64, p: &[f64]) -> f64 {
        (self.f)(x, p)
    }
}

/// A converged fit.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fitted {
    /// Parameter names.
    pub names: Vec<String>,
    /// Best values with standard errors (scaled by sqrt(χ²/ν) when > 1).
    pub params: Vec<Estimate>,
    /// Covariance of the parameters (unscaled, row-major).
    pub covariance: Vec<Vec<f64>>,
    /// χ² at the minimum.
    pub chi2: f64,
    /// Degrees of freedom: points − parameters.
    pub dof: usize,
    /// Points used.
    pub n: usize,
    /// The minimiser that converged.
    pub method: String,
    /// A parameter held at a bound (an active constraint), not fitted: its
    /// value is the bound and its error NaN.
    pub held: Option<usize>,
    /// Objective evaluations.
    pub evaluations: usize,
}

impl Fitted {
    /// χ²/ν.
    pub fn chi2_red(&self) -> f64 {
        self.chi2 / self.dof as f64
    }

    /// The error scale s = max(1, sqrt(χ²/ν)).
    pub fn scale(&self) -> f64 {
        self.chi2_red().max(1.0).sqrt()
    }

    /// Parameter by name.
    pub fn param(&self, name: &str) -> Option<Estimate> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|k| self.params[k])
    }

    /// Probability of a χ² at least this large for a correct model.
    pub fn p_value(&self) -> f64 {
        chi2_sf(self.chi2, self.dof)
    }
}

/// Why a fit produced no result.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NoFit {
    /// The reason, in words.
    pub reason: String,
}

impl NoFit {
    /// A failure with this reason.
    pub fn new(reason: impl Into<String>) -> Self {
        NoFit {
            reason: reason.into(),
        }
    }
}

impl std::fmt::Display for NoFit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "no fit: {}", self.reason)
    }
}

/// A fit's outcome.
pub type FitResult = Result<Fitted, NoFit>;

fn sigma<M: Model>(model: &M, pt: &Point, p: &[f64]) -> f64 {
    let sx = pt.x.err.max(0.0);
    let slope = if sx > 0.0 {
        let h = 1e-6 * pt.x.mean.abs().max(1e-3);
        (model.eval(pt.x.mean + h, p) - model.eval(pt.x.mean - h, p)) / (2.0 * h)
    } else {
        0.0
    };
    let s2 = pt.y.err.powi(2) + (slope * sx).powi(2);
    if s2.is_finite() {
        s2.sqrt().max(ERR_FLOOR)
    } else {
        pt.y.err.max(ERR_FLOOR)
    }
}

/// Weighted residuals r_i(p) = (y_i − f(x_i; p)) / σ_i(p) (effective variance).
pub fn residuals<M: Model>(model: &M, points: &[Point], p: &[f64]) -> Vec<f64> {
    points
        .iter()
        .map(|pt| (pt.y.mean - model.eval(pt.x.mean, p)) / sigma(model, pt, p))
        .collect()
}

/// χ²(p) of the effective-variance objective.
pub fn chi2<M: Model>(model: &M, points: &[Point], p: &[f64]) -> f64 {
    residuals(model, points, p).iter().map(|r| r * r).sum()
}

/// Jacobian of [`residuals`] by central differences (σ differentiated
/// too); one-sided where one neighbour leaves the model's domain.
fn jacobian<M: Model>(model: &M, points: &[Point], p: &[f64]) -> DMatrix<f64> {
    let (n, m) = (points.len(), p.len());
    let mut j = DMatrix::zeros(n, m);
    let r0 = residuals(model, points, p);
    let mut hi = p.to_vec();
    let mut lo = p.to_vec();
    for k in 0..m {
        let h = 1e-6 * p[k].abs().max(1e-4);
        hi[k] = p[k] + h;
        lo[k] = p[k] - h;
        let (rh, rl) = (residuals(model, points, &hi), residuals(model, points, &lo));
        for i in 0..n {
            j[(i, k)] = match (rh[i].is_finite(), rl[i].is_finite()) {
                (true, true) => (rh[i] - rl[i]) / (2.0 * h),
                (true, false) => (rh[i] - r0[i]) / h,
                (false, true) => (r0[i] - rl[i]) / h,
                (false, false) => f64::NAN,
            };
        }
        hi[k] = p[k];
        lo[k] = p[k];
    }
    j
}

/// Residual given to the minimiser where the model is not finite: a trial
/// step out of the model's domain then costs more than any step inside it,
/// and the trust region shrinks instead of the minimisation aborting.
const OUTSIDE: f64 = 1e150;

struct Problem<'a, M: Model> {
    model: &'a M,
    points: &'a [Point],
    p: DVector<f64>,
    evaluations: usize,
}

impl<M: Model> LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_, M> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.p.copy_from(x);
    }
    fn params(&self) -> DVector<f64> {
        self.p.clone()
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        let r = residuals(self.model, self.points, self.p.as_slice());
        Some(DVector::from_iterator(
            r.len(),
            r.into_iter()
                .map(|x| if x.is_finite() { x } else { OUTSIDE }),
        ))
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let j = jacobian(self.model, self.points, self.p.as_slice());
        j.iter().all(|x| x.is_finite()).then_some(j)
    }
}

/// Covariance (JᵀJ)⁻¹ at p, or why it does not exist.
fn covariance<M: Model>(model: &M, points: &[Point], p: &[f64]) -> Result<DMatrix<f64>, NoFit> {
    let j = jacobian(model, points, p);
    let jtj = j.transpose() * &j;
    let cov = jtj
        .clone()
        .try_inverse()
        .ok_or_else(|| NoFit::new("singular JᵀJ: the data do not determine every parameter"))?;
    let ok = (0..p.len()).all(|k| cov[(k, k)].is_finite() && cov[(k, k)] > 0.0);
    if !ok {
        return Err(NoFit::new(
            "non-positive variance: the data do not determine every parameter",
        ));
    }
    Ok(cov)
}

fn fitted<M: Model>(
    model: &M,
    points: &[Point],
    p: &[f64],
    method: &str,
    evaluations: usize,
) -> FitResult {
    let c = chi2(model, points, p);
    if !c.is_finite() || p.iter().any(|x| !x.is_finite()) {
        return Err(NoFit::new("non-finite parameters or χ² at the minimum"));
    }
    let cov = covariance(model, points, p)?;
    let dof = points.len() - p.len();
    let scale = (c / dof as f64).max(1.0).sqrt();
    let m = p.len();
    Ok(Fitted {
        names: model.names(),
        params: (0..m)
            .map(|k| Estimate {
                mean: p[k],
                err: cov[(k, k)].sqrt() * scale,
            })
            .collect(),
        covariance: (0..m)
            .map(|a| (0..m).map(|b| cov[(a, b)]).collect())
            .collect(),
        chi2: c,
        dof,
        n: points.len(),
        method: method.into(),
        held: None,
        evaluations,
    })
}

fn check_data(points: &[Point], m: usize) -> Result<(), NoFit> {
    if points.len() <= m {
        return Err(NoFit::new(format!(
            "{} points for {m} parameter(s): need more points than parameters",
            points.len()
        )));
    }
    if points
        .iter()
        .any(|p| !(p.x.mean.is_finite() && p.y.mean.is_finite() && p.y.err >= 0.0))
    {
        return Err(NoFit::new("a point has a non-finite value or error"));
    }
    Ok(())
}

/// Weighted least squares by Levenberg–Marquardt from `p0`.
pub fn least_squares<M: Model>(model: &M, points: &[Point], p0: &[f64]) -> FitResult {
    check_data(points, p0.len())?;
    if !chi2(model, points, p0).is_finite() {
        return Err(NoFit::new("the model is not finite at the start values"));
    }
    let problem = Problem {
        model,
        points,
        p: DVector::from_column_slice(p0),
        evaluations: 0,
    };
    // patience: at most 400 × (parameters + 1) evaluations (the crate's
    // default is 100); the fits here have 1–3 parameters and converge in
    // tens, so the limit only stops a fit that wanders, which then fails
    let (solved, report) = LevenbergMarquardt::new()
        .with_patience(400)
        .minimize(problem);
    if !report.termination.was_successful() {
        return Err(NoFit::new(format!(
            "Levenberg–Marquardt did not converge: {:?}",
            report.termination
        )));
    }
    let p: Vec<f64> = solved.p.iter().copied().collect();
    fitted(
        model,
        points,
        &p,
        "levenberg-marquardt",
        report.number_of_evaluations + solved.evaluations,
    )
}

/// The converged fit of smallest χ² (or the first failure).
pub fn best_of(fits: Vec<FitResult>) -> FitResult {
    let mut best: Option<Fitted> = None;
    let mut first_err = None;
    for f in fits {
        match f {
            Ok(f) if best.as_ref().is_none_or(|b| f.chi2 < b.chi2) => best = Some(f),
            Ok(_) => {}
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    best.ok_or_else(|| first_err.unwrap_or_else(|| NoFit::new("no start value")))
}

/// One-parameter least squares on [lo, hi]: a scan of `scan` points (log-
/// spaced when `log`), then Brent around the best. A minimum on the edge of
/// the range is a failure (the data want a value outside it).
pub fn least_squares_1d<M: Model>(
    model: &M,
    points: &[Point],
    lo: f64,
    hi: f64,
    log: bool,
) -> FitResult {
    check_data(points, 1)?;
    let at = |t: f64| if log { t.exp() } else { t };
    let (t0, t1) = if log { (lo.ln(), hi.ln()) } else { (lo, hi) };
    let scan = 61;
    let ts: Vec<f64> = (0..scan)
        .map(|i| t0 + (t1 - t0) * i as f64 / (scan - 1) as f64)
        .collect();
    let f = |t: f64| {
        let c = chi2(model, points, &[at(t)]);
        if c.is_finite() {
            c
        } else {
            f64::INFINITY
        }
    };
    let vals: Vec<f64> = ts.iter().map(|&t| f(t)).collect();
    let (ib, best) = vals
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, v)| (i, *v))
        .ok_or_else(|| NoFit::new("empty scan"))?;
    if !best.is_finite() {
        return Err(NoFit::new("χ² not finite anywhere in the range"));
    }
    if ib == 0 || ib == scan - 1 {
        return Err(NoFit::new(format!(
            "χ² is smallest at the edge of [{lo}, {hi}]: the data put the parameter outside the range"
        )));
    }
    let mut brent_evals = 0;
    let counted = |t: f64| {
        brent_evals += 1;
        f(t)
    };
    let (tmin, _) = crate::theory::numeric::brent_min(counted, ts[ib - 1], ts[ib + 1], 1e-12, 200)
        .map_err(|e| NoFit::new(format!("Brent: {e}")))?;
    fitted(
        model,
        points,
        &[at(tmin)],
        "scan + brent",
        scan + brent_evals,
    )
}

/// The interval of parameter `k` where χ² − χ²_min ≤ s² (s = the fit's
/// error scale), the other parameters re-minimised at each trial value
/// (profile likelihood). Searches within [lo, hi]; an end that the χ² does
/// not reach is returned as the bound itself with `false`.
pub fn profile_interval<M: Model>(
    model: &M,
    points: &[Point],
    fit: &Fitted,
    k: usize,
    lo: f64,
    hi: f64,
) -> ((f64, bool), (f64, bool)) {
    let best: Vec<f64> = fit.params.iter().map(|e| e.mean).collect();
    let target = fit.chi2 + fit.scale().powi(2);
    let profile = |v: f64| -> f64 {
        let mut p = best.clone();
        p[k] = v;
        if best.len() == 1 {
            return chi2(model, points, &p);
        }
        let fixed = Held { model, k, value: v };
        least_squares(&fixed, points, &fixed.others(&best)).map_or(f64::INFINITY, |f| f.chi2)
    };
    let side = |end: f64| -> (f64, bool) {
        let c = profile(end);
        if c.is_finite() && c < target {
            return (end, false);
        }
        let (mut a, mut b) = (best[k], end);
        for _ in 0..60 {
            let m = 0.5 * (a + b);
            if profile(m) < target {
                a = m;
            } else {
                b = m;
            }
        }
        (0.5 * (a + b), true)
    };
    (side(lo), side(hi))
}

/// The profile likelihood of one parameter scanned over a grid of its
/// bounds (the χ² surface may have several minima, which the bisection of
/// [`profile_interval`] would not see).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProfileScan {
    /// (value, profile χ²) at each grid value (the best fit's among them);
    /// the χ² is infinite where no
    /// fit of the other parameters converged inside their bounds.
    pub grid: Vec<(f64, f64)>,
    /// The χ² level of the interval: the smallest χ² (of the fit or the
    /// grid) plus s², s the fit's error scale.
    pub level: f64,
    /// The hull of the values under `level`: its ends found by bisection
    /// between the outermost grid values under the level and the next ones
    /// (a bound where the level is not crossed inside the bounds).
    pub interval: (f64, f64),
    /// Separate runs of grid values under `level`: more than one means
    /// minima that the data do not tell apart.
    pub runs: usize,
    /// All parameters at the grid value of smallest χ² when that is below
    /// the fit's (the fit missed a better minimum; a refit can start here).
    pub lower: Option<Vec<f64>>,
}

/// [`ProfileScan`] of parameter `k` of `fit` over `n` values spanning
/// `bounds[k]` (logarithmically when it spans more than two decades) and
/// the best value, the
/// other parameters re-minimised inside their `bounds` at each value: from
/// the neighbouring grid value's solution outwards from the best fit, and
/// with a parameter that leaves its bounds held on the bound it crossed.
pub fn profile_scan<M: Model>(
    model: &M,
    points: &[Point],
    fit: &Fitted,
    k: usize,
    bounds: &[(f64, f64)],
    n: usize,
) -> ProfileScan {
    let pr = Profile {
        model,
        points,
        k,
        bounds,
    };
    let best: Vec<f64> = fit.params.iter().map(|e| e.mean).collect();
    // the best value is a grid value: a minimum narrower than the grid's
    // step still has its run
    let mut values = pr.grid(n);
    let start = values.partition_point(|&v| v < best[k]);
    values.insert(start, best[k]);
    let (chi, sol) = pr.walk(&values, start, &best, fit.chi2);
    let floor = chi.iter().copied().fold(fit.chi2, f64::min);
    let level = floor + fit.scale().powi(2);
    let lower = (floor < fit.chi2 - 1e-9 * fit.chi2.max(1.0))
        .then(|| chi.iter().position(|&c| c == floor))
        .flatten()
        .and_then(|i| {
            let mut p = sol[i].clone()?;
            p.insert(k, values[i]);
            Some(p)
        });
    let n = values.len();
    let under: Vec<usize> = (0..n).filter(|&i| chi[i] <= level).collect();
    let runs =
        under.windows(2).filter(|w| w[1] != w[0] + 1).count() + usize::from(!under.is_empty());
    let edge = |inner: usize, outer: Option<usize>| pr.edge(&values, &sol, level, inner, outer);
    let interval = match (under.first(), under.last()) {
        (Some(&f), Some(&l)) => (
            edge(f, f.checked_sub(1)),
            edge(l, (l + 1 < n).then_some(l + 1)),
        ),
        _ => (best[k], best[k]),
    };
    ProfileScan {
        grid: values.into_iter().zip(chi).collect(),
        level,
        interval,
        runs,
        lower,
    }
}

/// Parameter `k` of `model` profiled over `points` inside `bounds`.
struct Profile<'a, M: Model> {
    model: &'a M,
    points: &'a [Point],
    k: usize,
    bounds: &'a [(f64, f64)],
}

impl<M: Model> Profile<'_, M> {
    /// `n` values across parameter k's bounds: evenly in the logarithm when
    /// they are positive and span more than a factor 100, else evenly.
    fn grid(&self, n: usize) -> Vec<f64> {
        let (lo, hi) = self.bounds[self.k];
        let log = lo > 0.0 && hi / lo > 100.0;
        (0..n)
            .map(|i| {
                let t = i as f64 / (n - 1).max(1) as f64;
                if log {
                    lo * (hi / lo).powf(t)
                } else {
                    lo + t * (hi - lo)
                }
            })
            .collect()
    }

    /// The other parameters of `p` (parameter k left out).
    fn rest(&self, p: &[f64]) -> Vec<f64> {
        Held {
            model: self.model,
            k: self.k,
            value: 0.0,
        }
        .others(p)
    }

    /// The profile χ² and the other parameters at every grid value, walking
    /// away from the best fit's (`values[start]`, χ² `chi2`) both ways, each
    /// fit started from its neighbour's solution or the best fit's,
    /// whichever ends lower (infinite where neither converged).
    fn walk(
        &self,
        values: &[f64],
        start: usize,
        best: &[f64],
        chi2: f64,
    ) -> (Vec<f64>, Vec<Option<Vec<f64>>>) {
        let n = values.len();
        let mut chi = vec![f64::INFINITY; n];
        let mut sol: Vec<Option<Vec<f64>>> = vec![None; n];
        chi[start] = chi2;
        sol[start] = Some(self.rest(best));
        let at = |v: f64, p0: &[f64]| {
            [p0.to_vec(), self.rest(best)]
                .iter()
                .filter_map(|p0| bounded_held(self.model, self.points, self.k, v, self.bounds, p0))
                .min_by(|a, b| a.0.total_cmp(&b.0))
        };
        for dir in [-1i64, 1] {
            let mut prev = self.rest(best);
            let mut i = start as i64 + dir;
            while (0..n as i64).contains(&i) {
                if let Some((c, p)) = at(values[i as usize], &prev) {
                    chi[i as usize] = c;
                    prev = p.clone();
                    sol[i as usize] = Some(p);
                }
                i += dir;
            }
        }
        (chi, sol)
    }

    /// An end of the hull under `level`: bisection from grid value `inner`
    /// towards the one beyond it (`outer`; none: the bound), each fit from
    /// the solution at `inner`.
    fn edge(
        &self,
        values: &[f64],
        sol: &[Option<Vec<f64>>],
        level: f64,
        inner: usize,
        outer: Option<usize>,
    ) -> f64 {
        let (Some(o), Some(p0)) = (outer, sol[inner].as_ref()) else {
            return values[inner];
        };
        let (mut a, mut b) = (values[inner], values[o]);
        for _ in 0..24 {
            let m = 0.5 * (a + b);
            let c = bounded_held(self.model, self.points, self.k, m, self.bounds, p0);
            if c.is_some_and(|(c, _)| c <= level) {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    }
}

/// χ² and the other parameters (in order, `k` left out) of the best fit
/// with parameter `k` held at `v`, from `p0`, inside `bounds`: a parameter
/// that the free fit takes out of its bounds is held on the bound it
/// crossed and the rest refitted; `None` if that fails too.
fn bounded_held<M: Model>(
    model: &M,
    points: &[Point],
    k: usize,
    v: f64,
    bounds: &[(f64, f64)],
    p0: &[f64],
) -> Option<(f64, Vec<f64>)> {
    let held = Held { model, k, value: v };
    let others: Vec<usize> = (0..bounds.len()).filter(|&i| i != k).collect();
    let inside = |p: &[f64]| {
        p.iter()
            .zip(&others)
            .all(|(x, &i)| *x >= bounds[i].0 && *x <= bounds[i].1)
    };
    let f = least_squares(&held, points, p0).ok()?;
    let p: Vec<f64> = f.params.iter().map(|e| e.mean).collect();
    if inside(&p) {
        return Some((f.chi2, p));
    }
    let mut best: Option<(f64, Vec<f64>)> = None;
    for (j, (&x, &i)) in p.iter().zip(&others).enumerate() {
        let edge = if x < bounds[i].0 {
            bounds[i].0
        } else if x > bounds[i].1 {
            bounds[i].1
        } else {
            continue;
        };
        let twice = Held {
            model: &held,
            k: j,
            value: edge,
        };
        let Some(g) = least_squares(&twice, points, &twice.others(p0)).ok() else {
            continue;
        };
        let mut q: Vec<f64> = g.params.iter().map(|e| e.mean).collect();
        q.insert(j, edge);
        if inside(&q) && best.as_ref().is_none_or(|b| g.chi2 < b.0) {
            best = Some((g.chi2, q));
        }
    }
    best
}

/// A model with parameter `k` held at `value` (the profile likelihood, and
/// fits with a parameter on its bound); its parameters are the others.
pub struct Held<'a, M: Model> {
    /// The full model.
    pub model: &'a M,
    /// Index of the held parameter.
    pub k: usize,
    /// Its value.
    pub value: f64,
}

impl<M: Model> Held<'_, M> {
    /// A full parameter vector `p` without the held one: this model's
    /// parameters.
    pub fn others(&self, p: &[f64]) -> Vec<f64> {
        p.iter()
            .enumerate()
            .filter(|&(i, _)| i != self.k)
            .map(|(_, x)| *x)
            .collect()
    }
}

impl<M: Model> Model for Held<'_, M> {
    fn names(&self) -> Vec<String> {
        let mut n = self.model.names();
        n.remove(self.k);
        n
    }
    /// The full model at `p` with the held value inserted at `k`: on the
    /// stack up to `HELD_STACK` parameters (an allocation per point and
    /// iteration was a fifth of `cargo xtask calibrate`'s time).
    fn eval(&self, x: f64, p: &[f64]) -> f64 {
        let n = p.len() + 1;
        let fill = |full: &mut [f64]| {
            full[..self.k].copy_from_slice(&p[..self.k]);
            full[self.k] = self.value;
            full[self.k + 1..].copy_from_slice(&p[self.k..]);
        };
        if n <= HELD_STACK {
            let mut full = [0.0; HELD_STACK];
            fill(&mut full[..n]);
            self.model.eval(x, &full[..n])
        } else {
            let mut full = vec![0.0; n];
            fill(&mut full);
            self.model.eval(x, &full)
        }
    }
}

/// Parameters of a [`Held`] model's full vector kept on the stack.
const HELD_STACK: usize = 16;

/// Survival function of the χ² distribution with `dof` degrees of freedom,
/// P(X ≥ x), by the regularised upper incomplete gamma function Q(ν/2, x/2)
/// (series for x < a + 1, continued fraction otherwise; Numerical Recipes §6.2).
pub fn chi2_sf(x: f64, dof: usize) -> f64 {
    if dof == 0 || !x.is_finite() {
        return f64::NAN;
    }
    let a = dof as f64 / 2.0;
    let x = x / 2.0;
    if x <= 0.0 {
        return 1.0;
    }
    let lna = ln_gamma(a);
    if x < a + 1.0 {
        let (mut sum, mut term, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..500 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        1.0 - sum * (-x + a * x.ln() - lna).exp()
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..500 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        (-x + a * x.ln() - lna).exp() * h
    }
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7, n = 9; |error| < 1e-13 on the half-integers used here).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    let x = x - 1.0;
    let mut s = G[0];
    for (i, g) in G.iter().enumerate().skip(1) {
        s += g / (x + i as f64);
    }
    let t = x + 7.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + s.ln()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// A held model passes the full vector, the held value at its index,
    /// on the stack and beyond it (a weighted sum tells every position).
    #[test]
    fn held_model_inserts_the_held_value_at_its_index() {
        for n in [1, 3, HELD_STACK, HELD_STACK + 5] {
            let names: Vec<String> = (0..n).map(|i| format!("p{i}")).collect();
            let names: Vec<&str> = names.iter().map(String::as_str).collect();
            let full = FnModel::new(&names, |x, p: &[f64]| {
                p.iter().enumerate().map(|(i, v)| v * (i as f64 + x)).sum()
            });
            let p: Vec<f64> = (0..n).map(|i| 1.5 + i as f64 * 0.25).collect();
            for k in 0..n {
                let held = Held {
                    model: &full,
                    k,
                    value: p[k],
                };
                let others = held.others(&p);
                assert_eq!(
                    held.eval(0.5, &others),
                    full.eval(0.5, &p),
                    "n = {n}, k = {k}"
                );
                assert_eq!(held.names().len(), n - 1);
            }
        }
    }

    fn gauss(rng: &mut SplitMix64) -> f64 {
        // Box–Muller
        let u1 = rng.uniform().max(1e-300);
        let u2 = rng.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    fn power_law() -> impl Model {
        FnModel::new(&["a"], |r: f64, p: &[f64]| (1.0 - r).max(0.0).powf(p[0]))
    }

    fn data(
        rng: &mut SplitMix64,
        f: impl Fn(f64) -> f64,
        xs: &[f64],
        ex: f64,
        ey: f64,
    ) -> Vec<Point> {
        xs.iter()
            .map(|&x| {
                let xm = x + ex * gauss(rng);
                Point {
                    x: Estimate { mean: xm, err: ex },
                    y: Estimate {
                        mean: f(x) + ey * gauss(rng),
                        err: ey,
                    },
                }
            })
            .collect()
    }

    #[test]
    fn known_parameters_are_recovered_within_their_errors_from_several_starts() {
        // q_y-like law (1 − x^c)^b with errors in x and y; 200 data sets,
        // each fitted from three start values: the pulls have mean ≈ 0 and sd ≈ 1
        // the exponents' domain is (0, ∞): NaN outside it
        let model = FnModel::new(&["c", "b"], |x: f64, p: &[f64]| {
            if p[0] > 0.0 && p[1] > 0.0 {
                (1.0 - x.max(0.0).powf(p[0])).max(0.0).powf(p[1])
            } else {
                f64::NAN
            }
        });
        let xs: Vec<f64> = (1..16).map(|k| k as f64 / 20.0).collect();
        let mut rng = SplitMix64::new(11);
        let mut pulls = [Vec::new(), Vec::new()];
        let mut failures = 0;
        for _ in 0..200 {
            let pts = data(
                &mut rng,
                |x| (1.0 - x.powf(1.2)).powf(1.9),
                &xs,
                0.004,
                0.01,
            );
            // a start in the flat corner (c small, b large: the model ≈ 0
            // everywhere) may fail, and must then say so rather than return
            // a value; every start that converges finds the same minimum
            let fits: Vec<Fitted> = [[1.0, 2.0], [2.0, 1.0], [0.6, 3.5]]
                .iter()
                .filter_map(|p0| least_squares(&model, &pts, p0).ok())
                .collect();
            failures += 3 - fits.len();
            assert!(fits.len() >= 2, "two of three starts failed");
            for f in &fits[1..] {
                for k in 0..2 {
                    let (a, b) = (f.params[k].mean, fits[0].params[k].mean);
                    assert!(
                        (a - b).abs() < 1e-5 * a.abs().max(1.0),
                        "start dependence {a} vs {b}"
                    );
                }
            }
            for (k, truth) in [1.2, 1.9].iter().enumerate() {
                let p = fits[0].params[k];
                pulls[k].push((p.mean - truth) / p.err);
            }
        }
        assert!(failures < 60, "{failures} of 600 fits failed");
        for (k, pl) in pulls.iter().enumerate() {
            let n = pl.len() as f64;
            let m = pl.iter().sum::<f64>() / n;
            let sd = (pl.iter().map(|p| (p - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            // 200 fits: mean pull within 3/sqrt(200) ≈ 0.21 (plus bias room) of 0, sd near 1
            assert!(m.abs() < 0.3, "param {k}: mean pull {m}");
            assert!((0.8..1.25).contains(&sd), "param {k}: pull sd {sd}");
        }
    }

    #[test]
    fn result_is_not_the_start_value_unless_the_data_put_it_there() {
        let mut rng = SplitMix64::new(3);
        let xs: Vec<f64> = (1..12).map(|k| k as f64 / 14.0).collect();
        let pts = data(&mut rng, |r| (1.0 - r).powf(1.7), &xs, 0.0, 0.005);
        for p0 in [0.5, 2.0, 10.0] {
            let f = least_squares(&power_law(), &pts, &[p0]).expect("fit");
            assert!(
                (f.params[0].mean - p0).abs() > 1e-3,
                "returned the start {p0}"
            );
            assert!(
                (f.params[0].mean - 1.7).abs() < 4.0 * f.params[0].err,
                "{f:?}"
            );
        }
        // exact data at the start value: the start value is the answer
        let exact: Vec<Point> = xs
            .iter()
            .map(|&r| Point {
                x: Estimate { mean: r, err: 0.0 },
                y: Estimate {
                    mean: (1.0 - r).powf(2.0),
                    err: 0.01,
                },
            })
            .collect();
        let f = least_squares(&power_law(), &exact, &[2.0]).expect("fit");
        assert!((f.params[0].mean - 2.0).abs() < 1e-6);
    }

    #[test]
    fn effective_variance_slope_fit_through_the_origin_is_the_exact_minimum() {
        // y = μ x with errors in x and y: the χ² is not quadratic in μ (σ
        // depends on μ); the fitted μ is a stationary point of that χ²
        let mut rng = SplitMix64::new(8);
        let xs: Vec<f64> = (1..10).map(|k| 0.1 * k as f64).collect();
        let pts = data(&mut rng, |x| 8.0 * x, &xs, 0.02, 0.05);
        let line = FnModel::new(&["mu"], |x: f64, p: &[f64]| p[0] * x);
        let f = least_squares(&line, &pts, &[10.0]).expect("fit");
        let g = least_squares_1d(&line, &pts, 0.1, 100.0, true).expect("1d");
        assert!(
            (f.params[0].mean - g.params[0].mean).abs() < 1e-6,
            "{f:?} {g:?}"
        );
        // the scan's 61 evaluations and Brent's own, counted (at most 200
        // iterations, and Brent closing in on a smooth minimum takes tens)
        assert!(g.evaluations > 61 && g.evaluations < 61 + 100, "{g:?}");
        let mu = f.params[0].mean;
        let h = 1e-5;
        let c = |m: f64| chi2(&line, &pts, &[m]);
        assert!(c(mu) <= c(mu + h) && c(mu) <= c(mu - h));
        assert!((mu - 8.0).abs() < 4.0 * f.params[0].err);
    }

    #[test]
    fn degenerate_data_report_failure() {
        // one point for one parameter
        let one = [Point {
            x: Estimate {
                mean: 0.3,
                err: 0.0,
            },
            y: Estimate {
                mean: 0.4,
                err: 0.01,
            },
        }];
        assert!(least_squares(&power_law(), &one, &[2.0]).is_err());
        // two parameters that only enter as a product: not determined
        let product = FnModel::new(&["u", "v"], |x: f64, p: &[f64]| p[0] * p[1] * x);
        let pts: Vec<Point> = (1..8)
            .map(|k| Point {
                x: Estimate {
                    mean: k as f64,
                    err: 0.0,
                },
                y: Estimate {
                    mean: 2.0 * k as f64,
                    err: 0.1,
                },
            })
            .collect();
        let e = least_squares(&product, &pts, &[1.0, 1.0]).expect_err("degenerate");
        assert!(e.reason.contains("determine"), "{e}");
        // all x equal: a slope through the origin is determined, a power law at x = 1 is not
        let flat: Vec<Point> = (0..6)
            .map(|_| Point {
                x: Estimate {
                    mean: 1.0,
                    err: 0.0,
                },
                y: Estimate {
                    mean: 0.0,
                    err: 0.01,
                },
            })
            .collect();
        assert!(least_squares(&power_law(), &flat, &[2.0]).is_err());
        // a 1-D minimum outside the range is a failure, not the range's edge
        let pts = data(
            &mut SplitMix64::new(1),
            |x| 50.0 * x,
            &[0.1, 0.2, 0.3, 0.4],
            0.0,
            0.01,
        );
        let line = FnModel::new(&["mu"], |x: f64, p: &[f64]| p[0] * x);
        assert!(least_squares_1d(&line, &pts, 1.0, 20.0, true).is_err());
    }

    #[test]
    fn profile_scan_sees_two_minima_and_a_single_one() {
        // y = p0² x + p1: p0 = ±1 fit equally well
        let m = FnModel::new(&["p0", "p1"], |x: f64, p: &[f64]| p[0] * p[0] * x + p[1]);
        let pts: Vec<Point> = (0..12)
            .map(|i| {
                let x = i as f64;
                let noise = [0.03, -0.02, 0.01, -0.04, 0.02, 0.0][i % 6];
                Point {
                    x: Estimate { mean: x, err: 0.0 },
                    y: Estimate {
                        mean: x + 0.5 + noise,
                        err: 0.05,
                    },
                }
            })
            .collect();
        let f = least_squares(&m, &pts, &[0.8, 0.0]).expect("fit");
        let bounds = [(-2.0, 2.0), (-10.0, 10.0)];
        let s = profile_scan(&m, &pts, &f, 0, &bounds, 41);
        assert_eq!(s.runs, 2, "{s:?}");
        assert!(s.interval.0 < -0.9 && s.interval.1 > 0.9, "{s:?}");
        // p1 has one minimum; its interval matches the bisection's
        let s = profile_scan(&m, &pts, &f, 1, &bounds, 41);
        assert_eq!(s.runs, 1, "{s:?}");
        let ((lo, _), (hi, _)) = profile_interval(&m, &pts, &f, 1, -10.0, 10.0);
        assert!(
            (s.interval.0 - lo).abs() < 1e-6 && (s.interval.1 - hi).abs() < 1e-6,
            "{s:?} {lo} {hi}"
        );
        // a bound the profile does not cross is the interval's end
        let tight = [(-2.0, 2.0), (0.5, 10.0)];
        let s = profile_scan(&m, &pts, &f, 1, &tight, 41);
        assert_eq!(s.interval.0, 0.5, "{s:?}");
    }

    #[test]
    fn profile_interval_matches_the_covariance_on_a_linear_model() {
        let mut rng = SplitMix64::new(5);
        let xs: Vec<f64> = (0..20).map(|k| k as f64 * 0.1).collect();
        let pts = data(&mut rng, |x| 1.0 + 2.0 * x, &xs, 0.0, 0.1);
        let line = FnModel::new(&["a", "b"], |x: f64, p: &[f64]| p[0] + p[1] * x);
        let f = least_squares(&line, &pts, &[0.0, 0.0]).expect("fit");
        for k in 0..2 {
            let ((lo, lo_ok), (hi, hi_ok)) = profile_interval(&line, &pts, &f, k, -10.0, 10.0);
            assert!(lo_ok && hi_ok);
            let half = 0.5 * (hi - lo);
            let e = f.params[k].err;
            assert!(
                (half - e).abs() < 1e-3 * e,
                "{k}: profile {half} vs covariance {e}"
            );
        }
    }

    #[test]
    fn chi2_survival_function_matches_tabulated_values() {
        // χ² tables: P(X ≥ 3.841) = 0.05 for ν = 1; P(X ≥ 18.307) = 0.05 for ν = 10;
        // ν = 2: exactly exp(−x/2)
        assert!((chi2_sf(3.841_458_8, 1) - 0.05).abs() < 1e-6);
        assert!((chi2_sf(18.307_038, 10) - 0.05).abs() < 1e-6);
        assert!((chi2_sf(1.3, 2) - (-0.65f64).exp()).abs() < 1e-12);
        assert!((chi2_sf(40.0, 3) - 1.066e-8).abs() < 1e-10);
    }
}
