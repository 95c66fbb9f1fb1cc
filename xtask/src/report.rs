//! The validation report: `report.md`, `summary.json` and the PNG plots,
//! written atomically into the output directory.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use granflow::compare::analysis::LetterFits;
use granflow::compare::error_time::{self, ErrorTimeRow};
use granflow::compare::layer_run::LayerCase;
use granflow::compare::suite::StatKind;
use granflow::dump::writer::write_atomic;
use granflow::measure::fit::Fit;
use granflow::measure::stats::Estimate;
use granflow::theory::homogeneous::thresholds;
use rayon::prelude::*;

use crate::plots;
use granflow::compare::validation::Validation;

fn pm(e: &Estimate) -> String {
    if e.mean.is_finite() {
        format!("{:.4} ± {:.4}", e.mean, e.err)
    } else {
        "–".into()
    }
}

/// Parameter k of a fit with the fit's χ²/ν and points; or why there is no
/// fit, on the fit's first parameter's row (`first`).
fn fit_param(f: &Result<Fit, String>, k: usize, first: bool) -> String {
    match f {
        Ok(f) => format!(
            "{} (χ²/ν = {:.2}, {} points)",
            pm(&f.params[k]),
            f.chi2_red,
            f.n
        ),
        Err(why) if first => format!("– (no fit: {why})"),
        Err(_) => "–".into(),
    }
}

/// Write report.md, summary.json and the plots.
pub fn write(root: &Path, out: &Path, o: &Validation) -> Result<()> {
    let mut s = String::new();
    header(&mut s, o);
    deterministic(&mut s, o);
    dt_sweep(&mut s, root, out);
    letter_tables(&mut s, o);
    statistical(&mut s, o);
    stationarity(&mut s, o);
    let etime = error_against_time(&mut s, root, o);
    let layer_plots = layers(&mut s, root, o)?;
    let mut extra_plots = Vec::new();
    s.push_str(&crate::sections::relaxation(out, o, &mut extra_plots)?);
    s.push_str(&crate::sections::collapse(root, out, o, &mut extra_plots)?);
    s.push_str(&crate::sections::shear_thinning(
        root,
        out,
        o,
        &layer_plots,
        &mut extra_plots,
    )?);
    let _ = writeln!(s, "\n## Plots\n");
    let mut written = plots::write_all(out, o, &etime, &layer_plots)?;
    written.extend(extra_plots);
    for p in written {
        let _ = writeln!(s, "![{p}]({p})");
    }
    write_atomic(&out.join("report.md"), s.as_bytes())?;
    let summary = serde_json::to_vec_pretty(&o.checks)?;
    write_atomic(&out.join("summary.json"), &summary)?;
    granflow::table::write_table(
        out,
        "checks",
        &granflow::compare::analysis::checks_table(&o.checks),
    )?;
    Ok(())
}

/// Title, where the reference records came from, the check count and the
/// compute behind the statistical tier.
fn header(s: &mut String, o: &Validation) {
    let source = if o.from_golden {
        "the committed golden records of both engines (`validate --from-golden`: nothing was run but the deterministic tier)"
    } else if o.live {
        "LAMMPS run live (`lmp` on PATH)"
    } else {
        "LAMMPS NOT installed: the reference side comes from the committed golden results (golden/)"
    };
    let _ = writeln!(
        s,
        "# Validation report ({} tier)\n\nReference: {source}.\n",
        o.tier.name()
    );
    let npass = o.checks.iter().filter(|c| c.pass).count();
    let _ = writeln!(
        s,
        "{} checks, {} pass, {} fail; wall time {:.0} s on {} cores.\n",
        o.checks.len(),
        npass,
        o.checks.len() - npass,
        o.wall_s,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );

    let (nw, rw): (f64, f64) = o.stat.iter().fold((0.0, 0.0), |(a, b), (_, n, r)| {
        (
            a + n.iter().map(|x| x.wall_s).sum::<f64>(),
            b + r.iter().map(|x| x.wall_s).sum::<f64>(),
        )
    });
    let _ = writeln!(
        s,
        "Compute behind the statistical tier (all runs, including runs resumed from earlier invocations): native {nw:.0} s, LAMMPS {rw:.0} s.\n"
    );
}

/// The trajectory comparison, frame by frame.
fn deterministic(s: &mut String, o: &Validation) {
    let _ = writeln!(s, "## Deterministic tier (trajectories, frame by frame)\n");
    let _ = writeln!(s, "| scene | engine | source | frames | position | velocity | spin | force | divergence step | perturbed native diverges | tolerance | pass |\n|---|---|---|---|---|---|---|---|---|---|---|---|");
    for d in &o.det {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1e} | {:.1e} | {:.1e} | {:.1e} | {} | {} | {:e} | {} |",
            d.scene,
            d.engine,
            d.source,
            d.frames,
            d.max.pos,
            d.max.vel,
            d.max.spin,
            d.max.force,
            d.divergence_step.map_or("–".into(), |x| x.to_string()),
            d.perturbed_divergence_step
                .map_or("–".into(), |x| x.to_string()),
            d.tol,
            match &d.reason {
                None => "yes".to_string(),
                Some(why) => format!("**NO**: {why}"),
            }
        );
    }
    let _ = writeln!(s, "\nRelative to the mean diameter (positions, modulo the periodic box), the largest speed, speed/radius and force of the run. Chaotic scenes (settle-200, shear-200) are compared until the first frame above the tolerance, and pass only if that divergence is round-off amplification (src/compare/roundoff.rs): the first frame agrees to 1e-12, at least 10 frames agree, and the divergence step is 0.2–5 times that of a native run against itself with every position perturbed by 1e-15 (the column \"perturbed native diverges\").\n");
}

/// Error against time step of the native integrator alone.
fn dt_sweep(s: &mut String, root: &Path, out: &Path) {
    let _ = writeln!(s, "## Error against time step (deterministic scenes, native)\n\nFinal state at dt against a run at dt = {:e} (src/compare/convergence.rs): max position and velocity error over grains, and the fitted order. Contacts begin and end between steps and the Hooke force and Coulomb cap have kinks, so the scheme is first order overall (docs/stability.md).\n", granflow::compare::convergence::DT_REF);
    let _ = writeln!(s, "| scene | dt = 1e-4 | 5e-5 | 2.5e-5 | 1.25e-5 | order (x) | order (v) |\n|---|---|---|---|---|---|---|");
    // the scenes' sweeps in parallel, the table in this order
    let names = ["head-on", "oblique", "wall-bounce", "rolling"];
    let sweeps: Vec<_> = names
        .par_iter()
        .map(|name| {
            let scene = root.join(format!("scenes/verify/{name}.toml"));
            granflow::compare::convergence::dt_sweep(&scene, &out.join("runs/dt").join(name))
        })
        .collect();
    for (name, sweep) in names.iter().zip(sweeps) {
        match sweep {
            Ok(rows) => {
                let cells: Vec<String> = rows
                    .iter()
                    .map(|r| format!("{:.1e} / {:.1e}", r.err_x, r.err_v))
                    .collect();
                let _ = writeln!(
                    s,
                    "| {name} | {} | {:.2} | {:.2} |",
                    cells.join(" | "),
                    granflow::compare::convergence::fitted_order(&rows, false),
                    granflow::compare::convergence::fitted_order(&rows, true)
                );
            }
            Err(e) => {
                let _ = writeln!(s, "| {name} | ({e}) | | | | | |");
            }
        }
    }
    let _ = writeln!(s);
}

/// The Letter's numbers beside each engine's fits, per ramp scene.
fn letter_tables(s: &mut String, o: &Validation) {
    let _ = writeln!(s, "## The Letter's numbers beside ours\n");
    if o.tier == granflow::compare::suite::Tier::Quick {
        let _ = writeln!(s, "Quick tier: the 2 τ holds are not stationary (see Stationarity below), so these fits are **transient**: a check of the pipeline, not the calibration. The calibration (stationary stops of the full tier, every constant per engine with χ², dof and errors from seeds, compared between the engines) is `cargo xtask calibrate` (docs/calibration.md).\n");
    }
    for (scene, nf, rf) in &o.fits {
        let _ = writeln!(
            s,
            "### {scene}\n\n| quantity | Letter | native | LAMMPS |\n|---|---|---|---|"
        );
        let ens = |e: &Option<granflow::compare::ensemble::EnsembleEstimate>| {
            e.map_or("–".into(), |e| {
                format!("{:.3} ± {:.3} (n = {})", e.mean, e.err, e.n)
            })
        };
        let _ = writeln!(
            s,
            "| δ1 (ramp up: solid yields) | ≈ 0.32 | {} | {} |",
            ens(&nf.delta1),
            ens(&rf.delta1)
        );
        let _ = writeln!(
            s,
            "| δ2 (ramp down: jams again) | ≈ 0.23 | {} | {} |",
            ens(&nf.delta2),
            ens(&rf.delta2)
        );
        type Cell = fn(&LetterFits) -> String;
        let rows: [(&str, &str, Cell); 8] = [
            ("q = (1−ρ)^a: a", "2.5", |f| fit_param(&f.q, 0, true)),
            ("q_x = (1−ρ)^b: b", "1.9", |f| fit_param(&f.q_x, 0, true)),
            ("q_y = (1−ρ^c)^b': c", "1.2", |f| {
                fit_param(&f.q_y, 0, true)
            }),
            ("q_y: b'", "1.9", |f| fit_param(&f.q_y, 1, false)),
            ("μ_f (σ^f_yx = μ_f γ̇, small γ̇)", "≈ 12", |f| match &f.mu_f {
                Ok((m, g)) => format!("{} (γ̇ ≤ {g:.2})", pm(&m.params[0])),
                Err(why) => format!("– (no fit: {why})"),
            }),
            ("ρ*", "0.6", |f| fit_param(&f.branch, 0, true)),
            ("A", "25", |f| fit_param(&f.branch, 1, false)),
            ("δ*", "0.26", |f| fit_param(&f.branch, 2, false)),
        ];
        for (label, letter, cell) in rows {
            let _ = writeln!(s, "| {label} | {letter} | {} | {} |", cell(nf), cell(rf));
        }
        // theory thresholds with the fitted F
        let th = |f: &LetterFits| match thresholds(&f.model()) {
            Ok(t) => format!(
                "solid unstable above {}; no fluid branch below {:.3}{}",
                t.delta_solid_closed
                    .map_or("–".into(), |x| format!("{x:.3}")),
                t.delta_fluid_closed,
                if f.branch_params().is_some() {
                    ""
                } else {
                    " (the Letter's F: the branch fit failed)"
                }
            ),
            Err(e) => format!("({e})"),
        };
        let _ = writeln!(s, "| theory with the fitted F (the Letter's where the fit failed) | solid unstable above 0.302; no fluid branch below 0.260 | {} | {} |\n", th(nf), th(rf));
        // does the fitted theory bracket the measured jumps? (a quasi-static
        // ramp yields at or below the solid-stability limit and jams at or
        // above δ*; computed, not assumed)
        let bracket = |f: &LetterFits| -> String {
            let Ok(t) = thresholds(&f.model()) else {
                return "no thresholds".into();
            };
            let up = match (f.delta1, t.delta_solid_closed) {
                (Some(d1), Some(ds)) => format!(
                    "δ1 = {:.3} {} solid limit {ds:.3}",
                    d1.mean,
                    if d1.mean <= ds + 2.0 * d1.err {
                        "≤"
                    } else {
                        "> (above, beyond 2σ)"
                    }
                ),
                _ => "δ1 or the solid limit undefined".into(),
            };
            let down = match f.delta2 {
                Some(d2) => format!(
                    "δ2 = {:.3} {} δ* {:.3}",
                    d2.mean,
                    if d2.mean + 2.0 * d2.err >= t.delta_fluid_closed {
                        "≥"
                    } else {
                        "< (below, beyond 2σ)"
                    },
                    t.delta_fluid_closed
                ),
                None => "δ2 undefined".into(),
            };
            format!("{up}; {down} ({})", f.model_source())
        };
        let _ = writeln!(s, "Jumps against the theory (a quasi-static ramp yields at or below the solid-stability limit and jams at or above δ*): native {}; LAMMPS {}. Fits: weighted least squares with effective variance, errors scaled by √(χ²/ν) when above 1 (src/measure/fit.rs).\n", bracket(nf), bracket(rf));
    }
}

/// The statistical checks.
fn statistical(s: &mut String, o: &Validation) {
    let _ = writeln!(s, "## Statistical tier (ensembles over seeds)\n");
    let _ = writeln!(s, "Each engine's value is the mean over its seeds; its error is sqrt(max(spread², block error²)/n) (src/compare/ensemble.rs), where a run's error of ρ, γ̇ and the profile bins also carries its drift (half the difference of the half-window means, in quadrature) so that a still-relaxing stop is not compared on its block error alone. z = |a − b|/sqrt(σa² + σb²); a check passes with z ≤ 4 (family-wise false-alarm rate 0.6% over 100 checks of Gaussian errors; where an error is the spread of a few seeds z has heavier, Student-t tails: 1.6% a check beyond 4 with 3 seeds a side) or a difference below the measured absolute floor (golden/README.md). A stop quantity or profile bin that one engine has no estimate of fails; a relaxation time or jump point that only one engine's runs gave (a fit needs a measurable change of ρ, a jump a crossing) is judged by Fisher's exact test on the runs with an estimate, failing at p < 6.3e-5 (that of z > 4; with three runs a side p ≥ 0.1, no evidence either way).\n");
    let single = o.single_run_scenes();
    if !single.is_empty() {
        let _ = writeln!(s, "**One run of an engine** in {}: its errors are within-run only and carry no seed-to-seed spread, so a stop near a transition (where seeds of one engine yield or jam at different δ) or a jammed quantity that differs packing by packing (ν, the bulk ρ(y) bins) can fail without any engine difference. Two or more seeds per engine compare there (the quick tier has 2–3, the full tier 5; docs/letter-scenes.md, golden/README.md).\n", single.join(", "));
    }
    let _ = writeln!(s, "| scene | quantity | native | LAMMPS | z | rel. diff | tolerance | pass |\n|---|---|---|---|---|---|---|---|");
    for c in o.checks.iter().filter(|c| c.tier == "statistical") {
        let _ = writeln!(
            s,
            "| {} | {} | {:.4} ± {:.4} | {:.4} ± {:.4} | {:.2} | {:+.3} | {} | {} |",
            c.scene,
            c.quantity,
            c.native_mean,
            c.native_err,
            c.reference_mean,
            c.reference_err,
            c.z,
            c.rel_diff,
            c.tolerance,
            match (&c.reason, c.pass) {
                (None, true) => "yes".to_string(),
                (None, false) => "**NO**".to_string(),
                (Some(why), true) => format!("yes ({why})"),
                (Some(why), false) => format!("**NO**: {why}"),
            }
        );
    }
}

/// How many stops each run flagged as still relaxing.
fn stationarity(s: &mut String, o: &Validation) {
    let _ = writeln!(s, "\n## Stationarity\n\nStops flagged as still relaxing (drift of ρ or γ̇ between the halves of the record window, or a trend, above 3σ):\n");
    for (sc, native, reference) in &o.stat {
        for (engine, recs) in [("native", native), ("lammps", reference)] {
            let total: usize = recs.iter().map(|r| r.stops.len()).sum();
            let flagged: usize = recs
                .iter()
                .map(|r| r.stops.iter().filter(|st| !st.result.stationary).count())
                .sum();
            let _ = writeln!(
                s,
                "- {} {}: {flagged} of {total} stops; {}",
                sc.name,
                engine,
                lower_bounds(recs)
            );
        }
    }
    let _ = writeln!(s, "\nA lower-bound error is one whose blocking found no plateau (`lower_bound_errors` in the run records, docs/measurement.md): the block error of such a stop understates its uncertainty, which the checks' ensemble error covers only through the seeds' spread (src/compare/ensemble.rs).");
}

/// How many of the runs' stops have a lower-bound error of ρ or γ̇, and of
/// any quantity; or that the records predate the flag.
fn lower_bounds(recs: &[granflow::compare::suite::RunRecord]) -> String {
    let flags: Vec<&Vec<String>> = recs
        .iter()
        .flat_map(|r| &r.stops)
        .filter_map(|st| st.result.lower_bound_errors.as_ref())
        .collect();
    if flags.is_empty() {
        return "lower-bound errors not recorded (records before 2026-12-24)".into();
    }
    let of = |q: &str| flags.iter().filter(|f| f.iter().any(|x| x == q)).count();
    let any = flags.iter().filter(|f| !f.is_empty()).count();
    format!(
        "lower-bound errors (blocking without a plateau) in {} of {} stops for ρ, {} for γ̇, {any} for any quantity",
        of("rho"),
        flags.len(),
        of("gamma_dot")
    )
}

/// The error-against-run-time table; returns its rows for the plots.
fn error_against_time(s: &mut String, root: &Path, o: &Validation) -> Vec<ErrorTimeRow> {
    let _ = writeln!(s, "\n## Error against run time\n\nHeadline quantities at the flowing stops (ρ < 0.9 over the full window), measured on the first fraction of each stop's record window: the mean block error of one run (native, LAMMPS), the run-to-run spread of native seeds, the bias (change of the native ensemble mean against the full window) and the engine difference of the ensemble means. Averaging time: the record window of a stop × the fraction. Wall seconds: the measured wall time of one run of the scene × the fraction (the settle phases scale with it).\n");
    let _ = writeln!(s, "| scene | quantity | fraction | averaging time per stop (τ) | block error native | block error LAMMPS | spread native | bias native | engine difference | native wall s | LAMMPS wall s |\n|---|---|---|---|---|---|---|---|---|---|---|");
    let mut etime = Vec::new();
    for (sc, native, reference) in o.stat.iter().filter(|(s, _, _)| s.kind == StatKind::Ramp) {
        let scene = granflow::scene::Scene::load(&root.join(&sc.path)).ok();
        let record_tau = scene.as_ref().and_then(error_time::record_window);
        etime.extend(error_time::rows(&sc.name, record_tau, native, reference));
    }
    for r in &etime {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.0} | {:.0} |",
            r.scene,
            r.quantity,
            r.fraction,
            r.averaging_tau.map_or("–".into(), |t| format!("{t:.2}")),
            r.block_native,
            r.block_reference,
            r.spread_native,
            r.bias_native,
            r.engine_diff,
            r.native_wall_s,
            r.reference_wall_s
        );
    }

    etime
}

/// The transient D of each thick layer; returns them with their theory
/// profiles for the plots.
fn layers(s: &mut String, root: &Path, o: &Validation) -> Result<Vec<plots::LayerPlot>> {
    let _ = writeln!(s, "\n## Thick layer: profiles and D\n");
    if o.tier == granflow::compare::suite::Tier::Quick {
        let _ = writeln!(s, "Quick tier: the layers are still consolidating (bulk ρ below its settled value), so these D are transient, with the Letter's constants and unit weights, from the first seed only; they feed nothing. The calibrated prediction (each engine's own constants, every seed, residuals weighted by their errors, D for ρ, Vx and both) reads the full tier's records: `cargo xtask calibrate` (docs/calibration.md), also run by `cargo xtask validate --full`.\n");
    } else {
        let _ = writeln!(s, "The calibrated prediction from this validation's records: [calibrate/calibration.md](calibrate/calibration.md) (docs/calibration.md).\n");
    }
    let mut layer_plots = Vec::new();
    for (sc, native, reference) in o.stat.iter().filter(|(s, _, _)| s.kind == StatKind::Layer) {
        let scene = granflow::scene::Scene::load(&root.join(&sc.path))?;
        let layer = plots::LayerPlot::new(
            &sc.name,
            native.first(),
            reference.first(),
            LayerCase::of(&scene),
        );
        for (engine, rec, fit) in [
            ("native", &layer.native, layer.native_fit),
            ("lammps", &layer.reference, layer.reference_fit),
        ] {
            let Some(r) = rec else { continue };
            match fit {
                Some(f) => {
                    let _ = writeln!(s, "- {} {engine} seed {}: D = {:.3} ± {:.3} (mean square residual, unit weights: {:.3}); the Letter: D = 5 in case (a), 1 in case (b)", sc.name, r.seed, f.d, f.err, f.mean_square);
                }
                None => {
                    let _ = writeln!(s, "- {} {engine}: D fit did not converge", sc.name);
                }
            }
        }
        layer_plots.push(layer);
    }
    Ok(layer_plots)
}
