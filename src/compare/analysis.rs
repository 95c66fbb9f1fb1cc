//! From run records to checks, fits and theory: the statistical tier of the
//! validation (engine against engine, each an ensemble over seeds) and the
//! Letter's fits for each engine.

use super::ensemble::{compare, ensemble, EnsembleEstimate, Verdict};
use super::quantity::{BinQuantity, StopQuantity, STOP_QUANTITIES};
use super::suite::RunRecord;
use crate::measure::fit::{self, Fit, Point};
use crate::measure::pipeline::StopRow;
use crate::measure::stats::Estimate;
use crate::theory::model::ModelParams;

/// One check of the report (the keys of summary.json, README).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Check {
    /// Scene.
    pub scene: String,
    /// "deterministic" or "statistical".
    pub tier: String,
    /// Quantity (with stop or bin).
    pub quantity: String,
    /// Native ensemble mean.
    pub native_mean: f64,
    /// Its error.
    pub native_err: f64,
    /// Reference engine.
    pub reference_engine: String,
    /// Reference ensemble mean.
    pub reference_mean: f64,
    /// Its error.
    pub reference_err: f64,
    /// z-score.
    pub z: f64,
    /// Relative difference (native − reference)/|reference|.
    pub rel_diff: f64,
    /// The tolerance applied, in words.
    pub tolerance: String,
    /// Pass.
    pub pass: bool,
    /// Native wall seconds (all runs of the scene).
    pub native_wall_s: f64,
    /// Reference wall seconds.
    pub reference_wall_s: f64,
    /// Why a check has no z: one engine has no estimate (a failing check,
    /// or one judged on the runs that have one) or could not fit a
    /// constant; absent from the JSON when None.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// The checks as a table, one row per check, columns as summary.json's keys.
pub fn checks_table(checks: &[Check]) -> crate::table::Table {
    let mut t = crate::table::Table::default();
    let text = |f: fn(&Check) -> Option<String>| checks.iter().map(f);
    let float = |f: fn(&Check) -> f64| checks.iter().map(f);
    t.texts("scene", text(|c| Some(c.scene.clone())))
        .texts("tier", text(|c| Some(c.tier.clone())))
        .texts("quantity", text(|c| Some(c.quantity.clone())))
        .floats("native_mean", float(|c| c.native_mean))
        .floats("native_err", float(|c| c.native_err))
        .texts(
            "reference_engine",
            text(|c| Some(c.reference_engine.clone())),
        )
        .floats("reference_mean", float(|c| c.reference_mean))
        .floats("reference_err", float(|c| c.reference_err))
        .floats("z", float(|c| c.z))
        .floats("rel_diff", float(|c| c.rel_diff))
        .texts("tolerance", text(|c| Some(c.tolerance.clone())))
        .bools("pass", checks.iter().map(|c| c.pass))
        .floats("native_wall_s", float(|c| c.native_wall_s))
        .floats("reference_wall_s", float(|c| c.reference_wall_s))
        .texts("reason", text(|c| c.reason.clone()));
    t
}

/// Absolute floors of the engine-vs-engine checks, measured (golden/README.md):
/// three times the largest engine difference seen in the first quick
/// validation among checks where both errors were below 0.002 (jammed or
/// stationary stops, where block errors vanish but two packings still
/// differ), rounded up; ν from its jammed-stop difference (0.0025) × 2.
pub fn abs_floor(quantity: StopQuantity) -> f64 {
    match quantity {
        StopQuantity::Rho => 0.005,
        StopQuantity::Delta | StopQuantity::GammaDot | StopQuantity::Q => 0.001,
        StopQuantity::Nu => 0.005,
        _ => 0.0,
    }
}

/// Absolute floor of a profile bin check (ρ(y) as the stop ρ; Vx(y) 0.01).
pub fn bin_floor(quantity: BinQuantity) -> f64 {
    match quantity {
        BinQuantity::Rho => 0.005,
        BinQuantity::Vx => 0.01,
    }
}

fn wall(records: &[&RunRecord]) -> f64 {
    records.iter().map(|r| r.wall_s).sum()
}

/// Where a check comes from: scene, reference engine, wall seconds of the runs.
pub(crate) struct Origin<'a> {
    scene: &'a str,
    reference: &'a str,
    walls: (f64, f64),
}

impl<'a> Origin<'a> {
    pub(crate) fn new(
        scene: &'a str,
        reference: &'a str,
        native: &[&RunRecord],
        refs: &[&RunRecord],
    ) -> Self {
        Origin {
            scene,
            reference,
            walls: (wall(native), wall(refs)),
        }
    }
}

pub(crate) fn push_check(
    out: &mut Vec<Check>,
    origin: &Origin,
    quantity: String,
    a: &EnsembleEstimate,
    b: &EnsembleEstimate,
    floor: f64,
) -> Verdict {
    let (scene, reference, walls) = (origin.scene, origin.reference, origin.walls);
    let v = compare(a, b, floor);
    out.push(Check {
        scene: scene.into(),
        tier: "statistical".into(),
        quantity,
        native_mean: a.mean,
        native_err: a.err,
        reference_engine: reference.into(),
        reference_mean: b.mean,
        reference_err: b.err,
        z: v.z,
        rel_diff: v.rel_diff,
        tolerance: format!("z ≤ {} or |Δ| ≤ {}", super::ensemble::Z_TOL, floor),
        pass: v.pass,
        native_wall_s: walls.0,
        reference_wall_s: walls.1,
        reason: None,
    });
    v
}

/// What it means that one engine has no estimate of a quantity.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Absence {
    /// A defect: every run has it (a stop quantity, a profile bin).
    Fails,
    /// An outcome of the seeds (a fitted relaxation time, a jump point):
    /// (with an estimate, runs) of native and of the reference, compared by
    /// Fisher's exact test ([`super::ensemble::fisher_exact`]).
    Seeds((usize, usize), (usize, usize)),
}

/// The check of one quantity that each engine may lack: both present, a
/// [`push_check`]; neither, no check (e.g. a ramp that jams in neither);
/// one, a check without a z whose reason names the engine that has none,
/// failing or judged on its seeds as `absence` says.
pub(crate) fn push_either(
    out: &mut Vec<Check>,
    origin: &Origin,
    quantity: String,
    (a, b): (Option<&EnsembleEstimate>, Option<&EnsembleEstimate>),
    floor: f64,
    absence: Absence,
) {
    let nan = (f64::NAN, f64::NAN);
    let (missing, present, (mean, err), (ref_mean, ref_err)) = match (a, b) {
        (Some(a), Some(b)) => {
            push_check(out, origin, quantity, a, b, floor);
            return;
        }
        (None, None) => return,
        (None, Some(b)) => ("native", origin.reference, nan, (b.mean, b.err)),
        (Some(a), None) => (origin.reference, "native", (a.mean, a.err), nan),
    };
    let (m, e) = if mean.is_nan() {
        (ref_mean, ref_err)
    } else {
        (mean, err)
    };
    let mut reason = format!("{missing} has no estimate, {present} has {m:.4} ± {e:.4}");
    let (pass, tolerance) = match absence {
        Absence::Fails => (false, "both engines estimate it".to_string()),
        Absence::Seeds(na, nb) => {
            let p = super::ensemble::fisher_exact(na, nb);
            reason += &format!(
                "; runs with an estimate: native {} of {}, {} {} of {}; Fisher's exact p = {p:.3}",
                na.0, na.1, origin.reference, nb.0, nb.1
            );
            let tol = format!(
                "z ≤ {} or |Δ| ≤ {floor}; one engine alone: Fisher p ≥ {:e}",
                super::ensemble::Z_TOL,
                super::ensemble::P_TOL
            );
            (p >= super::ensemble::P_TOL, tol)
        }
    };
    out.push(Check {
        scene: origin.scene.into(),
        tier: "statistical".into(),
        quantity,
        native_mean: mean,
        native_err: err,
        reference_engine: origin.reference.into(),
        reference_mean: ref_mean,
        reference_err: ref_err,
        z: f64::NAN,
        rel_diff: f64::NAN,
        tolerance,
        pass,
        native_wall_s: origin.walls.0,
        reference_wall_s: origin.walls.1,
        reason: Some(reason),
    });
}

fn segments(records: &[&RunRecord]) -> Vec<usize> {
    let mut v: Vec<usize> = records
        .iter()
        .flat_map(|r| r.stops.iter().map(|s| s.segment))
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// Ensemble of one stop quantity over runs.
pub fn stop_ensemble(
    records: &[&RunRecord],
    segment: usize,
    q: StopQuantity,
) -> Option<EnsembleEstimate> {
    let runs: Vec<Estimate> = records
        .iter()
        .filter_map(|r| r.stop(segment))
        .map(|s| q.with_drift(&s.result))
        .collect();
    ensemble(&runs)
}

/// ρ at or above which a stop counts as jammed for the jump points. Not 1/2:
/// the fluid branch ends near ρ* (0.6 in the Letter, 0.75–0.88 fitted), so a
/// last flowing stop can sit above 1/2 — the full-tier ramp at P_ext = 20
/// flowed at ρ = 0.58 (δ = 0.28, down) and jammed at 0.26 (ρ = 1.00), and a
/// 1/2 threshold put δ2 at 0.29 instead of 0.27. Jammed stops measure
/// ρ ≥ 0.99; partly jammed quick-tier stops 0.9–0.95.
pub const JAMMED_RHO: f64 = 0.9;

/// The jump points of one ramp run: (δ1, δ2) from ρ crossing [`JAMMED_RHO`].
pub fn run_jumps(r: &RunRecord) -> (Option<fit::Jump>, Option<fit::Jump>) {
    stop_jumps(&r.stops)
}

/// [`run_jumps`] of a ramp's stops in protocol order.
pub fn stop_jumps(stops: &[StopRow]) -> (Option<fit::Jump>, Option<fit::Jump>) {
    let pts: Vec<(f64, f64)> = stops
        .iter()
        .map(|s| (s.delta_set, s.result.rho.mean))
        .collect();
    fit::jumps(&pts, JAMMED_RHO)
}

/// Statistical checks of every stop quantity of a ramp or relaxation scene.
fn stop_checks(
    out: &mut Vec<Check>,
    origin: &Origin,
    native: &[&RunRecord],
    reference: &[&RunRecord],
) {
    let both: Vec<&RunRecord> = native.iter().chain(reference).copied().collect();
    for seg in segments(&both) {
        let delta = both
            .iter()
            .find_map(|r| r.stop(seg))
            .map_or(f64::NAN, |s| s.delta_set);
        for q in STOP_QUANTITIES {
            push_either(
                out,
                origin,
                format!("{q} @ stop {seg} (δ = {delta:.2})"),
                (
                    stop_ensemble(native, seg, q).as_ref(),
                    stop_ensemble(reference, seg, q).as_ref(),
                ),
                abs_floor(q),
                Absence::Fails,
            );
        }
    }
}

/// Statistical checks of a ramp scene: every stop quantity and the jump points.
pub fn ramp_checks(
    scene: &str,
    native: &[&RunRecord],
    reference: &[&RunRecord],
    engine: &str,
) -> Vec<Check> {
    let mut out = Vec::new();
    let origin = Origin::new(scene, engine, native, reference);
    stop_checks(&mut out, &origin, native, reference);
    // transition points as distributions over seeds; floor: the ramp step
    let step = native
        .first()
        .map(|r| {
            let d: Vec<f64> = r.stops.iter().map(|s| s.delta_set).collect();
            d.windows(2)
                .map(|w| (w[1] - w[0]).abs())
                .fold(0.0, f64::max)
        })
        .unwrap_or(0.0);
    for (k, name) in [(0usize, "delta1 (up)"), (1, "delta2 (down)")] {
        let pick = |rs: &[&RunRecord]| -> Vec<Estimate> {
            rs.iter()
                .filter_map(|r| {
                    let j = run_jumps(r);
                    if k == 0 {
                        j.0
                    } else {
                        j.1
                    }
                })
                .map(|j| j.delta)
                .collect()
        };
        let (pa, pb) = (pick(native), pick(reference));
        let seeds = Absence::Seeds((pa.len(), native.len()), (pb.len(), reference.len()));
        let (a, b) = (ensemble(&pa), ensemble(&pb));
        push_either(
            &mut out,
            &origin,
            name.into(),
            (a.as_ref(), b.as_ref()),
            step,
            seeds,
        );
    }
    out
}

/// Statistical checks of a layer scene: ρ(y) and Vx(y) per bin of the profile.
pub fn layer_checks(
    scene: &str,
    native: &[&RunRecord],
    reference: &[&RunRecord],
    engine: &str,
) -> Vec<Check> {
    let mut out = Vec::new();
    let origin = Origin::new(scene, engine, native, reference);
    let seg = match segments(native).last() {
        Some(&s) => s,
        None => return out,
    };
    // the bins of the first record of either engine with more of them: a
    // bin only one engine measured fails (push_either)
    fn bins<'r>(rs: &[&'r RunRecord], seg: usize) -> &'r [crate::measure::stop::ProfileBin] {
        rs.first()
            .and_then(|r| r.stop(seg))
            .map_or(&[][..], |s| &s.result.profile[..])
    }
    let first_bins = [bins(native, seg), bins(reference, seg)]
        .into_iter()
        .max_by_key(|b| b.len())
        .unwrap_or_default();
    for (b, bin0) in first_bins.iter().enumerate() {
        for q in [BinQuantity::Rho, BinQuantity::Vx] {
            let runs = |rs: &[&RunRecord]| -> Vec<Estimate> {
                rs.iter()
                    .filter_map(|r| r.stop(seg))
                    .filter_map(|s| s.result.profile.get(b))
                    .map(|bin| q.with_drift(bin))
                    .collect()
            };
            push_either(
                &mut out,
                &origin,
                format!("{}(y = {:.1})", q.name(), bin0.y),
                (
                    ensemble(&runs(native)).as_ref(),
                    ensemble(&runs(reference)).as_ref(),
                ),
                bin_floor(q),
                Absence::Fails,
            );
        }
    }
    out
}

/// The Letter's fits for one engine's pooled stops.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LetterFits {
    /// q(ρ) = (1−ρ)^a, or why there is no fit (so for every fit here).
    pub q: Result<Fit, String>,
    /// q_x(ρ) = (1−ρ)^b.
    pub q_x: Result<Fit, String>,
    /// q_y(ρ) = (1−ρ^c)^b'.
    pub q_y: Result<Fit, String>,
    /// μ_f from −σ^f_yx = μ_f γ̇ at small γ̇, and the largest γ̇ used.
    pub mu_f: Result<(Fit, f64), String>,
    /// ρ*, A, δ* of F from the fluid branch, or why there is no fit.
    pub branch: Result<Fit, String>,
    /// δ1 over runs.
    pub delta1: Option<EnsembleEstimate>,
    /// δ2 over runs.
    pub delta2: Option<EnsembleEstimate>,
}

impl LetterFits {
    /// The branch fit's ρ*, A, δ*, when all three are finite and positive.
    pub fn branch_params(&self) -> Option<[f64; 3]> {
        let b = self.branch.as_ref().ok()?;
        let p = [b.params[0].mean, b.params[1].mean, b.params[2].mean];
        p.iter().all(|x| x.is_finite() && *x > 0.0).then_some(p)
    }

    /// The fitted μ_f, when positive.
    pub fn mu_f_value(&self) -> Option<f64> {
        let (mu, _) = self.mu_f.as_ref().ok()?;
        (mu.params[0].mean > 0.0).then_some(mu.params[0].mean)
    }

    /// The Letter's F and μ_f with ρ*, A, δ* replaced by the branch fit and
    /// μ_f by its fit where they exist ([`Self::branch_params`],
    /// [`Self::mu_f_value`]); whoever shows it says which (see
    /// [`Self::model_source`]).
    pub fn model(&self) -> ModelParams {
        let mut m = ModelParams::default();
        if let Some([r, a, d]) = self.branch_params() {
            (m.rho_star, m.big_a, m.delta_star) = (r, a, d);
        }
        if let Some(mu) = self.mu_f_value() {
            m.mu_f = mu;
        }
        m
    }

    /// Where [`Self::model`]'s F comes from: "fitted" or the Letter's.
    pub fn model_source(&self) -> &'static str {
        if self.branch_params().is_some() {
            "the fitted F"
        } else {
            "the Letter's F (the branch fit failed)"
        }
    }
}

/// Fit the Letter's relations to all stops of the given ramp runs (the
/// constitutive ratios on the ramp-down stops, as the Letter does; only
/// flowing stops, ρ < 0.95, where the fluid stress is not zero over zero).
pub fn letter_fits(records: &[&RunRecord]) -> LetterFits {
    let mut q = Vec::new();
    let mut qx = Vec::new();
    let mut qy = Vec::new();
    let mut visc = Vec::new();
    let mut branch = Vec::new();
    for r in records {
        let top = r
            .stops
            .iter()
            .map(|s| s.delta_set)
            .fold(f64::NEG_INFINITY, f64::max);
        let mut seen_top = false;
        for row in &r.stops {
            if row.delta_set == top {
                seen_top = true;
            }
            let s = &row.result;
            let rho = s.rho;
            if rho.mean.is_nan() || rho.mean >= 0.95 {
                continue;
            }
            if seen_top {
                q.push(Point { x: rho, y: s.q });
                qx.push(Point { x: rho, y: s.q_x });
                qy.push(Point { x: rho, y: s.q_y });
            }
            let sf = s.sigma_fluid[3];
            visc.push(Point {
                x: s.gamma_dot,
                y: Estimate {
                    mean: -sf.mean,
                    err: sf.err,
                },
            });
            branch.push(Point { x: s.delta, y: rho });
        }
    }
    let jumps: Vec<_> = records.iter().map(|r| run_jumps(r)).collect();
    LetterFits {
        q: fit::fit_one_minus_rho_pow(&q),
        q_x: fit::fit_one_minus_rho_pow(&qx),
        q_y: fit::fit_qy(&qy),
        mu_f: fit::fit_mu_f(&visc),
        branch: fit::fit_fluid_branch(&branch, 0.95),
        delta1: ensemble(
            &jumps
                .iter()
                .filter_map(|j| j.0)
                .map(|j| j.delta)
                .collect::<Vec<_>>(),
        ),
        delta2: ensemble(
            &jumps
                .iter()
                .filter_map(|j| j.1)
                .map(|j| j.delta)
                .collect::<Vec<_>>(),
        ),
    }
}

/// Statistical checks of an OP-relaxation scene: every stop quantity and
/// the relaxation time of each step in δ (ensembles over seeds).
pub fn relax_checks(
    scene: &str,
    native: &[&RunRecord],
    reference: &[&RunRecord],
    engine: &str,
) -> Vec<Check> {
    let mut out = Vec::new();
    let origin = Origin::new(scene, engine, native, reference);
    stop_checks(&mut out, &origin, native, reference);
    let a = super::relax::relax_steps(native);
    let b = super::relax::relax_steps(reference);
    // the steps of the engine with more of them; a step the other lacks fails
    for k in 0..a.len().max(b.len()) {
        let (sa, sb) = (a.get(k), b.get(k));
        let Some(s) = sa.or(sb) else { break };
        push_either(
            &mut out,
            &origin,
            format!(
                "OP relaxation time @ stop {} (δ {:.2} → {:.2})",
                s.segment, s.delta_from, s.delta_to
            ),
            (
                sa.and_then(|s| s.tau.as_ref()),
                sb.and_then(|s| s.tau.as_ref()),
            ),
            super::relax::TAU_FLOOR,
            match (sa, sb) {
                (Some(sa), Some(sb)) => Absence::Seeds(sa.fitted(), sb.fitted()),
                _ => Absence::Fails,
            },
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn est(mean: f64, err: f64) -> EnsembleEstimate {
        EnsembleEstimate {
            mean,
            err,
            spread: err,
            block_err: err,
            n: 3,
        }
    }

    fn checks_of(
        a: Option<EnsembleEstimate>,
        b: Option<EnsembleEstimate>,
        absence: Absence,
    ) -> Vec<Check> {
        let origin = Origin::new("scene", "lammps", &[], &[]);
        let mut out = Vec::new();
        let q = "tau".to_string();
        push_either(
            &mut out,
            &origin,
            q,
            (a.as_ref(), b.as_ref()),
            0.25,
            absence,
        );
        out
    }

    #[test]
    fn both_estimates_make_a_z_check_and_neither_none() {
        let c = checks_of(Some(est(1.0, 0.1)), Some(est(1.2, 0.1)), Absence::Fails);
        assert_eq!(c.len(), 1);
        assert!((c[0].z - 0.2 / 0.02f64.sqrt()).abs() < 1e-12 && c[0].pass);
        assert!(c[0].reason.is_none());
        assert!(checks_of(None, None, Absence::Fails).is_empty());
    }

    #[test]
    fn a_quantity_one_engine_lacks_fails_or_is_judged_on_its_runs() {
        let c = checks_of(None, Some(est(2.0, 0.3)), Absence::Fails);
        assert_eq!(c.len(), 1);
        assert!(!c[0].pass && c[0].z.is_nan());
        let why = c[0].reason.as_deref().unwrap();
        assert!(
            why.starts_with("native has no estimate, lammps has 2.0000"),
            "{why}"
        );
        // 3 of 3 fits against 0 of 3: p = 0.1, no evidence
        let c = checks_of(Some(est(2.0, 0.3)), None, Absence::Seeds((3, 3), (0, 3)));
        assert!(c[0].pass, "{:?}", c[0]);
        assert!(c[0].reason.as_deref().unwrap().contains("p = 0.100"));
        // 10 of 10 against 0 of 10: p = 1.1e-5 < 6.3e-5
        let c = checks_of(Some(est(2.0, 0.3)), None, Absence::Seeds((10, 10), (0, 10)));
        assert!(!c[0].pass, "{:?}", c[0]);
    }
}
