//! Accuracy studies of the steady layer solver: a manufactured solution (exact error) and a
//! grid-refinement study of the real problem against a fine reference grid, each with run time.
//!
//! Grids are `n = 25·2^k + 1` so that coarse nodes are fine nodes. The measured order is
//! `p = log2(e(h)/e(h/2))`.

use std::time::Instant;

use serde::Serialize;

use super::error::{TheoryError, TheoryResult};
use super::layer::Layer;

/// One row of a convergence table.
#[derive(Clone, Debug, Serialize)]
pub struct ConvergenceRow {
    /// Grid points.
    pub n: usize,
    /// Grid spacing.
    pub h: f64,
    /// Max-norm error of ρ at the nodes.
    pub err_rho: f64,
    /// Error of the scalar output (τ for the real problem, Vx(H) for the manufactured one).
    pub err_scalar: f64,
    /// Observed order from the previous row's ρ error (None for the first row).
    pub order_rho: Option<f64>,
    /// Observed order of the scalar error.
    pub order_scalar: Option<f64>,
    /// Wall time of one solve (best of `reps`), seconds.
    pub seconds: f64,
}

fn best_time<T, F: FnMut() -> TheoryResult<T>>(reps: usize, mut f: F) -> TheoryResult<(T, f64)> {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..reps.max(1) {
        let t0 = Instant::now();
        let r = f()?;
        best = best.min(t0.elapsed().as_secs_f64());
        out = Some(r);
    }
    Ok((out.expect("at least one repetition"), best))
}

fn add_orders(rows: &mut [ConvergenceRow]) {
    for k in 1..rows.len() {
        let r = rows[k - 1].h / rows[k].h;
        let o = |a: f64, b: f64| (a > 0.0 && b > 0.0).then(|| (a / b).ln() / r.ln());
        rows[k].order_rho = o(rows[k - 1].err_rho, rows[k].err_rho);
        rows[k].order_scalar = o(rows[k - 1].err_scalar, rows[k].err_scalar);
    }
}

/// The manufactured profile ρ_e(y) = 0.55 + 0.3 cos(πy/H) + 0.05 cos(3πy/H) (ρ_e' = 0 at both plates) and ρ_e''.
pub fn manufactured_profile(y: f64, height: f64) -> (f64, f64) {
    let k = std::f64::consts::PI / height;
    (
        0.55 + 0.3 * (k * y).cos() + 0.05 * (3.0 * k * y).cos(),
        -0.3 * k * k * (k * y).cos() - 0.45 * k * k * (3.0 * k * y).cos(),
    )
}

/// Manufactured-solution study: source S = −(Dρ_e'' + F(ρ_e, δ)) added, so ρ_e is the exact steady solution.
pub fn manufactured_study(
    template: &Layer,
    tau: f64,
    ns: &[usize],
    reps: usize,
) -> TheoryResult<Vec<ConvergenceRow>> {
    let mut rows = Vec::new();
    for &n in ns {
        let base = template.with_n(n)?;
        let hgt = base.geom.height;
        let exact: Vec<f64> = base
            .y()
            .iter()
            .map(|&y| manufactured_profile(y, hgt).0)
            .collect();
        let src: Vec<f64> = base
            .y()
            .iter()
            .zip(base.sigma_yy())
            .map(|(&y, &sy)| {
                let (re, lap) = manufactured_profile(y, hgt);
                -(base.d * lap + base.model.f(re, tau / sy))
            })
            .collect();
        let l = base.with_source(src)?;
        let (sol, secs) = best_time(reps, || l.solve_force_from(tau, vec![0.5; n]))?;
        // exact Vx(H) by fine Simpson quadrature of q(ρ_e) τ/μ_f (Newtonian)
        let m = 20000;
        let hh = hgt / m as f64;
        let mut acc = 0.0;
        for j in 0..=m {
            let w = if j == 0 || j == m {
                1.0
            } else if j % 2 == 1 {
                4.0
            } else {
                2.0
            };
            let r = manufactured_profile(j as f64 * hh, hgt).0;
            acc += w * l.model.strain_rate(l.model.q(r) * tau)?.0;
        }
        let v_exact = acc * hh / 3.0;
        rows.push(ConvergenceRow {
            n,
            h: l.h(),
            err_rho: sol
                .rho
                .iter()
                .zip(&exact)
                .fold(0.0_f64, |a, (x, y)| a.max((x - y).abs())),
            err_scalar: (sol.v_top - v_exact).abs(),
            order_rho: None,
            order_scalar: None,
            seconds: secs,
        });
    }
    add_orders(&mut rows);
    Ok(rows)
}

/// Grid refinement of the velocity-driven problem at plate velocity V against a reference grid `n_ref`
/// (`n_ref − 1` must be a multiple of every `n − 1`); scalar error is |τ − τ_ref|.
pub fn refinement_study(
    template: &Layer,
    v: f64,
    ns: &[usize],
    n_ref: usize,
    reps: usize,
) -> TheoryResult<Vec<ConvergenceRow>> {
    let reference = template.with_n(n_ref)?.solve_velocity(v)?;
    let mut rows = Vec::new();
    for &n in ns {
        if !(n_ref - 1).is_multiple_of(n - 1) {
            return Err(TheoryError::InvalidInput(format!(
                "n_ref − 1 = {} is not a multiple of n − 1 = {}",
                n_ref - 1,
                n - 1
            )));
        }
        let stride = (n_ref - 1) / (n - 1);
        let l = template.with_n(n)?;
        let (sol, secs) = best_time(reps, || l.solve_velocity(v))?;
        let err_rho = sol.rho.iter().enumerate().fold(0.0_f64, |a, (i, r)| {
            a.max((r - reference.rho[i * stride]).abs())
        });
        rows.push(ConvergenceRow {
            n,
            h: l.h(),
            err_rho,
            err_scalar: (sol.tau - reference.tau).abs(),
            order_rho: None,
            order_scalar: None,
            seconds: secs,
        });
    }
    add_orders(&mut rows);
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::super::layer::LayerParams;
    use super::super::model::ModelParams;
    use super::*;

    fn case_a() -> Layer {
        Layer::new(ModelParams::default(), LayerParams::default(), 50.0, 5.0).unwrap()
    }

    #[test]
    fn manufactured_solution_recovered_at_second_order() {
        let rows = manufactured_study(&case_a(), 14.0, &[51, 101, 201, 401, 801, 1601], 1).unwrap();
        for r in &rows[1..] {
            let p = r.order_rho.unwrap();
            assert!((p - 2.0).abs() < 0.05, "{rows:#?}");
            let p = r.order_scalar.unwrap();
            assert!((p - 2.0).abs() < 0.1, "{rows:#?}");
        }
        assert!(rows.last().unwrap().err_rho < 1e-5);
    }

    #[test]
    fn refinement_order_two_on_the_real_problem() {
        let rows = refinement_study(&case_a(), 5.0, &[101, 201, 401, 801], 6401, 1).unwrap();
        for r in &rows[1..] {
            let p = r.order_scalar.unwrap();
            assert!((p - 2.0).abs() < 0.2, "{rows:#?}");
            let p = r.order_rho.unwrap();
            assert!((p - 2.0).abs() < 0.3, "{rows:#?}");
        }
    }

    /// The steady layer solve at n = 1000, timed (run with `--nocapture` to see
    /// the number; speed is reported, not asserted): the solutions are checked
    /// (V reached, and at τ = 15.44 the fluid state of case (a) with its V = 5).
    #[test]
    fn bench_steady_solve_n1000() {
        let l = case_a().with_n(1000).unwrap();
        let (sv, tv) = best_time(5, || l.solve_velocity(5.0)).unwrap();
        let (sf, tf) = best_time(5, || l.solve_force(15.44)).unwrap();
        assert!((sv.v_top - 5.0).abs() < 1e-8, "{}", sv.v_top);
        let fluid = sf.fluid.expect("a fluid state at τ = 15.44");
        assert!(
            (fluid.v_top - 5.0).abs() < 0.05 && (sv.tau - 15.44).abs() < 0.01,
            "{} {}",
            fluid.v_top,
            sv.tau
        );
        println!(
            "steady layer solve n=1000 (release): velocity-driven {:.3} ms, force-driven {:.3} ms",
            tv * 1e3,
            tf * 1e3
        );
    }
}
