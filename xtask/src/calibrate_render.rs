//! Rendering of a [`Calibration`]: the markdown section and the PNG plots,
//! pure functions of the computed model (every number is computed once, in
//! `granflow::calibrate`).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use granflow::calibrate::layer::Prediction;
use granflow::calibrate::relations::{branch_model, power_model, two_exponent_model};
use granflow::calibrate::{Calibration, Constant, Group};
use granflow::fit::{FitResult, Model};
use granflow::plot::{chart, RGBColor, Series};

fn pm(mean: f64, err: f64) -> String {
    if !mean.is_finite() {
        "–".into()
    } else if err.is_finite() {
        format!("{mean:.4} ± {err:.4}")
    } else {
        format!("{mean:.4}")
    }
}

fn cell(c: Option<&Constant>) -> String {
    match c {
        None => "–".into(),
        Some(c) if !c.converged => format!(
            "no fit: {}",
            c.reason.as_deref().unwrap_or("did not converge")
        ),
        Some(c) => {
            let bound = if c.at_bound {
                "at its bound, not fitted; "
            } else {
                ""
            };
            if c.dof > 0 && c.chi2.is_finite() {
                format!(
                    "{} ({bound}χ²/ν = {:.2}/{}, {} points)",
                    pm(c.mean, c.err),
                    c.chi2,
                    c.dof,
                    c.points_used
                )
            } else {
                format!("{} ({bound}{} points)", pm(c.mean, c.err), c.points_used)
            }
        }
    }
}

fn find<'a>(
    cal: &'a Calibration,
    name: &str,
    engine: &str,
    p: Option<f64>,
    case: &Option<String>,
) -> Option<&'a Constant> {
    cal.constants
        .iter()
        .find(|c| c.name == name && c.engine == engine && c.p_ext == p && &c.case == case)
}

fn constants_table(s: &mut String, cal: &Calibration) {
    let _ = writeln!(
        s,
        "| constant | P_ext | native | LAMMPS | z | pass |\n|---|---|---|---|---|---|"
    );
    let mut keys: Vec<(String, Option<f64>, Option<String>)> = Vec::new();
    for c in &cal.constants {
        let k = (c.name.clone(), c.p_ext, c.case.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (name, p, case) in keys {
        let at = match p {
            Some(p) => format!("{name} @ P_ext = {p}"),
            None => format!("{name} (pooled)"),
        };
        let quantity = match &case {
            Some(case) => format!("{at}, {case}"),
            None => at,
        };
        let check = cal.checks.iter().find(|c| c.quantity == quantity);
        let _ = writeln!(
            s,
            "| {name} | {}{} | {} | {} | {} | {} |",
            p.map_or("pooled".into(), |p| format!("{p}")),
            case.as_ref().map_or(String::new(), |c| format!(" ({c})")),
            cell(find(cal, &name, "native", p, &case)),
            cell(find(cal, &name, "lammps", p, &case)),
            check.map_or("–".into(), |c| {
                if c.z.is_finite() {
                    format!("{:.2}", c.z)
                } else {
                    "–".into()
                }
            }),
            check.map_or("–".into(), |c| {
                if c.pass {
                    "yes".into()
                } else {
                    format!(
                        "**no**{}",
                        c.reason
                            .as_deref()
                            .map_or(String::new(), |r| format!(" ({r})"))
                    )
                }
            }),
        );
    }
}

fn d_cell(p: &Prediction, series: &str) -> String {
    match p.fits.iter().find(|f| f.series == series) {
        Some(f) if f.converged => format!(
            "{} (χ²/ν = {:.1})",
            pm(f.d, f.err),
            f.chi2 / f.dof.max(1) as f64
        ),
        Some(f) => format!("no fit: {}", f.reason.as_deref().unwrap_or("")),
        None => "–".into(),
    }
}

fn layer_table(s: &mut String, cal: &Calibration) {
    let _ = writeln!(
        s,
        "| case | engine | constants | top bins | D (ρ) | D (Vx) | D (joint) | RMS ρ / Vx at joint D | τ theory (joint D) | τ MD |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for p in &cal.layers {
        let joint = p.fits.iter().find(|f| f.series == "joint");
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            p.case,
            p.engine,
            p.constants,
            if p.top_bins { "kept" } else { "dropped" },
            d_cell(p, "rho"),
            d_cell(p, "vx"),
            d_cell(p, "joint"),
            joint.map_or("–".into(), |f| format!("{:.3} / {:.3}", f.rms.0, f.rms.1)),
            joint.map_or("–".into(), |f| format!("{:.3}", f.tau)),
            pm(p.tau_md.mean, p.tau_md.err),
        );
    }
}

/// Whether one D describes both profiles: D(ρ) and D(Vx) agree within
/// `Z_TOL` σ (4, the engine checks' level).
fn one_d_verdict(p: &Prediction) -> String {
    let f = |s: &str| p.fits.iter().find(|f| f.series == s && f.converged);
    match (f("rho"), f("vx")) {
        (Some(a), Some(b)) => {
            let z = (a.d - b.d).abs() / (a.err.powi(2) + b.err.powi(2)).sqrt();
            format!(
                "{} {} ({} constants): D(ρ) = {:.3} and D(Vx) = {:.3} differ by {z:.1}σ: {}",
                p.case,
                p.engine,
                p.constants,
                a.d,
                b.d,
                if z <= granflow::compare::ensemble::Z_TOL {
                    "one D describes both"
                } else {
                    "no single D describes both"
                }
            )
        }
        _ => format!(
            "{} {} ({} constants): a D fit failed",
            p.case, p.engine, p.constants
        ),
    }
}

fn est(e: Option<granflow::measure::stats::Estimate>) -> String {
    e.map_or("–".into(), |e| pm(e.mean, e.err))
}

fn verdict(v: Option<bool>, yes: &str, no: &str) -> String {
    match v {
        Some(true) => yes.into(),
        Some(false) => format!("**{no}**"),
        None => "–".into(),
    }
}

/// δ1 and δ2 of the ramps beside the fitted F's stability limits.
fn thresholds_table(s: &mut String, cal: &Calibration) {
    let _ = writeln!(s, "\n## Jump points against the fitted F's stability limits\n\nA slow ramp yields between the Maxwell point and the solid's stability limit (δ_M ≤ δ1 ≤ δ_solid) and jams between δ* and δ_M; \"within\" allows {z} combined standard errors. δ* is fitted inside the jam bracket, so δ2 against δ* is a consistency check; δ1 against δ_solid is a test (docs/calibration.md §3.4).\n\n| engine | P_ext | runs | δ1 (up) | δ_M | δ_solid | δ1 within | δ2 (down) | δ* | δ2 within |\n|---|---|---|---|---|---|---|---|---|---|", z = granflow::calibrate::thresholds::BEYOND_Z);
    for t in &cal.thresholds {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            t.engine,
            t.p_ext.map_or("pooled".into(), |p| format!("{p}")),
            t.runs,
            est(t.delta1),
            est(t.delta_maxwell),
            t.delta_solid.map_or_else(
                || t.reason.clone().unwrap_or("–".into()),
                |e| pm(e.mean, e.err)
            ),
            verdict(t.up_within, "yes", "no"),
            est(t.delta2),
            est(t.delta_star),
            verdict(t.down_within, "yes", "no"),
        );
    }
}

/// The markdown section.
pub fn markdown(cal: &Calibration, plots: &[String]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Calibration: the Letter's relations per engine\n");
    let _ = writeln!(s, "Rules and the order of the steps: docs/calibration.md. Every constant comes from stationary fluid-branch stops of the full tier's Couette ramps (both directions), per engine; errors are the largest of the fit's covariance (× sqrt(χ²/ν) when > 1), the profile likelihood and the jackknife over seeds.\n");
    let _ = writeln!(s, "## Data used\n\n| engine | P_ext | stops used | solid | creeping | drifting | jam bracket (δ) |\n|---|---|---|---|---|---|---|");
    for sel in &cal.selection {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            sel.engine,
            sel.p_ext.map_or("pooled".into(), |p| format!("{p}")),
            sel.used,
            sel.excluded.solid,
            sel.excluded.creeping,
            sel.excluded.not_stationary,
            sel.bracket
                .map_or("–".into(), |(a, b)| format!("[{a:.2}, {b:.2}]")),
        );
    }
    let _ = writeln!(s, "\n## Constants\n");
    constants_table(&mut s, cal);
    let _ = writeln!(s, "\n## Collapse across P_ext (χ² of one common value)\n\n| constant | engine | χ²/ν | p | collapses |\n|---|---|---|---|---|");
    for c in &cal.collapse {
        let _ = writeln!(
            s,
            "| {} | {} | {:.2}/{} | {:.3} | {} |",
            c.name,
            c.engine,
            c.chi2,
            c.dof,
            c.p_value,
            if c.collapses { "yes" } else { "**no**" }
        );
    }
    let _ = writeln!(
        s,
        "\n## Local exponent of q and q_x (does a power law describe the data?)\n"
    );
    for g in cal.groups.iter().filter(|g| g.p_ext.is_none()) {
        for (name, d) in [("q", &g.relations.q_drift), ("q_x", &g.relations.qx_drift)] {
            let _ = match d {
                Ok(d) => writeln!(
                    s,
                    "- {} {name}: local exponent {:.2} → {:.2} over the data, slope {} (z = {:.1}): {}",
                    g.engine,
                    d.range.0,
                    d.range.1,
                    pm(d.slope.mean, d.slope.err),
                    d.z,
                    if d.z > granflow::calibrate::relations::DRIFT_Z { "drifts, the power law does not describe the data" } else { "no significant drift" }
                ),
                Err(e) => writeln!(s, "- {} {name}: {e}", g.engine),
            };
        }
    }
    thresholds_table(&mut s, cal);
    let _ = writeln!(s, "\n## What the theory uses\n");
    for f in &cal.forms {
        let _ = writeln!(s, "- {f}");
    }
    let _ = writeln!(s, "\n## Thick layer: D fitted with each constant set\n");
    layer_table(&mut s, cal);
    let _ = writeln!(s);
    for p in cal.layers.iter().filter(|p| !p.top_bins) {
        let _ = writeln!(s, "- {}", one_d_verdict(p));
    }
    let failed = cal.checks.iter().filter(|c| !c.pass).count();
    let _ = writeln!(s, "\n## Checks\n\n{} cross-engine checks of constants, {failed} failed (tier \"calibration\" in calibration.json).\n", cal.checks.len());
    for p in plots {
        let _ = writeln!(s, "![{p}]({p})");
    }
    s
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

fn curve(f: &FitResult, m: &dyn Model, x0: f64, x1: f64) -> Vec<(f64, f64, f64)> {
    let Ok(f) = f else { return Vec::new() };
    let p: Vec<f64> = f.params.iter().map(|e| e.mean).collect();
    (0..=100)
        .map(|k| {
            let x = x0 + (x1 - x0) * k as f64 / 100.0;
            (x, m.eval(x, &p), 0.0)
        })
        .collect()
}

fn pooled(cal: &Calibration) -> Vec<&Group> {
    cal.groups.iter().filter(|g| g.p_ext.is_none()).collect()
}

fn q_plot(out: &Path, cal: &Calibration, k: usize, name: &str) -> Result<String> {
    let mut series = Vec::new();
    for (i, g) in pooled(cal).into_iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        series.push(Series {
            label: format!("{} stops", g.engine),
            color: c,
            points: g
                .points
                .iter()
                .map(|p| (p.rho.mean, p.q[k].mean, p.q[k].err))
                .collect(),
            line: false,
        });
        let (pw, two) = match k {
            0 => (&g.relations.q_power, &g.relations.q_two),
            1 => (&g.relations.qx_power, &g.relations.qx_two),
            _ => (&g.relations.qy_two, &g.relations.qy_two),
        };
        if k < 2 {
            series.push(Series {
                label: format!("{} (1−ρ)^a", g.engine),
                color: c,
                points: curve(pw, &power_model(), 0.0, 0.95),
                line: true,
            });
        }
        series.push(Series {
            label: format!("{} (1−ρ^c)^b", g.engine),
            color: COLORS[(i + 3) % COLORS.len()],
            points: curve(two, &two_exponent_model(), 0.0, 0.95),
            line: true,
        });
    }
    let file = format!("calibration-{name}.png");
    chart(
        &out.join(&file),
        &format!("{name}(ρ): stationary fluid-branch stops"),
        "ρ",
        name,
        &series,
        false,
    )?;
    Ok(file)
}

fn residual_plot(out: &Path, cal: &Calibration) -> Result<String> {
    let mut series = Vec::new();
    for (i, g) in pooled(cal).into_iter().enumerate() {
        for (fit, m, label) in [
            (
                &g.relations.q_power,
                &power_model() as &dyn Model,
                "(1−ρ)^a",
            ),
            (
                &g.relations.q_two,
                &two_exponent_model() as &dyn Model,
                "(1−ρ^c)^b",
            ),
        ] {
            let Ok(f) = fit else { continue };
            let p: Vec<f64> = f.params.iter().map(|e| e.mean).collect();
            series.push(Series {
                label: format!("{} {label}", g.engine),
                color: COLORS[(2 * i + usize::from(label.contains('c'))) % COLORS.len()],
                points: g
                    .points
                    .iter()
                    .map(|pt| {
                        (
                            pt.rho.mean,
                            (pt.q[0].mean - m.eval(pt.rho.mean, &p)) / pt.q[0].err.max(1e-6),
                            0.0,
                        )
                    })
                    .collect(),
                line: false,
            });
        }
    }
    let file = "calibration-q-residuals.png".to_string();
    chart(
        &out.join(&file),
        "q(ρ): residuals / error",
        "ρ",
        "(data − fit)/σ",
        &series,
        false,
    )?;
    Ok(file)
}

fn viscosity_plot(out: &Path, cal: &Calibration) -> Result<String> {
    let mut series = Vec::new();
    for (i, g) in cal.groups.iter().filter(|g| g.p_ext.is_some()).enumerate() {
        let c = COLORS[i % COLORS.len()];
        let label = format!("{} P={}", g.engine, g.p_ext.unwrap_or(0.0));
        series.push(Series {
            label: label.clone(),
            color: c,
            points: g
                .points
                .iter()
                .map(|p| (p.gamma_dot.mean, p.fluid_shear.mean, p.fluid_shear.err))
                .collect(),
            line: false,
        });
        if let Ok(f) = &g.relations.mu_f {
            let mu = f.params[0].mean;
            let gm = g.relations.mu_f_gdot_max;
            series.push(Series {
                label: format!("{label}: μ_f = {mu:.2}"),
                color: c,
                points: vec![(0.0, 0.0, 0.0), (gm, mu * gm, 0.0)],
                line: true,
            });
        }
    }
    let file = "calibration-viscosity.png".to_string();
    chart(
        &out.join(&file),
        "−σ^f_yx against γ̇ (line: μ_f on the low-γ̇ window)",
        "γ̇",
        "−σ^f_yx",
        &series,
        false,
    )?;
    Ok(file)
}

fn branch_plot(out: &Path, cal: &Calibration) -> Result<String> {
    let mut series = Vec::new();
    for (i, g) in pooled(cal).into_iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        series.push(Series {
            label: format!("{} stops", g.engine),
            color: c,
            points: g
                .points
                .iter()
                .map(|p| (p.delta.mean, p.rho.mean, p.rho.err))
                .collect(),
            line: false,
        });
        series.push(Series {
            label: format!("{} F fluid branch", g.engine),
            color: c,
            points: curve(&g.relations.branch, &branch_model(), 0.2, 0.48),
            line: true,
        });
        if let Some((a, b)) = g.relations.bracket {
            series.push(Series {
                label: format!("{} jam bracket", g.engine),
                color: COLORS[(i + 3) % COLORS.len()],
                points: vec![(a, 1.0, 0.0), (b, 1.0, 0.0)],
                line: false,
            });
        }
    }
    let file = "calibration-branch.png".to_string();
    chart(
        &out.join(&file),
        "ρ(δ): fluid branch of F, δ* bounded by the jam bracket",
        "δ",
        "ρ",
        &series,
        false,
    )?;
    Ok(file)
}

fn layer_plots(out: &Path, cal: &Calibration) -> Result<Vec<String>> {
    let mut files = Vec::new();
    let mut cases: Vec<&str> = cal.layers.iter().map(|p| p.case.as_str()).collect();
    cases.dedup();
    cases.sort_unstable();
    cases.dedup();
    for case in cases {
        for (col, name) in [(1usize, "rho"), (3, "vx")] {
            let mut series = Vec::new();
            for (i, p) in cal
                .layers
                .iter()
                .filter(|p| p.case == case && !p.top_bins)
                .enumerate()
            {
                let c = COLORS[i % COLORS.len()];
                if p.constants == "calibrated" {
                    series.push(Series {
                        label: format!("{} MD", p.engine),
                        color: c,
                        points: p.data.iter().map(|b| (b[0], b[col], b[col + 1])).collect(),
                        line: false,
                    });
                }
                let d = p
                    .fits
                    .iter()
                    .find(|f| f.series == "joint")
                    .map_or(f64::NAN, |f| f.d);
                series.push(Series {
                    label: format!("{} theory, {} constants, D = {d:.2}", p.engine, p.constants),
                    color: c,
                    points: p
                        .theory
                        .iter()
                        .map(|t| (t.0, if col == 1 { t.1 } else { t.2 }, 0.0))
                        .collect(),
                    line: true,
                });
            }
            let file = format!("calibration-{case}-{name}.png");
            chart(
                &out.join(&file),
                &format!("{case}: {name}(y), theory at the joint D"),
                "y",
                name,
                &series,
                false,
            )?;
            files.push(file);
        }
    }
    Ok(files)
}

/// Write every plot into `out`; their file names.
pub fn plots(out: &Path, cal: &Calibration) -> Result<Vec<String>> {
    granflow::plot::register_font()?;
    let mut v = vec![
        q_plot(out, cal, 0, "q")?,
        residual_plot(out, cal)?,
        q_plot(out, cal, 1, "q_x")?,
        q_plot(out, cal, 2, "q_y")?,
        viscosity_plot(out, cal)?,
        branch_plot(out, cal)?,
    ];
    v.extend(layer_plots(out, cal)?);
    Ok(v)
}
