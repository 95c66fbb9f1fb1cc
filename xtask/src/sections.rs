//! Report sections beyond the per-scene checks: the OP relaxation after
//! steps in δ (with the theory's linear relaxation time), the collapse of
//! the ramps across P_ext, and the shear-thinning μ_f(γ̇) fitted to the
//! Couette stops and tried on the thick layers. Each returns its markdown
//! and writes its plots into the output directory.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use granflow::compare::analysis::stop_ensemble;
use granflow::compare::ensemble::EnsembleEstimate;
use granflow::compare::layer_run::{self, LayerCase, UnitDFit};
use granflow::compare::quantity::StopQuantity;
use granflow::compare::relax::{pooled_tau, relax_steps, rho_t_points, RelaxStep, MIN_CHANGE};
use granflow::compare::suite::{RunRecord, StatKind, StatScene};
use granflow::measure::fit::{self, Fit, Point};
use granflow::measure::stats::Estimate;
use granflow::plot::{chart, Series, LAMMPS, LETTER, NATIVE, OTHER, THEORY};
use granflow::scene::Scene;
use granflow::theory::homogeneous::relaxation_rates;
use granflow::theory::model::{ModelParams, ShearThinning};

use granflow::compare::validation::{Side, Validation};

use crate::plots::LayerPlot;

fn ens(e: &Option<EnsembleEstimate>) -> String {
    e.as_ref().map_or("–".into(), |e| {
        format!("{:.3} ± {:.3} (n = {})", e.mean, e.err, e.n)
    })
}

fn fits_count(s: &RelaxStep) -> String {
    format!("{}/{}", s.fits.iter().flatten().count(), s.fits.len())
}

/// Theory relaxation times 1/λ at δ on both stable states where they exist
/// (a step can end jammed in some seeds and flowing in others).
fn theory_tau(m: &ModelParams, delta: f64) -> String {
    let r = relaxation_rates(m, delta);
    let t = |l: Option<f64>| {
        l.filter(|&l| l > 0.0)
            .map_or("none".to_string(), |l| format!("{:.2}", 1.0 / l))
    };
    format!("fluid {}, solid {}", t(r.fluid.map(|f| f.1)), t(r.solid))
}

fn fitted_curve(f: &Fit, t_end: f64) -> Vec<(f64, f64, f64)> {
    let p: Vec<f64> = f.params.iter().map(|e| e.mean).collect();
    (0..=100)
        .map(|k| {
            let t = t_end * k as f64 / 100.0;
            (t, p[0] + (p[1] - p[0]) * (-t / p[2]).exp(), 0.0)
        })
        .collect()
}

/// OP relaxation: a table per relaxation scene and the ρ(t) plot of the
/// step with the largest change, both engines with their fits.
pub fn relaxation(out: &Path, o: &Validation, plots: &mut Vec<String>) -> Result<String> {
    let mut s = String::new();
    let scenes: Vec<_> = o
        .stat
        .iter()
        .filter(|(sc, _, _)| sc.kind == StatKind::Relax)
        .collect();
    if scenes.is_empty() {
        return Ok(s);
    }
    let _ = writeln!(s, "\n## OP relaxation after a step in δ\n");
    let _ = writeln!(s, "Each stop after a step is recorded from the step on; ρ(t) in {} windows per stop is fitted as ρ∞ + (ρ0 − ρ∞) e^(−t/τ) (src/measure/fit.rs) for every seed with a change |ρ0 − ρ∞| ≥ {MIN_CHANGE} (twice the window error); τ is pooled over seeds (mean ± error with the seed spread). Theory: 1/λ, λ = |∂F/∂ρ| at the δ after the step, with the Letter's F (ρ* = 0.6, A = 25, δ* = 0.26), on the fluid branch ρ− and on the solid state where each is stable (\"none\": not a stable state at that δ). The Letter finds τ = O(1).\n", granflow::measure::stop::RHO_WINDOWS);
    for (sc, native, reference) in scenes {
        let nr: Vec<&RunRecord> = native.iter().collect();
        let rr: Vec<&RunRecord> = reference.iter().collect();
        let (a, b) = (relax_steps(&nr), relax_steps(&rr));
        relax_table(&mut s, &sc.name, &a, &b);
        if let Some((k, sa)) = largest_fitted_step(&a, &b) {
            relax_plot(out, &sc.name, sa, k, [&nr, &rr], plots)?;
        }
    }
    Ok(s)
}

/// One relaxation scene's table of steps and its pooled τ.
fn relax_table(s: &mut String, name: &str, a: &[RelaxStep], b: &[RelaxStep]) {
    let letter = ModelParams::default();
    let _ = writeln!(s, "### {name}\n\n| stop | δ before → after | ρ after native | ρ after LAMMPS | τ native (fits/seeds) | τ LAMMPS (fits/seeds) | theory 1/λ |\n|---|---|---|---|---|---|---|");
    for (sa, sb) in a.iter().zip(b) {
        let _ = writeln!(
            s,
            "| {} | {:.2} → {:.2} | {} | {} | {} ({}) | {} ({}) | {} |",
            sa.segment,
            sa.delta_from,
            sa.delta_to,
            ens(&sa.rho_after),
            ens(&sb.rho_after),
            ens(&sa.tau),
            fits_count(sa),
            ens(&sb.tau),
            fits_count(sb),
            theory_tau(&letter, sa.delta_to)
        );
    }
    let _ = writeln!(
        s,
        "\nPooled over every step and seed: τ native {}, LAMMPS {}.\n",
        ens(&pooled_tau(a)),
        ens(&pooled_tau(b))
    );
}

/// The step with the largest mean change that both engines fitted, and
/// its index.
fn largest_fitted_step<'a>(a: &'a [RelaxStep], b: &[RelaxStep]) -> Option<(usize, &'a RelaxStep)> {
    let change = |s: &RelaxStep| match (s.rho_before, s.rho_after) {
        (Some(p), Some(q)) => (p.mean - q.mean).abs(),
        _ => 0.0,
    };
    a.iter()
        .zip(b)
        .enumerate()
        .filter(|(_, (x, y))| x.tau.is_some() && y.tau.is_some())
        .max_by(|(_, (x, _)), (_, (y, _))| change(x).total_cmp(&change(y)))
        .map(|(k, (sa, _))| (k, sa))
}

/// ρ(t) after step `k` (`sa`) of each engine's first seed, with its fit.
fn relax_plot(
    out: &Path,
    name: &str,
    sa: &RelaxStep,
    k: usize,
    [nr, rr]: [&[&RunRecord]; 2],
    plots: &mut Vec<String>,
) -> Result<()> {
    let mut series = Vec::new();
    for (label, recs, color, fitc) in [
        ("native", nr, NATIVE, THEORY),
        ("LAMMPS", rr, LAMMPS, OTHER),
    ] {
        let Some(stop) = recs.first().and_then(|r| r.stops.get(k + 1)) else {
            continue;
        };
        let pts = rho_t_points(stop);
        let t_end = pts.last().map_or(1.0, |p| p.x.mean);
        series.push(Series {
            label: format!("{label} seed {}", recs[0].seed),
            color,
            points: pts.iter().map(|p| (p.x.mean, p.y.mean, p.y.err)).collect(),
            line: false,
        });
        if let Some(f) = fit::fit_relaxation(&pts, MIN_CHANGE) {
            series.push(Series {
                label: format!(
                    "{label} fit τ = {:.2} ± {:.2}",
                    f.params[2].mean, f.params[2].err
                ),
                color: fitc,
                points: fitted_curve(&f, t_end),
                line: true,
            });
        }
    }
    save(
        out,
        format!("{name}-rho-t.png"),
        &format!("ρ(t) after δ {:.2} → {:.2}", sa.delta_from, sa.delta_to),
        "t since the step",
        "ρ",
        &series,
        plots,
    )
}

/// Draw a linear chart into `out/name` and list it for the report.
fn save(
    out: &Path,
    name: String,
    title: &str,
    xl: &str,
    yl: &str,
    series: &[Series],
    plots: &mut Vec<String>,
) -> Result<()> {
    chart(&out.join(&name), title, xl, yl, series, false)?;
    plots.push(name);
    Ok(())
}

fn p_ext_of(root: &Path, sc: &StatScene) -> Option<f64> {
    Scene::load(&root.join(&sc.path)).ok()?.p_ext
}

fn chi2_consistency(v: &[(f64, EnsembleEstimate)]) -> Option<(f64, usize)> {
    if v.len() < 2 {
        return None;
    }
    let w: Vec<f64> = v
        .iter()
        .map(|(_, e)| 1.0 / e.err.max(1e-6).powi(2))
        .collect();
    let m = v.iter().zip(&w).map(|((_, e), w)| e.mean * w).sum::<f64>() / w.iter().sum::<f64>();
    let chi2 = v
        .iter()
        .zip(&w)
        .map(|((_, e), w)| (e.mean - m).powi(2) * w)
        .sum::<f64>();
    Some((chi2, v.len() - 1))
}

/// Collapse across P_ext: the jump points of every ramp scene against its
/// pressure, their χ² against one common value, and ρ(δ) of all pressures
/// in one plot.
pub fn collapse(
    root: &Path,
    out: &Path,
    o: &Validation,
    plots: &mut Vec<String>,
) -> Result<String> {
    let mut s = String::new();
    let ramps: Vec<_> = o
        .stat
        .iter()
        .filter(|(sc, _, _)| sc.kind == StatKind::Ramp)
        .filter_map(|x| p_ext_of(root, &x.0).map(|p| (p, x)))
        .collect();
    if ramps.len() < 2 {
        return Ok(s);
    }
    jump_collapse(&mut s, o, &ramps);
    branch_collapse(&mut s, &ramps);
    collapse_plot(out, &ramps, plots)?;
    Ok(s)
}

/// A ramp scene with its P_ext.
type Ramp<'a> = (f64, &'a (StatScene, Vec<RunRecord>, Vec<RunRecord>));

/// δ1 and δ2 per pressure and engine, and χ² of one common value.
fn jump_collapse(s: &mut String, o: &Validation, ramps: &[Ramp]) {
    let _ = writeln!(s, "\n## Collapse across P_ext\n\nThe Letter's bifurcation diagrams ρ(δ) collapse for P_ext = 20, 30, 40 (δ is stress over pressure). The jump points per pressure (ensembles over seeds) and χ² of the hypothesis that they are one value (weighted mean; χ²/dof ≲ 1 + 2√(2/dof) is consistent at ~2σ):\n\n| engine | P_ext | δ1 (up) | δ2 (down) |\n|---|---|---|---|");
    let mut summary = Vec::new();
    for side in Side::BOTH {
        let engine = side.label();
        let mut d1 = Vec::new();
        let mut d2 = Vec::new();
        for &(p, (sc, _, _)) in ramps {
            let lf = o.fits_of(&sc.name, side);
            let (a, b) = (lf.and_then(|l| l.delta1), lf.and_then(|l| l.delta2));
            let _ = writeln!(s, "| {engine} | {p:.0} | {} | {} |", ens(&a), ens(&b));
            if let Some(a) = a {
                d1.push((p, a));
            }
            if let Some(b) = b {
                d2.push((p, b));
            }
        }
        for (name, v) in [("δ1", &d1), ("δ2", &d2)] {
            if let Some((chi2, dof)) = chi2_consistency(v) {
                summary.push(format!("{engine} {name}: χ² = {chi2:.2} for {dof} dof"));
            }
        }
    }
    let _ = writeln!(
        s,
        "\n{}. The jump points are known only to a ramp step, so equal values give χ² = 0.\n",
        summary.join("; ")
    );
}

/// ρ at equal δ and ramp direction across pressures: χ² of one common ρ
/// per δ, summed over δ, per engine.
fn branch_collapse(s: &mut String, ramps: &[Ramp]) {
    // the flowing stops at equal δ across pressures (ρ < 0.95 in every
    // pressure's ensemble): χ² of one common ρ per δ, summed over δ
    for side in Side::BOTH {
        let engine = side.label();
        let mut by_delta: std::collections::BTreeMap<i64, Vec<(f64, EnsembleEstimate)>> =
            Default::default();
        for &(p, (_, native, reference)) in ramps {
            let recs: Vec<&RunRecord> = side.of(native, reference).iter().collect();
            let Some(first) = recs.first() else { continue };
            let deltas: Vec<f64> = first.stops.iter().map(|st| st.delta_set).collect();
            let top = deltas
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map_or(0, |(k, _)| k);
            for (k, st) in first.stops.iter().enumerate() {
                let d = deltas[k];
                if let Some(e) = stop_ensemble(&recs, st.segment, StopQuantity::Rho) {
                    if e.mean < 0.95 {
                        // key: δ to 1e-3 and the ramp direction (up to the top stop, then down)
                        let key = (d * 1000.0).round() as i64 * 2 + i64::from(k > top);
                        by_delta.entry(key).or_default().push((p, e));
                    }
                }
            }
        }
        let (mut chi2, mut dof, mut n) = (0.0, 0, 0);
        for v in by_delta.values() {
            if let Some((c, d)) = chi2_consistency(v) {
                chi2 += c;
                dof += d;
                n += 1;
            }
        }
        if dof > 0 {
            let _ = writeln!(s, "Fluid branch, {engine}: ρ at equal δ and direction across pressures, χ² = {chi2:.1} for {dof} dof over {n} stops (errors with the seed spread and drift).\n");
        }
    }
}

/// ρ against measured δ of every ramp, both engines, with the theory's
/// stable branches (the Letter's F).
fn collapse_plot(out: &Path, ramps: &[Ramp], plots: &mut Vec<String>) -> Result<()> {
    let colors = granflow::plot::PALETTE;
    let mut series = Vec::new();
    for (k, &(p, (_, native, reference))) in ramps.iter().enumerate() {
        for (engine, recs) in [("native", native), ("LAMMPS", reference)] {
            series.push(Series {
                label: format!("P_ext = {p:.0} {engine}"),
                color: colors[(2 * k + usize::from(engine == "LAMMPS")) % colors.len()],
                points: recs
                    .iter()
                    .flat_map(|r| r.stops.iter())
                    .map(|st| (st.result.delta.mean, st.result.rho.mean, st.result.rho.err))
                    .collect(),
                line: false,
            });
        }
    }
    // the theory's stable branches with the Letter's F: fluid ρ−(δ) and the solid state
    let m = ModelParams::default();
    let theory: Vec<(f64, f64, f64)> = (0..=200)
        .filter_map(|k| {
            let d = 0.1 + 0.36 * k as f64 / 200.0;
            m.roots(d).minus.map(|r| (d, r, 0.0))
        })
        .collect();
    let solid: Vec<(f64, f64, f64)> = (0..=200)
        .map(|k| 0.1 + 0.36 * k as f64 / 200.0)
        .filter(|&d| m.df_drho(1.0, d) < 0.0)
        .map(|d| (d, 1.0, 0.0))
        .collect();
    series.push(Series {
        label: "theory ρ− (Letter's F)".into(),
        color: THEORY,
        points: theory,
        line: true,
    });
    series.push(Series {
        label: "theory solid, stable".into(),
        color: LETTER,
        points: solid,
        line: true,
    });
    save(
        out,
        "rho-delta-all-pressures.png".to_string(),
        "ρ against measured δ, all pressures and both engines",
        "δ = −σ_yx/P_ext",
        "ρ",
        &series,
        plots,
    )
}

/// Flowing stops of all ramp runs of one engine as (γ̇, −σ^f_yx) points.
fn viscosity_points(o: &Validation, side: Side) -> Vec<Point> {
    o.stat
        .iter()
        .filter(|(sc, _, _)| sc.kind == StatKind::Ramp)
        .flat_map(|(_, n, r)| side.of(n, r).iter())
        .flat_map(|r| r.stops.iter())
        .filter(|st| st.result.rho.mean < 0.95)
        .map(|st| {
            let sf = st.result.sigma_fluid[3];
            Point {
                x: st.result.gamma_dot,
                y: Estimate {
                    mean: -sf.mean,
                    err: sf.err,
                },
            }
        })
        .filter(|p| p.x.mean.is_finite() && p.y.mean.is_finite())
        .collect()
}

/// μ_f(γ̇) fitted to the Couette stops (Newtonian and shear-thinning) and
/// the thick-layer profiles of each engine fitted (D free) with each law.
pub fn shear_thinning(
    root: &Path,
    out: &Path,
    o: &Validation,
    layers: &[LayerPlot],
    plots: &mut Vec<String>,
) -> Result<String> {
    let mut s = String::new();
    let pts = viscosity_points(o, Side::Native);
    if pts.is_empty() {
        return Ok(s);
    }
    let newton = fit::fit_mu_f(&pts);
    let thin = fit::fit_shear_thinning(&pts);
    let _ = writeln!(s, "\n## Beyond the Letter: rate-dependent μ_f(γ̇)\n");
    let _ = writeln!(s, "Fitted to the flowing stops (ρ < 0.95) of every native Couette ramp ({} points): Newtonian μ_f (low-γ̇ points) {}; Cross law −σ^f_yx = μ∞γ̇ + (μ0 − μ∞)γ̇/(1 + γ̇/γ̇_c): {}.\n",
        pts.len(),
        match &newton { Ok((f, g)) => format!("{:.2} ± {:.2} (γ̇ ≤ {g:.2})", f.params[0].mean, f.params[0].err), Err(why) => format!("no fit ({why})") },
        thin.as_ref().map_or("no fit".into(), cross_law));
    let models = mu_f_laws(newton.as_ref().ok().map(|(f, _)| f), thin.as_ref());
    let _ = writeln!(s, "Thick layers fitted with each law (the Letter's F and q otherwise; D free): RMS residual of ρ(y) and Vx(y) at the best D. A law improves a case when both residuals drop.\n\n| scene | engine | μ_f law | D | RMS ρ | RMS Vx |\n|---|---|---|---|---|---|");
    for (sc, native, reference) in o
        .stat
        .iter()
        .filter(|(sc, _, _)| sc.kind == StatKind::Layer)
    {
        let Ok(scene) = Scene::load(&root.join(&sc.path)) else {
            continue;
        };
        let plot = layers.iter().find(|l| l.name == sc.name);
        for (engine, recs, letter_fit) in [
            ("native", native, plot.map(|p| p.native_fit)),
            ("LAMMPS", reference, plot.map(|p| p.reference_fit)),
        ] {
            if let Some(r) = recs.first() {
                let row = LawRow {
                    name: &sc.name,
                    engine,
                    case: LayerCase::of(&scene),
                };
                row.write(&mut s, r, &models, letter_fit);
            }
        }
    }
    law_plot(out, &pts, &models, plots)?;
    Ok(s)
}

/// The fitted Cross law and what it says about the rate dependence.
fn cross_law(f: &Fit) -> String {
    let (m0, mi) = (f.params[0], f.params[1]);
    let z = (mi.mean - m0.mean) / (m0.err.powi(2) + mi.err.powi(2)).sqrt();
    let trend = if z > 2.0 {
        "shear-thickening (μ∞ > μ0 beyond 2σ)"
    } else if z < -2.0 {
        "shear-thinning (μ∞ < μ0 beyond 2σ)"
    } else {
        "no significant rate dependence (|μ∞ − μ0| within 2σ)"
    };
    format!(
        "μ0 = {:.2} ± {:.2}, μ∞ = {:.2} ± {:.2}, γ̇_c = {:.3} ± {:.3} (χ²/ν = {:.2}): {trend}",
        m0.mean, m0.err, mi.mean, mi.err, f.params[2].mean, f.params[2].err, f.chi2_red
    )
}

/// The rows of one thick-layer record in the μ_f-law table.
struct LawRow<'a> {
    name: &'a str,
    engine: &'a str,
    case: LayerCase,
}

impl LawRow<'_> {
    /// One row per law: D fitted with that law (the Letter's, first, was
    /// fitted to this record for the layer section already: `letter_fit`)
    /// and the RMS residuals at that D.
    fn write(
        &self,
        s: &mut String,
        r: &RunRecord,
        models: &[(String, ModelParams)],
        letter_fit: Option<Option<UnitDFit>>,
    ) {
        let (name, engine) = (self.name, self.engine);
        for (k, (label, m)) in models.iter().enumerate() {
            let fit = match (k, letter_fit) {
                (0, Some(f)) => f,
                _ => layer_run::fit_d_unit(m, r, self.case),
            };
            match fit {
                Some(UnitDFit { d, err: e, .. }) => {
                    let (rr, rv) =
                        layer_run::rms(m, r, self.case, d).unwrap_or((f64::NAN, f64::NAN));
                    let _ = writeln!(
                        s,
                        "| {name} | {engine} | {label} | {d:.2} ± {e:.2} | {rr:.4} | {rv:.3} |"
                    );
                }
                None => {
                    let _ = writeln!(s, "| {name} | {engine} | {label} | no fit | – | – |");
                }
            }
        }
    }
}

/// The native stops' −σ^f_yx against γ̇ with each law's curve.
fn law_plot(
    out: &Path,
    pts: &[Point],
    models: &[(String, ModelParams)],
    plots: &mut Vec<String>,
) -> Result<()> {
    let mut series = vec![Series {
        label: "−σ^f_yx native stops".into(),
        color: NATIVE,
        points: pts.iter().map(|p| (p.x.mean, p.y.mean, p.y.err)).collect(),
        line: false,
    }];
    let gmax = pts.iter().map(|p| p.x.mean).fold(0.0, f64::max).max(0.1);
    let curve = |m: &ModelParams| -> Vec<(f64, f64, f64)> {
        (0..=100)
            .map(|k| {
                let g = gmax * k as f64 / 100.0;
                (g, m.fluid_stress(g).0, 0.0)
            })
            .collect()
    };
    for ((label, m), color) in models.iter().zip([LETTER, THEORY, LAMMPS]) {
        series.push(Series {
            label: label.clone(),
            color,
            points: curve(m),
            line: true,
        });
    }
    save(
        out,
        "mu-f-shear-thinning.png".to_string(),
        "fluid shear stress against strain rate: μ_f laws",
        "γ̇",
        "−σ^f_yx",
        &series,
        plots,
    )
}

/// The μ_f laws tried on the thick layers: the Letter's, the fitted
/// Newtonian μ_f and the fitted Cross law (those that converged).
fn mu_f_laws(newton: Option<&Fit>, thin: Option<&Fit>) -> Vec<(String, ModelParams)> {
    let mut models: Vec<(String, ModelParams)> =
        vec![("Letter μ_f = 12".into(), ModelParams::default())];
    if let Some(f) = newton {
        models.push((
            format!("Newtonian μ_f = {:.2}", f.params[0].mean),
            ModelParams {
                mu_f: f.params[0].mean,
                ..ModelParams::default()
            },
        ));
    }
    if let Some(f) = thin {
        models.push((
            "Cross law (fitted)".into(),
            ModelParams {
                mu_f: f.params[0].mean,
                shear_thinning: Some(ShearThinning {
                    gdot_c: f.params[2].mean,
                    n: 1.0,
                    mu_inf: f.params[1].mean,
                }),
                ..ModelParams::default()
            },
        ));
    }
    models
}
