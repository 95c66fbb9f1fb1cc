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
use super::layer::{Layer, Work};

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

/// The initial profile and τ of a run: ρ0 on the grid, τ finite and ≥ 0.
fn check_start(layer: &Layer, tau0: f64, rho0: &[f64]) -> TheoryResult<()> {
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
    Ok(())
}

/// The columns of a step's Newton solve, each of the grid's length: the
/// layer solver's workspace (residual, Jacobian, right-hand sides, trial
/// profile), ∂R/∂τ and ∂Vx(H)/∂ρ (velocity drive) and the BDF2 history
/// term.
struct Scratch {
    w: Work,
    b: Vec<f64>,
    dvdr: Vec<f64>,
    hist: Vec<f64>,
}

impl Scratch {
    fn new(n: usize) -> Scratch {
        Scratch {
            w: Work::new(n),
            b: vec![0.0; n],
            dvdr: vec![0.0; n],
            hist: vec![0.0; n],
        }
    }
}

/// The variable-step BDF2 weights of a step of `dt_n` after one of
/// `dt_prev` (none: backward Euler): writes the history term
/// [(1+ω)² ρ^n − ω² ρ^{n−1}]/(1+2ω) to `hist` and returns β = Δt_n (1+ω)/(1+2ω).
fn bdf2(dt_n: f64, dt_prev: Option<f64>, rho: &[f64], prev: &[f64], hist: &mut [f64]) -> f64 {
    let (beta, omega) = match dt_prev {
        None => (dt_n, 0.0),
        Some(dp) => {
            let w = dt_n / dp;
            (dt_n * (1.0 + w) / (1.0 + 2.0 * w), w)
        }
    };
    for i in 0..hist.len() {
        hist[i] = if dt_prev.is_none() {
            rho[i]
        } else {
            ((1.0 + omega).powi(2) * rho[i] - omega * omega * prev[i]) / (1.0 + 2.0 * omega)
        };
    }
    beta
}

/// What a run holds between steps.
struct Stepper<'a> {
    layer: &'a Layer,
    drive: Drive,
    opts: &'a TransientOptions,
    tol: f64,
    mu_k: Vec<f64>,
    /// The source profile s(y) (recomputed from τ each iteration under the velocity drive).
    s: Vec<f64>,
    sc: Scratch,
}

impl Stepper<'_> {
    /// Newton for the implicit step of weight `beta` from `rho` at τ = `tau`:
    /// `Some((iterations, τ))` with the new profile in `sc.w.trial`, or `None`
    /// if it did not converge within `max_newton` iterations.
    fn newton(&mut self, rho: &[f64], tau: f64, beta: f64) -> TheoryResult<Option<(usize, f64)>> {
        self.sc.w.trial.copy_from_slice(rho);
        let mut tau_t = tau;
        for it in 0..self.opts.max_newton {
            if let Drive::Velocity(_) = self.drive {
                self.s = self.layer.s_profile(tau_t);
            }
            let rn = self.residual(beta)?;
            let done = match self.drive {
                Drive::Force => self.force_update(rn)?,
                Drive::Velocity(v) => self.velocity_update(v, &mut tau_t, rn)?,
            };
            if done {
                return Ok(Some((it + 1, tau_t)));
            }
        }
        Ok(None)
    }

    /// The step's residual R(trial) − (trial − hist)/β and its Jacobian
    /// J_F − I/β in `sc`; returns max|residual|.
    fn residual(&mut self, beta: f64) -> TheoryResult<f64> {
        let sc = &mut self.sc;
        self.layer.residual_jacobian(
            &sc.w.trial,
            &self.s,
            &mut sc.w.res,
            &mut sc.w.sub,
            &mut sc.w.diag,
            &mut sc.w.sup,
        );
        for i in 0..sc.w.res.len() {
            sc.w.res[i] -= (sc.w.trial[i] - sc.hist[i]) / beta;
            sc.w.diag[i] -= 1.0 / beta;
        }
        let rn = max_abs(&sc.w.res);
        if !rn.is_finite() {
            return Err(TheoryError::NonFinite("transient residual"));
        }
        Ok(rn)
    }

    /// One Newton update at fixed τ; true when converged (residual `rn`
    /// within the tolerance, or a vanishing update).
    fn force_update(&mut self, rn: f64) -> TheoryResult<bool> {
        if rn <= self.tol {
            return Ok(true);
        }
        let sc = &mut self.sc;
        for i in 0..sc.w.res.len() {
            sc.w.x1[i] = -sc.w.res[i];
        }
        sc.w.solve_x1()?;
        for i in 0..sc.w.trial.len() {
            sc.w.trial[i] = (sc.w.trial[i] + sc.w.x1[i]).clamp(0.0, 1.0);
        }
        Ok(max_abs(&sc.w.x1) < 1e-15)
    }

    /// One bordered Newton update of (ρ, τ) that keeps the plate at `v`;
    /// true when converged (residual within the tolerance and Vx(H)
    /// within 1e-12 v).
    fn velocity_update(&mut self, v: f64, tau: &mut f64, rn: f64) -> TheoryResult<bool> {
        let (layer, sc) = (self.layer, &mut self.sc);
        let (vt, dvt) = layer.v_top_derivs(*tau, &sc.w.trial, &self.mu_k, &mut sc.dvdr)?;
        let g = vt - v;
        if rn <= self.tol && g.abs() <= 1e-12 * v {
            return Ok(true);
        }
        layer.dres_dtau(*tau, &sc.w.trial, &self.s, &mut sc.b);
        for i in 0..sc.w.res.len() {
            sc.w.x1[i] = -sc.w.res[i];
            sc.w.x2[i] = sc.b[i];
        }
        sc.w.solve_x1()?;
        sc.w.solve_x2()?;
        let (mut c1, mut c2) = (0.0, 0.0);
        for i in 0..sc.dvdr.len() {
            c1 += sc.dvdr[i] * sc.w.x1[i];
            c2 += sc.dvdr[i] * sc.w.x2[i];
        }
        let den = dvt - c2;
        if den.abs() < 1e-300 || !den.is_finite() {
            return Err(TheoryError::Singular("velocity-driven transient step"));
        }
        let dtau = (-g - c1) / den;
        let mut tn = *tau + dtau;
        if tn <= 0.0 {
            tn = 0.5 * *tau;
        }
        for i in 0..sc.w.trial.len() {
            sc.w.trial[i] = (sc.w.trial[i] + sc.w.x1[i] - sc.w.x2[i] * dtau).clamp(0.0, 1.0);
        }
        *tau = tn;
        Ok(false)
    }
}

fn run(
    layer: &Layer,
    drive: Drive,
    tau0: f64,
    rho0: &[f64],
    opts: &TransientOptions,
) -> TheoryResult<TransientResult> {
    validate(opts)?;
    check_start(layer, tau0, rho0)?;
    let n = layer.n();
    let mut rho: Vec<f64> = rho0.iter().map(|r| r.clamp(0.0, 1.0)).collect();
    let mut prev = rho.clone();
    let mut tau = tau0;
    let mut st = Stepper {
        layer,
        drive,
        opts,
        tol: layer.tol_eff(),
        mu_k: layer.mu_factors(),
        s: layer.s_profile(tau),
        sc: Scratch::new(n),
    };
    let (mut t, mut dt, mut dt_prev) = (0.0, opts.dt, None);
    let (mut steps, mut fails, mut rate) = (0usize, 0usize, f64::INFINITY);
    let mut history = Vec::new();
    let mut steady = false;
    while t < opts.t_end {
        let dt_n = dt.min(opts.t_end - t);
        let beta = bdf2(dt_n, dt_prev, &rho, &prev, &mut st.sc.hist);
        let Some((iters, tau_t)) = st.newton(&rho, tau, beta)? else {
            fails += 1;
            dt *= 0.5;
            if fails > 60 || dt < 1e-14 {
                return Err(TheoryError::NoConvergence {
                    what: "transient step",
                    iterations: opts.max_newton,
                    residual: max_abs(&st.sc.w.res),
                });
            }
            continue;
        };
        fails = 0;
        let trial = &st.sc.w.trial;
        rate = trial
            .iter()
            .zip(&rho)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()))
            / dt_n;
        prev.copy_from_slice(&rho);
        rho.copy_from_slice(trial);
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
            steady = true;
            break;
        }
    }
    Ok(TransientResult {
        t,
        rho,
        tau,
        steps,
        rate,
        steady,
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
