//! Engine against engine for every calibrated constant (docs/calibration.md
//! §5): the keys of summary.json, tier "calibration", the same z ≤ 4 rule as
//! the statistical tier. A constant that one engine could not fit is a failed
//! check carrying the reason.

use super::Constant;
use crate::compare::analysis::Check;
use crate::compare::ensemble::Z_TOL;

/// A constant pairs with the other engine's of the same name, pressure and
/// thick-layer case (two layer scenes share P_ext = 50).
fn key(c: &Constant) -> (String, Option<u64>, Option<String>) {
    (c.name.clone(), c.p_ext.map(f64::to_bits), c.case.clone())
}

fn quantity(c: &Constant) -> String {
    let base = match c.p_ext {
        Some(p) => format!("{} @ P_ext = {p}", c.name),
        None => format!("{} (pooled)", c.name),
    };
    match &c.case {
        Some(case) => format!("{base}, {case}"),
        None => base,
    }
}

/// The verdict on one pair: (z, pass, reason).
fn verdict(a: &Constant, b: &Constant) -> (f64, bool, Option<String>) {
    if !a.converged || !b.converged {
        let who = |c: &Constant| {
            c.reason
                .clone()
                .map(|r| format!("{}: {r}", c.engine))
                .unwrap_or_default()
        };
        let r = [who(a), who(b)]
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join("; ");
        return (f64::NAN, false, Some(format!("no fit: {r}")));
    }
    let s = (a.err.powi(2) + b.err.powi(2)).sqrt();
    if !s.is_finite() || s == 0.0 {
        let reason = "no error on one side: z undefined".to_string();
        return (f64::NAN, false, Some(reason));
    }
    let z = (a.mean - b.mean).abs() / s;
    // a bound is compared like a value, and said to be one
    let bound: Vec<String> = [a, b]
        .iter()
        .filter(|c| c.at_bound)
        .map(|c| format!("{}: held at its bound {}", c.engine, c.mean))
        .collect();
    (z, z <= Z_TOL, (!bound.is_empty()).then(|| bound.join("; ")))
}

/// Checks of every constant that the native engine and a reference share
/// and that at least one of them could fit (a constant neither engine could
/// fit, e.g. a crossover rate beyond the data, is listed in the report, not
/// checked).
pub fn checks(constants: &[Constant]) -> Vec<Check> {
    let mut out = Vec::new();
    for a in constants.iter().filter(|c| c.engine == "native") {
        for b in constants
            .iter()
            .filter(|c| c.engine != "native" && key(c) == key(a))
            .filter(|b| a.converged || b.converged)
        {
            let (z, pass, reason) = verdict(a, b);
            out.push(Check {
                scene: "calibration".into(),
                tier: "calibration".into(),
                quantity: quantity(a),
                native_mean: a.mean,
                native_err: a.err,
                reference_engine: b.engine.clone(),
                reference_mean: b.mean,
                reference_err: b.err,
                z,
                rel_diff: (a.mean - b.mean) / b.mean.abs(),
                tolerance: format!("z ≤ {Z_TOL}"),
                pass,
                native_wall_s: f64::NAN,
                reference_wall_s: f64::NAN,
                reason,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(engine: &str, mean: f64, err: f64, converged: bool) -> Constant {
        Constant {
            name: "a".into(),
            engine: engine.into(),
            p_ext: Some(20.0),
            case: None,
            mean,
            err,
            chi2: 1.0,
            dof: 3,
            converged,
            points_used: 5,
            at_bound: false,
            fit_method: String::new(),
            seeds: vec![1],
            form: String::new(),
            err_method: String::new(),
            interval: None,
            reason: (!converged).then(|| "singular".to_string()),
        }
    }

    #[test]
    fn constants_are_compared_by_z_and_a_missing_fit_fails_with_its_reason() {
        let v = checks(&[c("native", 2.0, 0.1, true), c("lammps", 2.3, 0.1, true)]);
        assert_eq!(v.len(), 1);
        assert!((v[0].z - 0.3 / 0.02f64.sqrt()).abs() < 1e-12 && v[0].pass);
        let v = checks(&[c("native", 2.0, 0.1, true), c("lammps", 3.0, 0.1, true)]);
        assert!(!v[0].pass);
        let v = checks(&[
            c("native", 2.0, 0.1, true),
            c("lammps", f64::NAN, f64::NAN, false),
        ]);
        assert!(!v[0].pass);
        assert!(checks(&[
            c("native", f64::NAN, f64::NAN, false),
            c("lammps", f64::NAN, f64::NAN, false)
        ])
        .is_empty());
        assert!(v[0]
            .reason
            .as_deref()
            .is_some_and(|r| r.contains("lammps: singular")));
    }

    /// Two thick-layer cases at one P_ext: each engine's constant of a case
    /// is checked against the other engine's of the same case only.
    #[test]
    fn layer_constants_pair_within_their_case() {
        let at = |engine: &str, case: &str, mean: f64| Constant {
            case: Some(case.into()),
            p_ext: Some(50.0),
            ..c(engine, mean, 1.0, true)
        };
        let v = checks(&[
            at("native", "thick-a", 10.0),
            at("native", "thick-a-20k", 20.0),
            at("lammps", "thick-a", 10.5),
            at("lammps", "thick-a-20k", 20.5),
        ]);
        assert_eq!(
            v.len(),
            2,
            "{:?}",
            v.iter().map(|c| &c.quantity).collect::<Vec<_>>()
        );
        assert!(v
            .iter()
            .all(|c| (c.native_mean - c.reference_mean).abs() == 0.5));
        assert!(v[0].quantity.ends_with(", thick-a") && v[1].quantity.ends_with(", thick-a-20k"));
    }
}
