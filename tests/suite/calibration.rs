//! The calibration chain on the committed full-tier records (golden/full):
//! typed records read back exactly, and every constant the Letter names is
//! either a converged fit with χ², dof and an error, or a "no fit" with its
//! reason, for both engines (docs/calibration.md).

use granflow::calibrate::{calibrate, records, relations, select};
use granflow::measure::pipeline::StopRow;

use crate::common::root;

/// Every key of `a` is in `b` with the same value (null = NaN on both sides).
fn same_fields(a: &serde_json::Value, b: &serde_json::Value, at: &str) {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            for (k, v) in x {
                let w = y.get(k).unwrap_or_else(|| panic!("{at}.{k} lost"));
                same_fields(v, w, &format!("{at}.{k}"));
            }
        }
        (serde_json::Value::Array(x), serde_json::Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}: length");
            for (k, (v, w)) in x.iter().zip(y).enumerate() {
                same_fields(v, w, &format!("{at}[{k}]"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

#[test]
fn typed_stop_rows_read_back_every_field_of_the_golden_records() {
    let mut n = 0;
    for tier in ["full", "quick"] {
        let dir = root().join("golden").join(tier);
        for scene in std::fs::read_dir(&dir).expect("golden dir") {
            for f in std::fs::read_dir(scene.expect("entry").path()).expect("scene dir") {
                let path = f.expect("entry").path();
                let text = std::fs::read_to_string(&path).expect("read");
                let v: serde_json::Value = text.parse().expect("json");
                for (k, stop) in v["stops"].as_array().expect("stops").iter().enumerate() {
                    let row: StopRow = serde_json::from_value(stop.clone())
                        .unwrap_or_else(|e| panic!("{}: stop {k}: {e}", path.display()));
                    let back = serde_json::to_value(&row).expect("serialize");
                    same_fields(stop, &back, &format!("{}:{k}", path.display()));
                    n += 1;
                }
            }
        }
    }
    assert!(n > 500, "only {n} stops read");
}

#[test]
fn every_letter_constant_is_a_fit_or_a_reason_for_both_engines() {
    let (couette, layers) =
        records::load(&root(), &root().join("golden/full")).expect("records load");
    assert!(!couette.is_empty() && !layers.is_empty());
    let cal = calibrate(&couette, &layers);
    let names = [
        "a",
        "b",
        "c",
        "b_prime",
        "mu_f",
        "rho_star",
        "A",
        "delta_star",
        "D_rho",
        "D_vx",
        "D_joint",
        "tau_layer",
    ];
    for engine in ["native", "lammps"] {
        for name in names {
            let found: Vec<_> = cal
                .constants
                .iter()
                .filter(|c| c.engine == engine && c.name == name)
                .collect();
            assert!(!found.is_empty(), "{engine} {name} missing");
            for c in found {
                if c.converged {
                    assert!(
                        c.mean.is_finite() && c.err.is_finite() && c.err > 0.0,
                        "{c:?}"
                    );
                    let measured = c.name == "tau_md";
                    assert!(
                        (measured || c.chi2.is_finite()) && c.points_used > 0,
                        "{c:?}"
                    );
                    assert!(c.reason.is_none(), "{c:?}");
                } else {
                    assert!(c.reason.as_deref().is_some_and(|r| !r.is_empty()), "{c:?}");
                }
            }
        }
    }
    // on the committed records every one of them is fitted, in every group
    // (2026-12-24: 8 of 8 for the Couette relations, 6 of 6 for the
    // layers); only the Cross law's constants (mu_0, mu_inf, gdot_c) fail
    // there, with a reason, because the data reach no crossover
    let unfitted: Vec<String> = cal
        .constants
        .iter()
        .filter(|c| names.contains(&c.name.as_str()) && !c.converged)
        .map(|c| format!("{} {} {:?}: {:?}", c.engine, c.name, c.p_ext, c.reason))
        .collect();
    assert!(unfitted.is_empty(), "{unfitted:#?}");
    // the fluid-branch constants respect their bounds
    for c in cal.constants.iter().filter(|c| c.converged) {
        match c.name.as_str() {
            "rho_star" => assert!(c.mean > 0.0 && c.mean <= 1.0, "{c:?}"),
            "A" => assert!(c.mean > 0.0, "{c:?}"),
            _ => {}
        }
    }
    // every group has its jump points beside F's limits; a ramp's solid
    // yields above where its fluid jams, and δ* is the fit's own
    for t in &cal.thresholds {
        let (d1, d2) = (t.delta1.expect("δ1"), t.delta2.expect("δ2"));
        assert!(d1.mean > d2.mean && d1.err > 0.0 && d2.err > 0.0, "{t:?}");
        let star = cal
            .constants
            .iter()
            .find(|c| c.name == "delta_star" && c.engine == t.engine && c.p_ext == t.p_ext)
            .expect("δ* constant");
        if let Some(s) = t.delta_star {
            assert_eq!(s.mean, star.mean, "{t:?}");
            let (m, solid) = (
                t.delta_maxwell.expect("δ_M"),
                t.delta_solid.expect("δ_solid"),
            );
            assert!(
                s.mean <= m.mean && m.mean <= solid.mean,
                "δ* ≤ δ_M ≤ δ_solid: {t:?}"
            );
        }
    }
    assert_eq!(
        cal.thresholds.len(),
        8,
        "2 engines × (3 pressures + pooled)"
    );
    delta_star_error_carries_the_brackets_seed_spread(&couette, &cal);
    tables_hold_one_row_per_constant_and_check(&cal);
    for ch in &cal.checks {
        assert_eq!(ch.tier, "calibration");
        assert!(
            ch.z.is_finite() || (!ch.pass && ch.reason.is_some()),
            "{ch:?}"
        );
    }
}

/// δ*'s bound, the jam bracket, is read off the seeds' down ramps like any
/// other datum: where the seeds' brackets differ, δ*'s error is at least the
/// jackknife over refits that each take the remaining seeds' own bracket
/// (docs/calibration.md §3.3). Refits start from the full fit, as the
/// calibration's own jackknife does, so they land on the same minimum.
fn delta_star_error_carries_the_brackets_seed_spread(
    couette: &[granflow::calibrate::Run],
    cal: &granflow::calibrate::Calibration,
) {
    let mut groups_with_spread = 0;
    for engine in ["native", "lammps"] {
        for p_ext in [20.0, 30.0, 40.0] {
            let runs: Vec<_> = couette
                .iter()
                .filter(|r| r.engine == engine && r.p_ext == p_ext)
                .collect();
            let own: Vec<_> = runs
                .iter()
                .map(|r| select::select(&[*r]).bracket())
                .collect();
            if own.windows(2).all(|w| w[0] == w[1]) {
                continue;
            }
            groups_with_spread += 1;
            let of = |name: &str| {
                cal.constants
                    .iter()
                    .find(|c| c.engine == engine && c.p_ext == Some(p_ext) && c.name == name)
                    .unwrap_or_else(|| panic!("{engine} {name} at {p_ext}"))
            };
            let star = of("delta_star");
            let start = [of("rho_star").mean, of("A").mean, star.mean];
            let loo: Vec<f64> = runs
                .iter()
                .map(|left| {
                    let others: Vec<_> = runs
                        .iter()
                        .copied()
                        .filter(|r| r.seed != left.seed)
                        .collect();
                    let sel = select::select(&others);
                    let rel = relations::fit_all_fast(&sel.points, sel.bracket(), Some(&start));
                    rel.branch.expect("leave-one-seed-out F fit").params[2].mean
                })
                .collect();
            let n = loo.len() as f64;
            let m = loo.iter().sum::<f64>() / n;
            let jk = ((n - 1.0) / n * loo.iter().map(|v| (v - m).powi(2)).sum::<f64>()).sqrt();
            assert!(
                star.err >= jk * (1.0 - 1e-9),
                "{engine} P_ext {p_ext}: δ* = {} ± {} below the bracket-aware jackknife {jk} ({loo:?})",
                star.mean,
                star.err
            );
        }
    }
    assert!(
        groups_with_spread > 0,
        "no group's seeds differ in their jam bracket"
    );
}

/// constants.csv and checks.csv (and their Parquet twins with the `parquet`
/// feature) hold one row per constant / check, with the JSON's values.
fn tables_hold_one_row_per_constant_and_check(cal: &granflow::calibrate::Calibration) {
    use granflow::table::Cells;
    let t = granflow::calibrate::constants_table(&cal.constants);
    assert_eq!(t.rows(), cal.constants.len());
    match t.column("mean") {
        Some(Cells::Float(v)) => {
            for (x, c) in v.iter().zip(&cal.constants) {
                assert!(x.to_bits() == c.mean.to_bits(), "{c:?}");
            }
        }
        other => panic!("mean column: {other:?}"),
    }
    let checks = granflow::compare::analysis::checks_table(&cal.checks);
    assert_eq!(checks.rows(), cal.checks.len());
    #[cfg(feature = "parquet")]
    for table in [&t, &checks] {
        let back =
            granflow::table::Table::from_parquet(&table.parquet().expect("write")).expect("read");
        assert_eq!(back.csv(), table.csv());
    }
}
