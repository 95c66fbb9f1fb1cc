//! The integrator's order on the deterministic scenes (scenes/verify/*.toml):
//! the final state at dt = 1e-4 … 1.25e-5 against a run at dt = 2.5e-7
//! (src/compare/convergence.rs; docs/stability.md and the validation report
//! have the table; print it with
//! `cargo test --release -p granflow-suite -- integrator_order --nocapture`).

use std::path::Path;

use granflow::compare::convergence::{dt_sweep, fitted_order};

#[test]
fn integrator_order_on_the_verification_scenes() {
    let dir = tempfile::tempdir().expect("tempdir");
    println!("| scene | dt | error in x | order | error in v | order |");
    println!("|---|---|---|---|---|---|");
    for scene in [
        "scenes/verify/head-on.toml",
        "scenes/verify/oblique.toml",
        "scenes/verify/wall-bounce.toml",
        "scenes/verify/rolling.toml",
    ] {
        let name = Path::new(scene)
            .file_stem()
            .expect("stem")
            .to_string_lossy()
            .to_string();
        let rows = dt_sweep(&crate::common::repo(scene), &dir.path().join(&name)).expect("sweep");
        let mut prev: Option<(f64, f64)> = None;
        for r in &rows {
            let order = |now: f64, before: Option<f64>| {
                before.map_or("".to_string(), |b| format!("{:.2}", (b / now).log2()))
            };
            println!(
                "| {name} | {:e} | {:.3e} | {} | {:.3e} | {} |",
                r.dt,
                r.err_x,
                order(r.err_x, prev.map(|p| p.0)),
                r.err_v,
                order(r.err_v, prev.map(|p| p.1)),
            );
            prev = Some((r.err_x, r.err_v));
        }
        println!(
            "| {name} | fitted order | | {:.2} | | {:.2} |",
            fitted_order(&rows, false),
            fitted_order(&rows, true)
        );
        // first order (contacts begin and end between steps and the Hooke
        // force and the Coulomb cap have kinks: docs/stability.md); measured
        // 2026-12-24: fitted orders 0.96–1.19 in x and v, errors at dt/8
        // 0.06–0.13 of those at dt. The bounds: order ≥ 0.8 and the error at
        // dt/8 at most twice first order's 1/8 (a kink can make one halving
        // gain nothing, as head-on's 5e-5 → 2.5e-5 does)
        let (first, last) = (rows[0], rows[rows.len() - 1]);
        let order_x = fitted_order(&rows, false);
        assert!(order_x >= 0.8, "{scene}: order in x {order_x:.2}: {rows:?}");
        assert!(
            last.err_x <= 0.25 * first.err_x,
            "{scene}: position error at dt/8 {:.3e} against {:.3e} at dt",
            last.err_x,
            first.err_x
        );
        // the velocity too, unless it is at round-off (rolling keeps its
        // speed to 2e-10 at every dt)
        if first.err_v > 1e-8 {
            let order_v = fitted_order(&rows, true);
            assert!(order_v >= 0.8, "{scene}: order in v {order_v:.2}: {rows:?}");
            assert!(last.err_v <= 0.25 * first.err_v, "{scene}: {rows:?}");
        } else {
            assert!(last.err_v < 1e-8, "{scene}: {rows:?}");
        }
    }
}
