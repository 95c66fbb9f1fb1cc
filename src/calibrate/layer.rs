//! The thick-layer prediction (docs/calibration.md §4): the continuum theory
//! with an engine's calibrated constants (or the Letter's) against that
//! engine's settled profiles ρ(y), Vx(y), D fitted for ρ alone, Vx alone and
//! jointly, each residual weighted by its own error.
//!
//! Owns the profile ensemble over seeds, the top-plate rule and the mapping
//! from constants to `theory::model::ModelParams`; the solver and the D fit
//! are `theory::layer` and `theory::fit`.

use super::{q_form, Calibration, Constant, QForm};
use crate::compare::ensemble::ensemble;
use crate::compare::layer_run::theory_layer;
use crate::measure::pipeline::StopRow;
use crate::measure::stats::Estimate;
use crate::theory::fit::{fit_d, Drive, FitOptions, ProfileData};
use crate::theory::layer::Layer;
use crate::theory::model::{ModelParams, MuPressure};
use rayon::prelude::*;

/// Bins whose centre lies within this distance (grain diameters) of the
/// top plate's centre line are "top bins": there the plate slips (case (a)
/// full tier: the top bin moves at 4.2 for a plate at 5) and ρ stops
/// falling (0.48–0.50 over the last three bins), which the theory's no-slip
/// Vx(H) = V and no-flux ρ'(H) = 0 do not describe.
pub const TOP_EXCLUDE: f64 = 3.0;

/// One thick-layer run: its last (settled) stop and its drive.
#[derive(Debug, Clone)]
pub struct LayerRun {
    /// Scene (case) name.
    pub scene: String,
    /// Engine.
    pub engine: String,
    /// Seed.
    pub seed: u64,
    /// Weight of the top plate per length.
    pub p_ext: f64,
    /// Plate speed.
    pub v: f64,
    /// Box width.
    pub lx: f64,
    /// The settled stop.
    pub stop: StopRow,
}

/// The theory's constants for a prediction, and where they came from.
#[derive(Debug, Clone)]
pub struct TheoryModel {
    /// Parameters.
    pub params: ModelParams,
    /// In words.
    pub describe: String,
}

/// The Letter's constants.
pub fn letter_model() -> TheoryModel {
    TheoryModel {
        params: ModelParams::default(),
        describe: "the Letter's constants (ρ* = 0.6, A = 25, δ* = 0.26, q = (1 − ρ)^2.5, μ_f = 12)"
            .into(),
    }
}

fn pooled<'a>(cal: &'a Calibration, engine: &str, name: &str) -> Option<&'a Constant> {
    cal.constants
        .iter()
        .find(|c| c.engine == engine && c.p_ext.is_none() && c.name == name && c.converged)
}

/// The engine's calibrated constants as theory parameters: F and q from the
/// pooled fits, μ_f pooled if it collapses across pressures, else the law
/// μ_f(σ_yy) = μ_20 (σ_yy/20)^β evaluated at the local σ_yy.
pub fn model_for(cal: &Calibration, engine: &str) -> TheoryModel {
    let mut m = ModelParams::default();
    let mut said = Vec::new();
    for (name, slot) in [
        ("rho_star", &mut m.rho_star),
        ("A", &mut m.big_a),
        ("delta_star", &mut m.delta_star),
    ] {
        match pooled(cal, engine, name) {
            Some(c) => *slot = c.mean,
            None => said.push(format!("{name} not fitted: the Letter's value")),
        }
    }
    let group = cal
        .groups
        .iter()
        .find(|g| g.engine == engine && g.p_ext.is_none());
    match group.map(q_form) {
        Some(QForm::Power(a)) => {
            m.q_exp = a;
            said.push(format!("q = (1 − ρ)^{a:.3}"));
        }
        Some(QForm::Two { c, b }) => {
            m.q_exp = b;
            m.q_inner_exp = Some(c);
            said.push(format!(
                "q = (1 − ρ^{c:.3})^{b:.3} (the power law's local exponent drifts)"
            ));
        }
        _ => said.push("q not fitted: the Letter's (1 − ρ)^2.5".into()),
    }
    let mu_collapses = cal
        .collapse
        .iter()
        .find(|c| c.engine == engine && c.name == "mu_f")
        .is_none_or(|c| c.collapses);
    match (
        mu_collapses,
        pooled(cal, engine, "mu_f"),
        pooled(cal, engine, "mu_20"),
        pooled(cal, engine, "mu_beta"),
    ) {
        (false, _, Some(mu), Some(beta)) => {
            m.mu_f = mu.mean;
            m.mu_f_pressure = Some(MuPressure {
                p_ref: 20.0,
                beta: beta.mean,
            });
            said.push(format!(
                "μ_f = {:.2} (σ_yy/20)^{:.3} (μ_f depends on P_ext)",
                mu.mean, beta.mean
            ));
        }
        (_, Some(mu), _, _) => {
            m.mu_f = mu.mean;
            said.push(format!("μ_f = {:.2} pooled", mu.mean));
        }
        _ => said.push("μ_f not fitted: the Letter's 12".into()),
    }
    TheoryModel {
        params: m,
        describe: said.join("; "),
    }
    .with_numbers()
}

impl TheoryModel {
    fn with_numbers(mut self) -> Self {
        let p = &self.params;
        self.describe = format!(
            "ρ* = {:.3}, A = {:.2}, δ* = {:.3}; {}",
            p.rho_star, p.big_a, p.delta_star, self.describe
        );
        self
    }
}

/// One D fit of a prediction.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DResult {
    /// "rho", "vx" or "joint".
    pub series: String,
    /// Fitted D (NaN when no fit).
    pub d: f64,
    /// Its error (Gauss–Newton, scaled when χ²/ν > 1).
    pub err: f64,
    /// χ² at the best D.
    pub chi2: f64,
    /// Points − 1.
    pub dof: usize,
    /// Converged.
    pub converged: bool,
    /// The theory's τ at the best D.
    pub tau: f64,
    /// Its error from D's: half the change of τ between D − σ and D + σ.
    pub tau_err: f64,
    /// RMS of ρ and Vx residuals at the best D.
    pub rms: (f64, f64),
    /// Why not, when not.
    pub reason: Option<String>,
}

/// The prediction for one case, engine, constant set and top-bin rule.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Prediction {
    /// Case (scene).
    pub case: String,
    /// Engine whose profiles are fitted.
    pub engine: String,
    /// "calibrated" (the engine's own constants) or "letter".
    pub constants: String,
    /// Top bins kept?
    pub top_bins: bool,
    /// Plate weight per length.
    pub p_ext: f64,
    /// Plate speed.
    pub v: f64,
    /// Seeds in the profile ensemble.
    pub seeds: Vec<u64>,
    /// Bins used.
    pub bins: usize,
    /// The MD's shear stress τ = −σ_yx of the layer (ensemble over seeds).
    pub tau_md: Estimate,
    /// D for ρ alone, Vx alone, both.
    pub fits: Vec<DResult>,
    /// The theory profile at the joint D (y, ρ, Vx), for plots.
    #[serde(skip)]
    pub theory: Vec<(f64, f64, f64)>,
    /// The data (y, ρ, σρ, Vx, σVx), for plots.
    #[serde(skip)]
    pub data: Vec<[f64; 5]>,
}

/// Smallest error admitted on a profile bin: a bin at rest (Vx = 0 ± 1e-5
/// deep in the solid) would otherwise outweigh every flowing bin.
const PROFILE_ERR_FLOOR: f64 = 1e-3;

/// The range of the D fits: wide, so that a minimum on its edge (a failure,
/// `theory::fit::fit_d`) means the data are not described at any D.
const D_RANGE: FitOptions = FitOptions {
    d_min: 0.01,
    d_max: 1000.0,
    scan: 21,
    rel_step: 1e-3,
};

/// The ensemble profile over seeds: (y from the bottom plate's line, ρ, Vx)
/// per bin, errors from the seed spread or the block errors with drift.
fn ensemble_profile(runs: &[&LayerRun]) -> (Vec<[f64; 5]>, f64, f64) {
    let first = &runs[0].stop.result;
    let nb = first.profile.len();
    let height = runs.iter().map(|r| r.stop.result.height.mean).sum::<f64>() / runs.len() as f64;
    let nu = runs.iter().map(|r| r.stop.result.nu.mean).sum::<f64>() / runs.len() as f64;
    let y0 = first.profile.first().map_or(0.0, |b| b.y) - 0.5 * height / nb.max(1) as f64;
    let with_drift = |e: Estimate, d: f64| Estimate {
        mean: e.mean,
        err: (e.err.powi(2) + 0.25 * if d.is_finite() { d * d } else { 0.0 }).sqrt(),
    };
    let mut out = Vec::new();
    for b in 0..nb {
        let bins: Vec<_> = runs
            .iter()
            .filter_map(|r| r.stop.result.profile.get(b))
            .collect();
        let rho = ensemble(
            &bins
                .iter()
                .map(|x| with_drift(x.rho, x.rho_drift))
                .collect::<Vec<_>>(),
        );
        let vx = ensemble(
            &bins
                .iter()
                .map(|x| with_drift(x.vx, x.vx_drift))
                .collect::<Vec<_>>(),
        );
        if let (Some(r), Some(v)) = (rho, vx) {
            let y = bins.iter().map(|x| x.y).sum::<f64>() / bins.len() as f64 - y0;
            out.push([
                y,
                r.mean,
                r.err.max(PROFILE_ERR_FLOOR),
                v.mean,
                v.err.max(PROFILE_ERR_FLOOR),
            ]);
        }
    }
    (out, height, nu)
}

fn profile_data(bins: &[[f64; 5]], rho: bool, vx: bool) -> ProfileData {
    let mut d = ProfileData {
        rho_err: Some(Vec::new()),
        vx_err: Some(Vec::new()),
        ..ProfileData::default()
    };
    for b in bins {
        if rho {
            d.y_rho.push(b[0]);
            d.rho.push(b[1]);
            d.rho_err.get_or_insert_with(Vec::new).push(b[2]);
        }
        if vx {
            d.y_vx.push(b[0]);
            d.vx.push(b[3]);
            d.vx_err.get_or_insert_with(Vec::new).push(b[4]);
        }
    }
    d
}

/// A theory profile as (y, ρ, Vx) rows.
type Profile = Vec<(f64, f64, f64)>;

/// RMS residuals (ρ, Vx) of the theory at this layer against the bins, and its profile.
fn rms_at(layer: &Layer, v: f64, bins: &[[f64; 5]]) -> Option<((f64, f64), Profile)> {
    let sol = layer.solve_velocity(v).ok()?;
    let interp = |ys: &[f64], y| crate::theory::numeric::interp_linear(&sol.y, ys, y);
    let n = bins.len().max(1) as f64;
    let r = (bins
        .iter()
        .map(|b| (interp(&sol.rho, b[0]) - b[1]).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let w = (bins
        .iter()
        .map(|b| (interp(&sol.vx, b[0]) - b[3]).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let prof = sol
        .y
        .iter()
        .zip(&sol.rho)
        .zip(&sol.vx)
        .map(|((y, r), v)| (*y, *r, *v))
        .collect();
    Some(((r, w), prof))
}

fn layer_for(model: &ModelParams, height: f64, nu: f64, run: &LayerRun, d: f64) -> Option<Layer> {
    theory_layer(model, height, nu, run.p_ext, run.lx, d)
}

fn d_fit(
    model: &ModelParams,
    run: &LayerRun,
    height: f64,
    nu: f64,
    bins: &[[f64; 5]],
    series: &str,
) -> (DResult, Vec<(f64, f64, f64)>) {
    let (rho, vx) = match series {
        "rho" => (true, false),
        "vx" => (false, true),
        _ => (true, true),
    };
    let fail = |reason: String| DResult {
        series: series.into(),
        d: f64::NAN,
        err: f64::NAN,
        chi2: f64::NAN,
        dof: 0,
        converged: false,
        tau: f64::NAN,
        tau_err: f64::NAN,
        rms: (f64::NAN, f64::NAN),
        reason: Some(reason),
    };
    let Some(layer) = layer_for(model, height, nu, run, 5.0) else {
        return (
            fail("the theory rejects these constants".into()),
            Vec::new(),
        );
    };
    let data = profile_data(bins, rho, vx);
    match fit_d(&layer, Drive::Velocity(run.v), &data, &D_RANGE) {
        Ok(f) => {
            let at = layer_for(model, height, nu, run, f.d).and_then(|l| rms_at(&l, run.v, bins));
            let (rms, prof) = at.unwrap_or(((f64::NAN, f64::NAN), Vec::new()));
            let scale = f.reduced_chi2.max(1.0).sqrt();
            let err = f.sigma_gn * scale;
            let tau_at = |d: f64| {
                layer_for(model, height, nu, run, d)
                    .and_then(|l| l.solve_velocity(run.v).ok())
                    .map_or(f64::NAN, |s| s.tau)
            };
            // |dτ/dD| σ_D by a difference over [max(D − σ, D/2), D + σ]
            let lo = (f.d - err).max(0.5 * f.d);
            let slope = (tau_at(f.d + err) - tau_at(lo)) / (f.d + err - lo);
            let tau_err = slope.abs() * err;
            (
                DResult {
                    series: series.into(),
                    d: f.d,
                    err,
                    chi2: f.chi2,
                    dof: f.dof,
                    converged: true,
                    tau: f.tau,
                    tau_err,
                    rms,
                    reason: None,
                },
                prof,
            )
        }
        Err(e) => (fail(e.to_string()), Vec::new()),
    }
}

/// Predictions for every case of `engine`'s layer runs with one model.
pub fn predict_all(
    layers: &[LayerRun],
    engine: &str,
    model: &TheoryModel,
    label: &str,
) -> Vec<Prediction> {
    let mut cases: Vec<&str> = layers
        .iter()
        .filter(|l| l.engine == engine)
        .map(|l| l.scene.as_str())
        .collect();
    cases.sort_unstable();
    cases.dedup();
    let mut out = Vec::new();
    for case in cases {
        let runs: Vec<&LayerRun> = layers
            .iter()
            .filter(|l| l.engine == engine && l.scene == case)
            .collect();
        let (all, height, nu) = ensemble_profile(&runs);
        let tau_md = ensemble(
            &runs
                .iter()
                .map(|r| Estimate {
                    mean: -r.stop.result.sigma[3].mean,
                    err: r.stop.result.sigma[3].err,
                })
                .collect::<Vec<_>>(),
        )
        .map_or(
            Estimate {
                mean: f64::NAN,
                err: f64::NAN,
            },
            |e| Estimate {
                mean: e.mean,
                err: e.err,
            },
        );
        let below: Vec<[f64; 5]> = all
            .iter()
            .copied()
            .filter(|b| b[0] < height - TOP_EXCLUDE)
            .collect();
        // the six D fits (two bin sets, three series) are independent: on
        // the cores in parallel (each result is the same as in sequence)
        let sets = [(false, &below), (true, &all)];
        let done: Vec<Vec<_>> = sets
            .par_iter()
            .map(|&(_, bins)| {
                ["rho", "vx", "joint"]
                    .par_iter()
                    .map(|s| d_fit(&model.params, runs[0], height, nu, bins, s))
                    .collect()
            })
            .collect();
        for ((top_bins, bins), fits) in sets.into_iter().zip(done) {
            // the theory profile drawn is the joint fit's
            let theory = fits[2].1.clone();
            let fits = fits.into_iter().map(|(f, _)| f).collect();
            out.push(Prediction {
                case: case.into(),
                engine: engine.into(),
                constants: label.into(),
                top_bins,
                p_ext: runs[0].p_ext,
                v: runs[0].v,
                seeds: runs.iter().map(|r| r.seed).collect(),
                bins: bins.len(),
                tau_md,
                fits,
                theory,
                data: bins.clone(),
            });
        }
    }
    out
}

/// The layer constants of the calibrated predictions without top bins:
/// D_rho, D_vx, D_joint, the theory's τ at the joint D (`tau_layer`) and the
/// MD's τ (`tau_md`), one per case (p_ext = the case's plate weight).
pub fn constants(preds: &[Prediction]) -> Vec<Constant> {
    let mut out = Vec::new();
    for p in preds
        .iter()
        .filter(|p| p.constants == "calibrated" && !p.top_bins)
    {
        let base = Constant {
            name: String::new(),
            engine: p.engine.clone(),
            p_ext: Some(p.p_ext),
            case: Some(p.case.clone()),
            mean: f64::NAN,
            err: f64::NAN,
            chi2: f64::NAN,
            dof: 0,
            converged: false,
            points_used: p.bins,
            at_bound: false,
            fit_method: "log-spaced scan, then Brent in ln D (src/theory/fit.rs)".into(),
            seeds: p.seeds.clone(),
            form: format!(
                "{}: steady layer, V = {}, bins below H − {TOP_EXCLUDE}",
                p.case, p.v
            ),
            err_method: "Gauss–Newton × sqrt(χ²/ν)".into(),
            interval: None,
            reason: None,
        };
        for f in &p.fits {
            out.push(Constant {
                name: format!("D_{}", f.series),
                mean: f.d,
                err: f.err,
                chi2: f.chi2,
                dof: f.dof,
                converged: f.converged,
                reason: f.reason.clone(),
                ..base.clone()
            });
        }
        let joint = p.fits.iter().find(|f| f.series == "joint");
        out.push(Constant {
            name: "tau_layer".into(),
            mean: joint.map_or(f64::NAN, |f| f.tau),
            err: joint.map_or(f64::NAN, |f| f.tau_err),
            chi2: joint.map_or(f64::NAN, |f| f.chi2),
            dof: joint.map_or(0, |f| f.dof),
            converged: joint.is_some_and(|f| f.converged),
            err_method: "theory at the joint D; error from D's (τ at D ± σ_D)".into(),
            reason: joint.and_then(|f| f.reason.clone()),
            ..base.clone()
        });
        out.push(Constant {
            name: "tau_md".into(),
            mean: p.tau_md.mean,
            err: p.tau_md.err,
            converged: p.tau_md.mean.is_finite(),
            err_method: "ensemble over seeds (spread or block errors)".into(),
            form: format!("{}: −σ_yx of the layer", p.case),
            fit_method: "measured, not fitted".into(),
            points_used: p.seeds.len(),
            ..base
        });
    }
    out
}
