//! Transient OP dynamics of the thick layer, `∂ρ/∂t = D ρ'' + F(ρ, δ(y))` (Letter Eq. GL with the
//! sign of [`super::model`]), same grid and boundary conditions as [`super::layer`].
//!
//! Time stepping: variable-step BDF2 (first step backward Euler), each step solved by
//! Newton's method with the tridiagonal Jacobian `J_F − I/β`. With ω = Δt_n/Δt_{n−1}:
//!
//! ```text
//! ρ^{n+1} − [(1+ω)² ρ^n − ω² ρ^{n−1}]/(1+2ω) = Δt_n (1+ω)/(1+2ω) · R(ρ^{n+1}).
//! ```
//!
//! The step grows geometrically (factor `growth`, up to `dt_max`) while Newton converges
//! in a few iterations and is halved on failure; the run stops when `max|∂ρ/∂t| < steady_tol`
//! or at `t_end`. Two drives: fixed τ ([`run_force`]) and a rigid plate at fixed V
//! ([`run_velocity`]), where τ(t) is the algebraic unknown that keeps Vx(H) = V (index-1 DAE,
//! bordered Newton per step).

use serde::{Deserialize, Serialize};

use super::error::{TheoryError, TheoryResult};
use super::layer::Layer;
use super::numeric::solve_tridiagonal;

/// Time-stepping options.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TransientOptions {
    /// Initial time step.
    pub dt: f64,
    /// Largest time step.
    pub dt_max: f64,
    /// Step growth factor after an easy Newton solve (1 = fixed step).
    pub growth: f64,
    /// Final time.
    pub t_end: f64,
    /// Stop once max|∂ρ/∂t| falls below this (0 disables).
    pub steady_tol: f64,
    /// Newton iterations per step.
    pub max_newton: usize,
    /// Record a history sample every this many steps.
    pub record_every: usize,
}

impl Default for TransientOptions {
    fn default() -> Self {
        Self {
            dt: 0.05,
            dt_max: 50.0,
            growth: 1.2,
            t_end: 1e5,
            steady_tol: 1e-11,
            max_newton: 20,
            record_every: 10,
        }
    }
}

/// One history sample.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct TransientSample {
    /// Time.
    pub t: f64,
    /// Shear stress τ(t).
    pub tau: f64,
    /// Plate velocity Vx(H, t).
    pub v_top: f64,
    /// max|∂ρ/∂t| over the last step.
    pub rate: f64,
}

/// Result of a transient run.
#[derive(Clone, Debug, Serialize)]
pub struct TransientResult {
    /// Final time.
    pub t: f64,
    /// Final profile.
    pub rho: Vec<f64>,
    /// Final τ.
    pub tau: f64,
    /// Steps taken.
    pub steps: usize,
    /// Final max|∂ρ/∂t|.
    pub rate: f64,
    /// True if the run stopped on `steady_tol`.
    pub steady: bool,
    /// Recorded history.
    pub history: Vec<TransientSample>,
}

enum Drive {
    Force,
    Velocity(f64),
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
}

/// Transient at fixed shear stress τ from the initial profile `rho0`.
pub fn run_force(
    layer: &Layer,
    tau: f64,
    rho0: &[f64],
    opts: &TransientOptions,
) -> TheoryResult<TransientResult> {
    run(layer, Drive::Force, tau, rho0, opts)
}

/// Transient with the plate at fixed velocity V (τ(t) adjusts); `tau0` starts the first Newton solve.
pub fn run_velocity(
    layer: &Layer,
    v: f64,
    rho0: &[f64],
    tau0: f64,
    opts: &TransientOptions,
) -> TheoryResult<TransientResult> {
    if !(v > 0.0 && v.is_finite()) {
        return Err(TheoryError::InvalidParam {
            name: "v",
            value: v,
            reason: "must be > 0",
        });
    }
    run(layer, Drive::Velocity(v), tau0, rho0, opts)
}

fn validate(opts: &TransientOptions) -> TheoryResult<()> {
    let bad = |name: &'static str, value: f64| {
        Err(TheoryError::InvalidParam {
            name,
            value,
            reason: "must be finite and > 0 (growth ≥ 1)",
        })
    };
    if !(opts.dt > 0.0 && opts.dt.is_finite()) {
        return bad("dt", opts.dt);
    }
    if !(opts.dt_max >= opts.dt && opts.dt_max.is_finite()) {
        return bad("dt_max", opts.dt_max);
    }
    if !(opts.growth >= 1.0 && opts.growth.is_finite()) {
        return bad("growth", opts.growth);
    }
    if !(opts.t_end > 0.0 && opts.t_end.is_finite()) {
        return bad("t_end", opts.t_end);
    }
    Ok(())
}

fn run(
    layer: &Layer,
    drive: Drive,
    tau0: f64,
    rho0: &[f64],
    opts: &TransientOptions,
) -> TheoryResult<TransientResult> {
    validate(opts)?;
    let n = layer.n();
    if rho0.len() != n {
        return Err(TheoryError::InvalidInput(format!(
            "initial profile has {} points, grid has {n}",
            rho0.len()
        )));
    }
    if !(tau0 >= 0.0 && tau0.is_finite()) {
        return Err(TheoryError::InvalidParam {
            name: "tau",
            value: tau0,
            reason: "must be finite and ≥ 0",
        });
    }
    let tol = layer.tol_eff();
    let mut rho: Vec<f64> = rho0.iter().map(|r| r.clamp(0.0, 1.0)).collect();
    let mut prev = rho.clone();
    let mut tau = tau0;
    let mut s = layer.s_profile(tau);
    let (mut res, mut sub, mut diag, mut sup) =
        (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let (mut x1, mut x2, mut tmp, mut b, mut dvdr) = (
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
    );
    let mut hist = vec![0.0; n];
    let mut trial = vec![0.0; n];
    let mu_k = layer.mu_factors();
    let mut t = 0.0;
    let mut dt = opts.dt;
    let mut dt_prev: Option<f64> = None;
    let mut steps = 0usize;
    let mut history = Vec::new();
    let mut rate = f64::INFINITY;
    let mut fails = 0usize;
    while t < opts.t_end {
        let dt_n = dt.min(opts.t_end - t);
        let (beta, omega) = match dt_prev {
            None => (dt_n, 0.0),
            Some(dp) => {
                let w = dt_n / dp;
                (dt_n * (1.0 + w) / (1.0 + 2.0 * w), w)
            }
        };
        for i in 0..n {
            hist[i] = if dt_prev.is_none() {
                rho[i]
            } else {
                ((1.0 + omega).powi(2) * rho[i] - omega * omega * prev[i]) / (1.0 + 2.0 * omega)
            };
        }
        // Newton for the implicit step
        trial.copy_from_slice(&rho);
        let mut tau_t = tau;
        let mut converged = false;
        let mut iters = 0;
        for it in 0..opts.max_newton {
            iters = it + 1;
            if let Drive::Velocity(_) = drive {
                s = layer.s_profile(tau_t);
            }
            layer.residual_jacobian(&trial, &s, &mut res, &mut sub, &mut diag, &mut sup);
            for i in 0..n {
                res[i] -= (trial[i] - hist[i]) / beta;
                diag[i] -= 1.0 / beta;
            }
            let rn = max_abs(&res);
            if !rn.is_finite() {
                return Err(TheoryError::NonFinite("transient residual"));
            }
            match drive {
                Drive::Force => {
                    if rn <= tol {
                        converged = true;
                        break;
                    }
                    for i in 0..n {
                        x1[i] = -res[i];
                    }
                    solve_tridiagonal(&sub, &diag, &sup, &mut x1, &mut tmp)?;
                    for i in 0..n {
                        trial[i] = (trial[i] + x1[i]).clamp(0.0, 1.0);
                    }
                    if max_abs(&x1) < 1e-15 {
                        converged = true;
                        break;
                    }
                }
                Drive::Velocity(v) => {
                    let (vt, dvt) = layer.v_top_derivs(tau_t, &trial, &mu_k, &mut dvdr)?;
                    let g = vt - v;
                    if rn <= tol && g.abs() <= 1e-12 * v {
                        converged = true;
                        break;
                    }
                    layer.dres_dtau(tau_t, &trial, &s, &mut b);
                    for i in 0..n {
                        x1[i] = -res[i];
                        x2[i] = b[i];
                    }
                    solve_tridiagonal(&sub, &diag, &sup, &mut x1, &mut tmp)?;
                    solve_tridiagonal(&sub, &diag, &sup, &mut x2, &mut tmp)?;
                    let (mut c1, mut c2) = (0.0, 0.0);
                    for i in 0..n {
                        c1 += dvdr[i] * x1[i];
                        c2 += dvdr[i] * x2[i];
                    }
                    let den = dvt - c2;
                    if den.abs() < 1e-300 || !den.is_finite() {
                        return Err(TheoryError::Singular("velocity-driven transient step"));
                    }
                    let dtau = (-g - c1) / den;
                    let mut tn = tau_t + dtau;
                    if tn <= 0.0 {
                        tn = 0.5 * tau_t;
                    }
                    for i in 0..n {
                        trial[i] = (trial[i] + x1[i] - x2[i] * dtau).clamp(0.0, 1.0);
                    }
                    tau_t = tn;
                }
            }
        }
        if !converged {
            fails += 1;
            dt *= 0.5;
            if fails > 60 || dt < 1e-14 {
                return Err(TheoryError::NoConvergence {
                    what: "transient step",
                    iterations: opts.max_newton,
                    residual: max_abs(&res),
                });
            }
            continue;
        }
        fails = 0;
        rate = trial
            .iter()
            .zip(&rho)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()))
            / dt_n;
        prev.copy_from_slice(&rho);
        rho.copy_from_slice(&trial);
        tau = tau_t;
        t += dt_n;
        steps += 1;
        dt_prev = Some(dt_n);
        if iters <= 4 {
            dt = (dt * opts.growth).min(opts.dt_max);
        }
        if opts.record_every > 0 && steps.is_multiple_of(opts.record_every) {
            let v_top = layer.velocity(tau, &rho)?.1[n - 1];
            history.push(TransientSample {
                t,
                tau,
                v_top,
                rate,
            });
        }
        if opts.steady_tol > 0.0 && rate < opts.steady_tol {
            return Ok(TransientResult {
                t,
                rho,
                tau,
                steps,
                rate,
                steady: true,
                history,
            });
        }
    }
    Ok(TransientResult {
        t,
        rho,
        tau,
        steps,
        rate,
        steady: false,
        history,
    })
}

#[cfg(test)]
mod tests {
    use super::super::homogeneous::Stability;
    use super::super::layer::LayerParams;
    use super::super::model::ModelParams;
    use super::*;

    fn layer(n: usize) -> Layer {
        let g = LayerParams {
            n,
            ..Default::default()
        };
        Layer::new(ModelParams::default(), g, 50.0, 5.0).unwrap()
    }

    #[test]
    fn long_time_transient_equals_steady_force() {
        let l = layer(201);
        let tau = 16.0;
        let steady = l.solve_force(tau).unwrap().fluid.unwrap();
        // start fully fluid: ρ = ρ−(δ at the top) everywhere
        let r0 = l.model.roots(tau / 50.0).minus.unwrap();
        let tr = run_force(&l, tau, &vec![r0; l.n()], &TransientOptions::default()).unwrap();
        assert!(tr.steady, "rate {}", tr.rate);
        let diff = tr
            .rho
            .iter()
            .zip(&steady.rho)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(diff < 1e-8, "transient vs steady {diff}");
    }

    #[test]
    fn long_time_transient_equals_steady_velocity() {
        let l = layer(201);
        for v in [5.0, 0.05] {
            let steady = l.solve_velocity(v).unwrap();
            // perturb the steady state both ways and let the velocity-controlled dynamics relax
            for sign in [1.0, -1.0] {
                let r0: Vec<f64> = steady
                    .rho
                    .iter()
                    .zip(l.y())
                    .map(|(r, y)| {
                        (r + sign * 0.02 * (-(y - 90.0).powi(2) / 50.0).exp()).clamp(0.0, 1.0)
                    })
                    .collect();
                let tr =
                    run_velocity(&l, v, &r0, steady.tau, &TransientOptions::default()).unwrap();
                assert!(tr.steady, "V {v}: rate {}", tr.rate);
                let diff = tr
                    .rho
                    .iter()
                    .zip(&steady.rho)
                    .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
                assert!(
                    diff < 1e-7,
                    "V {v} sign {sign}: {diff}, τ {} vs {}",
                    tr.tau,
                    steady.tau
                );
                assert!((tr.tau - steady.tau).abs() < 1e-7 * steady.tau);
            }
            if v < 1.0 {
                // force-unstable but velocity-stable
                assert_eq!(steady.stability, Stability::Unstable);
            }
        }
    }
}
