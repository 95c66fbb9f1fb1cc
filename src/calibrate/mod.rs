//! The calibration chain (docs/calibration.md): from the thin Couette cell's
//! stationary fluid-branch stops to the Letter's constitutive constants, per
//! engine and per pressure, tested for collapse across pressures, pooled,
//! then used by the continuum theory to predict the thick layer with D the
//! only free parameter; every constant compared between the engines.
//!
//! Owns the order of the steps and the typed outputs ([`Constant`],
//! [`Calibration`]). Reads typed run records (`measure::pipeline::StopRow`),
//! never JSON by path; runs nothing. Submodules: [`select`] (which stops),
//! [`relations`] (the fits of q, q_x, q_y, μ_f, F), [`layer`] (the thick-layer
//! prediction), [`thresholds`] (the ramps' jumps beside F's stability
//! limits), [`checks`] (engine against engine), [`records`] (the typed input
//! from run records).

pub mod checks;
pub mod layer;
pub mod records;
pub mod relations;
pub mod select;
pub mod thresholds;

use crate::compare::analysis::Check;
use crate::compare::suite::RunRecord;
use crate::fit::{FitResult, Fitted, NoFit, Point};
use crate::measure::pipeline::StopRow;
use crate::measure::stats::Estimate;
use relations::Relations;

/// One Couette ramp run with typed stops.
#[derive(Debug, Clone)]
pub struct Run {
    /// Scene name.
    pub scene: String,
    /// Engine ("native", "lammps").
    pub engine: String,
    /// Seed.
    pub seed: u64,
    /// External pressure of the scene.
    pub p_ext: f64,
    /// Stops in protocol order.
    pub stops: Vec<StopRow>,
}

impl Run {
    /// A ramp run of a record; `p_ext` from its scene.
    pub fn from_record(r: &RunRecord, p_ext: f64) -> Run {
        Run {
            scene: r.scene.clone(),
            engine: r.engine.clone(),
            seed: r.seed,
            p_ext,
            stops: r.stops.clone(),
        }
    }
}

/// A calibrated constant (calibration.json, docs/calibration.md §6).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Constant {
    /// Name as in the Letter (`a`, `b`, `c`, `b_prime`, `mu_f`, `rho_star`, `A`, `delta_star`, …).
    pub name: String,
    /// Engine.
    pub engine: String,
    /// Pressure of the group (None when pooled over pressures).
    pub p_ext: Option<f64>,
    /// The thick-layer case (scene) of a prediction's constant; none for
    /// the Couette relations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub case: Option<String>,
    /// Value (NaN/null when no fit).
    pub mean: f64,
    /// Its error (see `err_method`).
    pub err: f64,
    /// χ² of the fit that gave it.
    pub chi2: f64,
    /// Degrees of freedom.
    pub dof: usize,
    /// The fit converged.
    pub converged: bool,
    /// Data points the fit used: stops (the low-rate window's for μ_f),
    /// pressures for μ_f(P), profile bins for D.
    pub points_used: usize,
    /// The constant is a bound the fit held it at (an active constraint),
    /// not a fitted value; its error is the profile's or the jackknife's.
    #[serde(default)]
    pub at_bound: bool,
    /// The minimiser of the fit behind it, and any parameter held at a bound.
    #[serde(default)]
    pub fit_method: String,
    /// Seeds whose stops were used.
    pub seeds: Vec<u64>,
    /// The model form.
    pub form: String,
    /// How `err` was obtained.
    pub err_method: String,
    /// Profile-likelihood interval, where computed.
    pub interval: Option<(f64, f64)>,
    /// Why there is no value (None when converged).
    pub reason: Option<String>,
}

/// The constants as a table, one row per constant (docs/calibration.md §6);
/// `seeds` as text like `1 2 3`, the interval as two columns.
pub fn constants_table(constants: &[Constant]) -> crate::table::Table {
    let mut t = crate::table::Table::default();
    let text = |f: fn(&Constant) -> Option<String>| constants.iter().map(f);
    let float = |f: fn(&Constant) -> f64| constants.iter().map(f);
    t.texts("name", text(|c| Some(c.name.clone())))
        .texts("engine", text(|c| Some(c.engine.clone())))
        .floats("p_ext", float(|c| c.p_ext.unwrap_or(f64::NAN)))
        .texts("case", text(|c| c.case.clone()))
        .floats("mean", float(|c| c.mean))
        .floats("err", float(|c| c.err))
        .floats("chi2", float(|c| c.chi2))
        .ints("dof", constants.iter().map(|c| Some(c.dof as i64)))
        .bools("converged", constants.iter().map(|c| c.converged))
        .ints(
            "points_used",
            constants.iter().map(|c| Some(c.points_used as i64)),
        )
        .bools("at_bound", constants.iter().map(|c| c.at_bound))
        .texts("fit_method", text(|c| Some(c.fit_method.clone())))
        .texts(
            "seeds",
            text(|c| {
                Some(
                    c.seeds
                        .iter()
                        .map(u64::to_string)
                        .collect::<Vec<_>>()
                        .join(" "),
                )
            }),
        )
        .texts("form", text(|c| Some(c.form.clone())))
        .texts("err_method", text(|c| Some(c.err_method.clone())))
        .floats(
            "interval_lo",
            float(|c| c.interval.map_or(f64::NAN, |i| i.0)),
        )
        .floats(
            "interval_hi",
            float(|c| c.interval.map_or(f64::NAN, |i| i.1)),
        )
        .texts("reason", text(|c| c.reason.clone()));
    t
}

/// Test of one common value across pressures for a constant of one engine.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Collapse {
    /// Constant.
    pub name: String,
    /// Engine.
    pub engine: String,
    /// χ² of the weighted mean.
    pub chi2: f64,
    /// Pressures − 1.
    pub dof: usize,
    /// P(χ² ≥ observed).
    pub p_value: f64,
    /// p ≥ [`COLLAPSE_P`].
    pub collapses: bool,
}

/// p-value below which a constant is said to depend on P_ext (1%: with
/// about twenty constants per engine, 0.2 false alarms per calibration).
pub const COLLAPSE_P: f64 = 0.01;

/// Everything the calibration produced.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Calibration {
    /// Every constant per engine (per pressure and pooled).
    pub constants: Vec<Constant>,
    /// Engine-against-engine checks of the constants (summary.json keys).
    pub checks: Vec<Check>,
    /// Collapse tests across pressures.
    pub collapse: Vec<Collapse>,
    /// Which q form the theory uses, per engine, and why.
    pub forms: Vec<String>,
    /// Selection counts per engine and pressure.
    pub selection: Vec<SelectionSummary>,
    /// Fits per engine and pressure (None = pooled), for the plots.
    #[serde(skip)]
    pub groups: Vec<Group>,
    /// Thick-layer predictions.
    pub layers: Vec<layer::Prediction>,
    /// The ramps' jump points beside the fitted F's stability limits.
    pub thresholds: Vec<thresholds::Thresholds>,
}

/// Counts of one selection.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SelectionSummary {
    /// Engine.
    pub engine: String,
    /// Pressure.
    pub p_ext: Option<f64>,
    /// Points used.
    pub used: usize,
    /// Left out, by reason.
    pub excluded: select::Excluded,
    /// Jam bracket.
    pub bracket: Option<(f64, f64)>,
}

/// The fits of one engine at one pressure (or pooled), with their points.
#[derive(Debug, Clone)]
pub struct Group {
    /// Engine.
    pub engine: String,
    /// Pressure (None when pooled).
    pub p_ext: Option<f64>,
    /// The points.
    pub points: Vec<select::CalPoint>,
    /// The fits.
    pub relations: Relations,
}

/// How a constant is read off a group's fits.
struct Reader {
    name: &'static str,
    form: &'static str,
    fit: fn(&Relations) -> &FitResult,
    pick: Pick,
}

/// What a [`Reader`] takes from its fit.
#[derive(Clone, Copy)]
enum Pick {
    /// Parameter k.
    Param(usize),
    /// A function of the parameters (error propagated through the
    /// covariance).
    Of(fn(&[f64]) -> f64),
}

/// F's far tail: ρ−(δ) → (ρ*/2) e^{−A(δ² − δ*²)} far above δ*, so
/// ln ρ− → L − Aδ² with L = ln(ρ*/2) + Aδ*²: the combination of ρ* and δ*
/// that the stops far above δ* fix when ρ* and δ* trade off
/// (docs/calibration.md §3.3).
fn tail_intercept(p: &[f64]) -> f64 {
    (0.5 * p[0]).ln() + p[1] * p[2] * p[2]
}

const READERS: [Reader; 16] = [
    Reader {
        name: "a",
        form: "q = (1 − ρ)^a",
        fit: |r| &r.q_power,
        pick: Pick::Param(0),
    },
    Reader {
        name: "q_c",
        form: "q = (1 − ρ^c)^b",
        fit: |r| &r.q_two,
        pick: Pick::Param(0),
    },
    Reader {
        name: "q_b",
        form: "q = (1 − ρ^c)^b",
        fit: |r| &r.q_two,
        pick: Pick::Param(1),
    },
    Reader {
        name: "b",
        form: "q_x = (1 − ρ)^b",
        fit: |r| &r.qx_power,
        pick: Pick::Param(0),
    },
    Reader {
        name: "qx_c",
        form: "q_x = (1 − ρ^c)^b",
        fit: |r| &r.qx_two,
        pick: Pick::Param(0),
    },
    Reader {
        name: "qx_b",
        form: "q_x = (1 − ρ^c)^b",
        fit: |r| &r.qx_two,
        pick: Pick::Param(1),
    },
    Reader {
        name: "c",
        form: "q_y = (1 − ρ^c)^b'",
        fit: |r| &r.qy_two,
        pick: Pick::Param(0),
    },
    Reader {
        name: "b_prime",
        form: "q_y = (1 − ρ^c)^b'",
        fit: |r| &r.qy_two,
        pick: Pick::Param(1),
    },
    Reader {
        name: "mu_f",
        form: "−σ^f_yx = μ_f γ̇ (lower half of the stops in γ̇)",
        fit: |r| &r.mu_f,
        pick: Pick::Param(0),
    },
    Reader {
        name: "mu_0",
        form: "Cross: −σ^f_yx = μ∞γ̇ + (μ0 − μ∞)γ̇/(1 + γ̇/γ̇c)",
        fit: |r| &r.cross,
        pick: Pick::Param(0),
    },
    Reader {
        name: "mu_inf",
        form: "Cross: −σ^f_yx = μ∞γ̇ + (μ0 − μ∞)γ̇/(1 + γ̇/γ̇c)",
        fit: |r| &r.cross,
        pick: Pick::Param(1),
    },
    Reader {
        name: "gdot_c",
        form: "Cross: −σ^f_yx = μ∞γ̇ + (μ0 − μ∞)γ̇/(1 + γ̇/γ̇c)",
        fit: |r| &r.cross,
        pick: Pick::Param(2),
    },
    Reader {
        name: "rho_star",
        form: "F fluid branch ρ−(δ), δ* in the jam bracket",
        fit: |r| &r.branch,
        pick: Pick::Param(0),
    },
    Reader {
        name: "A",
        form: "F fluid branch ρ−(δ), δ* in the jam bracket",
        fit: |r| &r.branch,
        pick: Pick::Param(1),
    },
    Reader {
        name: "delta_star",
        form: "F fluid branch ρ−(δ), δ* in the jam bracket",
        fit: |r| &r.branch,
        pick: Pick::Param(2),
    },
    Reader {
        name: "F_tail",
        form: "F fluid branch far above δ*: ln ρ− → L − Aδ², L = ln(ρ*/2) + Aδ*²",
        fit: |r| &r.branch,
        pick: Pick::Of(tail_intercept),
    },
];

impl Pick {
    /// The picked value of `f`, with its error (the parameter's; for a
    /// function, the covariance propagated by central differences and
    /// scaled like the parameters', NaN without a covariance).
    fn of(self, f: &Fitted) -> Estimate {
        match self {
            Pick::Param(k) => f.params[k],
            Pick::Of(g) => {
                let p: Vec<f64> = f.params.iter().map(|e| e.mean).collect();
                Estimate {
                    mean: g(&p),
                    err: propagated(g, &p, &f.covariance) * f.scale(),
                }
            }
        }
    }

    /// The picked value's mean.
    fn mean(self, f: &Fitted) -> f64 {
        self.of(f).mean
    }
}

/// sqrt(∇gᵀ C ∇g) at `p`, the gradient by central differences; NaN
/// without a covariance.
fn propagated(g: fn(&[f64]) -> f64, p: &[f64], cov: &[Vec<f64>]) -> f64 {
    if cov.len() != p.len() {
        return f64::NAN;
    }
    let grad: Vec<f64> = (0..p.len())
        .map(|i| {
            let h = 1e-6 * p[i].abs().max(1e-3);
            let (mut a, mut b) = (p.to_vec(), p.to_vec());
            a[i] += h;
            b[i] -= h;
            (g(&a) - g(&b)) / (2.0 * h)
        })
        .collect();
    let var: f64 = (0..p.len())
        .flat_map(|i| (0..p.len()).map(move |j| (i, j)))
        .map(|(i, j)| grad[i] * cov[i][j] * grad[j])
        .sum();
    var.max(0.0).sqrt()
}

/// Jackknife error over seeds of parameter values θ_{−s}.
fn jackknife(values: &[f64]) -> Option<f64> {
    let n = values.len();
    if n < 2 || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let m = values.iter().sum::<f64>() / n as f64;
    let s = values.iter().map(|v| (v - m).powi(2)).sum::<f64>();
    Some(((n - 1) as f64 / n as f64 * s).sqrt())
}

/// The constant read by `rd` off `main`, its error the largest of the fit's
/// (covariance × sqrt(χ²/ν)), the profile half-width and the jackknife over seeds.
fn constant_of(rd: &Reader, g: &Group, leave_one_out: &[Relations], seeds: &[u64]) -> Constant {
    let fit = (rd.fit)(&g.relations);
    let base = Constant {
        name: rd.name.into(),
        engine: g.engine.clone(),
        p_ext: g.p_ext,
        case: None,
        mean: f64::NAN,
        err: f64::NAN,
        chi2: f64::NAN,
        dof: 0,
        converged: false,
        points_used: 0,
        at_bound: false,
        fit_method: String::new(),
        seeds: seeds.to_vec(),
        form: rd.form.into(),
        err_method: String::new(),
        interval: None,
        reason: None,
    };
    let f: &Fitted = match fit {
        Ok(f) => f,
        Err(e) => {
            return Constant {
                reason: Some(e.reason.clone()),
                ..base
            }
        }
    };
    let p = rd.pick.of(f);
    let mut err = p.err;
    let mut method = if f.chi2_red() > 1.0 {
        "covariance × sqrt(χ²/ν)".to_string()
    } else {
        "covariance".to_string()
    };
    // profiles exist for F's fit only: a reader of parameter k of that fit
    // (the same field of the relations) takes profile k
    let profile = match rd.pick {
        Pick::Param(k) => g
            .relations
            .branch_profiles
            .get(k)
            .filter(|_| std::ptr::eq((rd.fit)(&g.relations), &g.relations.branch)),
        _ => None,
    };
    let interval = profile.map(|p| p.interval);
    if let Some(prof) = profile {
        let half = 0.5 * (prof.interval.1 - prof.interval.0);
        if err.is_nan() || err < half {
            err = half;
            method = "profile likelihood (Δχ² = s²)".into();
        }
        if prof.runs > 1 {
            method.push_str(&format!(
                "; the profile χ² has {} separate minima within Δχ² = s² (not determined)",
                prof.runs
            ));
        }
    }
    let loo: Vec<f64> = leave_one_out
        .iter()
        .map(|r| (rd.fit)(r).as_ref().map_or(f64::NAN, |f| rd.pick.mean(f)))
        .collect();
    match jackknife(&loo) {
        Some(jk) if jk > err || !err.is_finite() => {
            err = jk;
            method = format!("jackknife over {} seeds", seeds.len());
        }
        Some(_) => method.push_str(&format!(" (≥ jackknife over {} seeds)", seeds.len())),
        None if seeds.len() < 2 => method.push_str(&format!(
            "; {} seed: no seed-to-seed spread in the error",
            seeds.len()
        )),
        None => method.push_str("; jackknife failed (a leave-one-seed-out fit did not converge)"),
    }
    let at_bound = matches!(rd.pick, Pick::Param(k) if f.held == Some(k));
    if let (Some(k), false) = (f.held, at_bound) {
        method.push_str(&format!(
            "; from a fit with {} held at its bound",
            f.names[k]
        ));
    }
    Constant {
        mean: p.mean,
        err,
        chi2: f.chi2,
        dof: f.dof,
        converged: true,
        points_used: f.n,
        at_bound,
        fit_method: f.method.clone(),
        err_method: method,
        interval,
        ..base
    }
}

/// The constants of one group, with jackknife fits over its seeds. Each
/// leave-one-seed-out refit selects its data afresh from the other seeds'
/// runs, so its jam bracket (δ*'s bound) is theirs too: the bracket is read
/// off the seeds like every other datum, and its spread belongs in the error.
fn group_constants(g: &Group, runs: &[&Run]) -> Vec<Constant> {
    let mut seeds: Vec<u64> = g.points.iter().map(|p| p.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let start: Option<Vec<f64>> = g
        .relations
        .branch
        .as_ref()
        .ok()
        .map(|f| f.params.iter().map(|e| e.mean).collect());
    let loo: Vec<Relations> = if seeds.len() >= 2 {
        seeds
            .iter()
            .map(|&s| {
                let others: Vec<&Run> = runs.iter().copied().filter(|r| r.seed != s).collect();
                let sel = select::select(&others);
                relations::fit_all_fast(&sel.points, sel.bracket(), start.as_deref())
            })
            .collect()
    } else {
        Vec::new()
    };
    READERS
        .iter()
        .map(|rd| constant_of(rd, g, &loo, &seeds))
        .collect()
}

/// χ² of one common value for per-pressure estimates.
fn collapse_of(name: &str, engine: &str, per_p: &[Estimate]) -> Option<Collapse> {
    let ok: Vec<&Estimate> = per_p
        .iter()
        .filter(|e| e.mean.is_finite() && e.err > 0.0)
        .collect();
    if ok.len() < 2 {
        return None;
    }
    let w: f64 = ok.iter().map(|e| 1.0 / (e.err * e.err)).sum();
    let m = ok.iter().map(|e| e.mean / (e.err * e.err)).sum::<f64>() / w;
    let chi2 = ok
        .iter()
        .map(|e| ((e.mean - m) / e.err).powi(2))
        .sum::<f64>();
    let dof = ok.len() - 1;
    let p_value = crate::fit::chi2_sf(chi2, dof);
    Some(Collapse {
        name: name.into(),
        engine: engine.into(),
        chi2,
        dof,
        p_value,
        collapses: p_value >= COLLAPSE_P,
    })
}

/// μ_f(P) = μ_20 (P/20)^β from the per-pressure μ_f constants.
fn mu_law(engine: &str, per_p: &[&Constant]) -> Vec<Constant> {
    let pts: Vec<Point> = per_p
        .iter()
        .filter(|c| c.converged)
        .map(|c| Point {
            x: Estimate {
                mean: c.p_ext.unwrap_or(f64::NAN),
                err: 0.0,
            },
            y: Estimate {
                mean: c.mean,
                err: c.err,
            },
        })
        .collect();
    let f = relations::fit_mu_law(&pts);
    let seeds = per_p.first().map(|c| c.seeds.clone()).unwrap_or_default();
    ["mu_20", "mu_beta"]
        .iter()
        .enumerate()
        .map(|(k, name)| law_constant(name, k, engine, &f, &seeds))
        .collect()
}

fn law_constant(
    name: &str,
    k: usize,
    engine: &str,
    f: &Result<Fitted, NoFit>,
    seeds: &[u64],
) -> Constant {
    let (mean, err, chi2, dof, reason) = match f {
        Ok(f) => (f.params[k].mean, f.params[k].err, f.chi2, f.dof, None),
        Err(e) => (f64::NAN, f64::NAN, f64::NAN, 0, Some(e.reason.clone())),
    };
    Constant {
        name: name.into(),
        engine: engine.into(),
        p_ext: None,
        case: None,
        mean,
        err,
        chi2,
        dof,
        converged: reason.is_none(),
        points_used: f.as_ref().map_or(0, |f| f.n),
        at_bound: f.as_ref().is_ok_and(|f| f.held == Some(k)),
        fit_method: f.as_ref().map_or(String::new(), |f| f.method.clone()),
        seeds: seeds.to_vec(),
        form: "μ_f(P) = μ_20 (P/20)^β through the per-pressure μ_f".into(),
        err_method: "covariance × sqrt(χ²/ν) of the per-pressure errors".into(),
        interval: None,
        reason,
    }
}

/// Names whose collapse across pressures is tested.
const COLLAPSE_NAMES: [&str; 9] = [
    "a",
    "b",
    "c",
    "b_prime",
    "mu_f",
    "rho_star",
    "A",
    "delta_star",
    "F_tail",
];

/// The calibration of one engine: per-pressure groups, the pooled group,
/// collapse tests and the μ_f law.
fn engine_calibration(engine: &str, runs: &[&Run]) -> EngineCal {
    let mut pressures: Vec<f64> = runs.iter().map(|r| r.p_ext).collect();
    pressures.sort_by(f64::total_cmp);
    pressures.dedup();
    let mut out = EngineCal::default();
    let mut pooled_runs = Vec::new();
    for &p in &pressures {
        let rs: Vec<&Run> = runs.iter().copied().filter(|r| r.p_ext == p).collect();
        pooled_runs.extend(rs.iter().copied());
        out.add_group(engine, Some(p), &rs);
    }
    out.add_group(engine, None, &pooled_runs);
    for name in COLLAPSE_NAMES {
        let per_p: Vec<Estimate> = out
            .constants
            .iter()
            .filter(|c| c.name == name && c.p_ext.is_some())
            .map(|c| Estimate {
                mean: c.mean,
                err: c.err,
            })
            .collect();
        out.collapse.extend(collapse_of(name, engine, &per_p));
    }
    let mus: Vec<&Constant> = out
        .constants
        .iter()
        .filter(|c| c.name == "mu_f" && c.p_ext.is_some())
        .collect();
    let law = mu_law(engine, &mus);
    out.constants.extend(law);
    out
}

#[derive(Default)]
struct EngineCal {
    constants: Vec<Constant>,
    collapse: Vec<Collapse>,
    selection: Vec<SelectionSummary>,
    groups: Vec<Group>,
    thresholds: Vec<thresholds::Thresholds>,
}

impl EngineCal {
    fn add_group(&mut self, engine: &str, p_ext: Option<f64>, runs: &[&Run]) {
        let sel = select::select(runs);
        let bracket = sel.bracket();
        let g = Group {
            engine: engine.into(),
            p_ext,
            relations: relations::fit_all(&sel.points, bracket),
            points: sel.points.clone(),
        };
        self.constants.extend(group_constants(&g, runs));
        self.thresholds.push(thresholds::thresholds(
            engine,
            p_ext,
            runs,
            &g.relations.branch,
        ));
        self.selection.push(SelectionSummary {
            engine: engine.into(),
            p_ext,
            used: sel.points.len(),
            excluded: sel.excluded.clone(),
            bracket,
        });
        self.groups.push(g);
    }
}

/// The q form the theory uses for an engine: the power law unless its local
/// exponent drifts (|z| > `relations::DRIFT_Z`) and the two-exponent form
/// converged; the two-exponent form also when only it converged.
pub fn q_form(g: &Group) -> QForm {
    let r = &g.relations;
    let drifts = r.q_drift.as_ref().is_ok_and(|d| d.z > relations::DRIFT_Z);
    match (&r.q_power, &r.q_two) {
        (_, Ok(two)) if drifts => QForm::Two {
            c: two.params[0].mean,
            b: two.params[1].mean,
        },
        (Ok(p), _) => QForm::Power(p.params[0].mean),
        (Err(_), Ok(two)) => QForm::Two {
            c: two.params[0].mean,
            b: two.params[1].mean,
        },
        _ => QForm::Letter,
    }
}

/// The form of q(ρ) handed to the theory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum QForm {
    /// (1 − ρ)^a.
    Power(f64),
    /// (1 − ρ^c)^b.
    Two {
        /// Inner exponent.
        c: f64,
        /// Outer exponent.
        b: f64,
    },
    /// No fit: the Letter's (1 − ρ)^2.5.
    Letter,
}

/// Run the whole chain on Couette ramp runs and thick-layer runs.
pub fn calibrate(couette: &[Run], layers: &[layer::LayerRun]) -> Calibration {
    let mut engines: Vec<String> = couette.iter().map(|r| r.engine.clone()).collect();
    engines.sort();
    engines.dedup();
    let mut cal = Calibration {
        constants: Vec::new(),
        checks: Vec::new(),
        collapse: Vec::new(),
        forms: Vec::new(),
        selection: Vec::new(),
        groups: Vec::new(),
        layers: Vec::new(),
        thresholds: Vec::new(),
    };
    for e in &engines {
        let runs: Vec<&Run> = couette.iter().filter(|r| &r.engine == e).collect();
        let ec = engine_calibration(e, &runs);
        cal.constants.extend(ec.constants);
        cal.collapse.extend(ec.collapse);
        cal.selection.extend(ec.selection);
        cal.groups.extend(ec.groups);
        cal.thresholds.extend(ec.thresholds);
    }
    for e in &engines {
        let model = layer::model_for(&cal, e);
        cal.forms.push(format!("{e}: {}", model.describe));
        cal.layers
            .extend(layer::predict_all(layers, e, &model, "calibrated"));
    }
    for e in &engines {
        let letter = layer::letter_model();
        cal.layers
            .extend(layer::predict_all(layers, e, &letter, "letter"));
    }
    cal.constants.extend(layer::constants(&cal.layers));
    cal.checks = checks::checks(&cal.constants);
    cal
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_function_of_the_parameters_carries_the_propagated_covariance() {
        // g = p0 + 2 p1: var = C00 + 4 C01 + 4 C11 exactly
        let cov = vec![vec![1.0, 0.5], vec![0.5, 4.0]];
        let g: fn(&[f64]) -> f64 = |p| p[0] + 2.0 * p[1];
        let e = propagated(g, &[3.0, -1.0], &cov);
        assert!((e - 19f64.sqrt()).abs() < 1e-6, "{e}");
        assert!(propagated(g, &[3.0, -1.0], &[]).is_nan());
        // F's tail intercept: ln(ρ*/2) + Aδ*²
        let l = tail_intercept(&[0.8, 20.0, 0.3]);
        assert!((l - (0.4f64.ln() + 1.8)).abs() < 1e-12);
    }
}
