//! Thick granular layer under gravity, steady 1D in y (docs/physics.md §5.4, Letter Fig. 4):
//!
//! ```text
//! D ρ'' + F(ρ, δ(y)) = 0  on y ∈ [0, H],  ρ'(0) = ρ'(H) = 0,
//! δ(y) = τ / σ_yy(y),  σ_yy(y) = P_ext + g ν_m (H − y)   (hydrostatic, ν_m = mass per area),
//! dVx/dy = γ̇(y),  μ_f(γ̇) γ̇ = q(ρ) τ,  Vx(0) = 0         (Letter Eqs. sigmaf, sigmaf1).
//! ```
//!
//! Discretization: vertex-centred grid `y_i = i h`, `h = H/(n−1)`, second-order
//! three-point Laplacian with ghost points for the no-flux conditions, trapezoidal
//! rule for Vx. Newton's method with a tridiagonal Jacobian (damped, ρ kept in [0, 1]).
//!
//! Solutions and which one is returned:
//! - `ρ ≡ 1` (solid, Vx ≡ 0) is an exact solution for every τ. It is linearly stable
//!   (force control) for τ < τ_c ([`Layer::tau_solid_threshold`]).
//! - The fluidized solution (solid at the bottom, a front near δ(y) = δ_M, fluid on
//!   top). For a given τ, [`Layer::solve_force`] returns the *most fluid* steady state
//!   (the limit of the OP dynamics started below every steady state, which is the
//!   minimal steady state by the comparison principle) and the solid one, each with its
//!   leading eigenvalue; both are reported when both are stable (hysteresis).
//! - Velocity control: the fluid branch, parametrized by V, is a single curve from
//!   (V → 0, τ → τ_c) through a fold at τ_fold (minimum of τ along it) to V → ∞, and V is
//!   monotone along it (traced by [`Layer::trace_branch`], which follows V and so would
//!   not see a fold in V, and never failed on 1e-5 ≤ V ≤ 1e3). Hence for each V > 0 there
//!   is exactly one solution with Vx(H) = V, found by a bordered Newton method in
//!   (ρ, τ). For V above the fold value it is the force-stable solution; below it, it is
//!   on the force-unstable part of the branch (τ_fold < τ < τ_c), flagged in
//!   [`LayerSolution::stability`]: under a rigid velocity drive the constraint removes
//!   that instability (see `docs/theory.md`, checked by the velocity-controlled transient).

use serde::{Deserialize, Serialize};

use super::error::{TheoryError, TheoryResult};
use super::homogeneous::{delta_maxwell_closed, Stability};
use super::model::ModelParams;
use super::numeric::{brent_min, brent_root, solve_tridiagonal, sym_tridiag_max_eig};

/// The largest round-off floor of the residual a layer may have
/// ([`Layer::tol_eff`]): 1e-4, a thousandth of F's scale; D = 10 at the
/// CLI's largest grid (n = 200,000) has 2.3e-6.
const MAX_TOL_FLOOR: f64 = 1e-4;

/// The largest τ in (a, b] at which `v_top` is defined, by bisection from
/// `a` (defined, or 0) to `b` (undefined); None when none is found.
fn last_defined(mut a: f64, mut b: f64, v_top: &dyn Fn(f64) -> TheoryResult<f64>) -> Option<f64> {
    for _ in 0..100 {
        let m = 0.5 * (a + b);
        if v_top(m).is_ok() {
            a = m;
        } else {
            b = m;
        }
    }
    (a > 0.0).then_some(a)
}

/// The round-off floor of the steady residual D ρ'' + F on a grid of
/// spacing `h`: 64 ε (4D/h² + 1), the three-point Laplacian's cancellation.
fn roundoff_floor(d: f64, h: f64) -> f64 {
    64.0 * f64::EPSILON * (4.0 * d / (h * h) + 1.0)
}

/// How far (max-norm) a Newton candidate of the monotone pseudo-transient
/// method may lie from the iterate it started from: the iterate is then
/// near a steady state (residual below 1e-3 or hardly moving), so the
/// state it approaches is within this, while ρ ≡ 1 is O(1) away from a
/// fluid iterate.
const NEWTON_NEAR: f64 = 0.05;

/// Geometry and solver settings of the thick layer.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LayerParams {
    /// Layer height H = Ly (Letter: 100).
    pub height: f64,
    /// Mass per unit area ν_m of the granulate (default 0.82: area fraction 0.82 of discs with m = π d²/4 · ρ_s, ρ_s = 1; unit-mass discs would give 0.82·4/π ≈ 1.044).
    pub nu_m: f64,
    /// Gravity g (reduced units: 1).
    pub g: f64,
    /// Box width Lx, to convert a plate force into τ = F/Lx (Letter: 50).
    pub lx: f64,
    /// Grid points n (including both plates).
    pub n: usize,
    /// Newton tolerance on the max-norm of the residual.
    pub tol: f64,
    /// Newton iteration limit.
    pub max_newton: usize,
}

impl Default for LayerParams {
    fn default() -> Self {
        Self {
            height: 100.0,
            nu_m: 0.82,
            g: 1.0,
            lx: 50.0,
            n: 401,
            tol: 1e-10,
            max_newton: 100,
        }
    }
}

impl LayerParams {
    /// Check ranges.
    pub fn validate(&self) -> TheoryResult<()> {
        let chk = |name: &'static str, v: f64, ok: bool, reason: &'static str| {
            if ok && v.is_finite() {
                Ok(())
            } else {
                Err(TheoryError::InvalidParam {
                    name,
                    value: v,
                    reason,
                })
            }
        };
        chk(
            "layer.height",
            self.height,
            self.height > 0.0,
            "must be > 0",
        )?;
        chk("layer.nu_m", self.nu_m, self.nu_m >= 0.0, "must be ≥ 0")?;
        chk("layer.g", self.g, self.g >= 0.0, "must be ≥ 0")?;
        chk("layer.lx", self.lx, self.lx > 0.0, "must be > 0")?;
        chk(
            "layer.n",
            self.n as f64,
            self.n >= 5,
            "need at least 5 grid points",
        )?;
        chk("layer.tol", self.tol, self.tol > 0.0, "must be > 0")?;
        chk(
            "layer.max_newton",
            self.max_newton as f64,
            self.max_newton >= 1,
            "must be ≥ 1",
        )
    }
}

/// Which branch a steady state belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Branch {
    /// ρ ≡ 1, no flow.
    Solid,
    /// Partially fluidized (ρ < 1 somewhere).
    Fluid,
}

/// A steady thick-layer profile with its diagnostics.
#[derive(Clone, Debug, Serialize)]
pub struct LayerSolution {
    /// Grid y_i.
    pub y: Vec<f64>,
    /// Hydrostatic normal stress σ_yy(y).
    pub sigma_yy: Vec<f64>,
    /// δ(y) = τ/σ_yy.
    pub delta: Vec<f64>,
    /// Order parameter ρ(y).
    pub rho: Vec<f64>,
    /// Strain rate γ̇ = dVx/dy.
    pub gdot: Vec<f64>,
    /// Velocity Vx(y), Vx(0) = 0.
    pub vx: Vec<f64>,
    /// Shear stress τ = −σ_yx (constant across the layer).
    pub tau: f64,
    /// Plate velocity Vx(H).
    pub v_top: f64,
    /// Solid or fluid branch.
    pub branch: Branch,
    /// Leading eigenvalue of the linearized OP operator at fixed τ (force control).
    pub lambda_max: f64,
    /// Stability under force control, from `lambda_max`.
    pub stability: Stability,
    /// Height where ρ crosses (1 + ρ*)/2 (the solid/fluid front), if any.
    pub front_y: Option<f64>,
    /// Front width estimate 2 sqrt(2D)/(1 − ρ−(δ_M)) divided by h; < 2 means under-resolved.
    pub front_cells: f64,
    /// Newton iterations of the final solve.
    pub iterations: usize,
}

/// One point of the fluid branch traced in V.
#[derive(Clone, Debug, Serialize)]
pub struct BranchPoint {
    /// Plate velocity V.
    pub v: f64,
    /// Shear stress τ.
    pub tau: f64,
    /// Leading force-control eigenvalue.
    pub lambda_max: f64,
    /// Force-control stability.
    pub stability: Stability,
    /// Front height.
    pub front_y: Option<f64>,
    /// ρ at the top plate.
    pub rho_top: f64,
}

/// All steady states found at a given τ (force-driven plate).
#[derive(Clone, Debug, Serialize)]
pub struct ForceSolutions {
    /// The most fluid steady state (None if it is the solid one).
    pub fluid: Option<LayerSolution>,
    /// The solid state ρ ≡ 1 (always a solution; see its stability).
    pub solid: LayerSolution,
}

impl ForceSolutions {
    /// The stable solutions (fluid first).
    pub fn stable(&self) -> Vec<&LayerSolution> {
        let mut v = Vec::new();
        if let Some(f) = &self.fluid {
            if f.stability != Stability::Unstable {
                v.push(f);
            }
        }
        if self.solid.stability != Stability::Unstable {
            v.push(&self.solid);
        }
        v
    }
}

/// Workspace for Newton iterations (no allocation in the loop): the
/// residual and its tridiagonal Jacobian, two right-hand sides, the
/// solver's scratch and the trial profile, each of the grid's length
/// (also the transient solver's, transient.rs).
pub(super) struct Work {
    pub(super) res: Vec<f64>,
    pub(super) sub: Vec<f64>,
    pub(super) diag: Vec<f64>,
    pub(super) sup: Vec<f64>,
    pub(super) x1: Vec<f64>,
    pub(super) x2: Vec<f64>,
    pub(super) tmp: Vec<f64>,
    pub(super) trial: Vec<f64>,
}

impl Work {
    pub(super) fn new(n: usize) -> Self {
        Self {
            res: vec![0.0; n],
            sub: vec![0.0; n],
            diag: vec![0.0; n],
            sup: vec![0.0; n],
            x1: vec![0.0; n],
            x2: vec![0.0; n],
            tmp: vec![0.0; n],
            trial: vec![0.0; n],
        }
    }

    /// `x1` ← J⁻¹ `x1`, J the tridiagonal (`sub`, `diag`, `sup`).
    pub(super) fn solve_x1(&mut self) -> TheoryResult<()> {
        solve_tridiagonal(
            &self.sub,
            &self.diag,
            &self.sup,
            &mut self.x1,
            &mut self.tmp,
        )
    }

    /// `x2` ← J⁻¹ `x2`.
    pub(super) fn solve_x2(&mut self) -> TheoryResult<()> {
        solve_tridiagonal(
            &self.sub,
            &self.diag,
            &self.sup,
            &mut self.x2,
            &mut self.tmp,
        )
    }
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
}

/// A configured thick layer: model, geometry, P_ext, D and the grid.
#[derive(Clone, Debug)]
pub struct Layer {
    /// OP model.
    pub model: ModelParams,
    /// Geometry and solver settings.
    pub geom: LayerParams,
    /// External pressure (plate weight per length) P_ext.
    pub p_ext: f64,
    /// OP diffusion coefficient D (the Letter's only fitted parameter).
    pub d: f64,
    y: Vec<f64>,
    sigma_yy: Vec<f64>,
    h: f64,
    source: Option<Vec<f64>>,
}

impl Layer {
    /// Build a layer on `geom.n` grid points; validates every input.
    pub fn new(model: ModelParams, geom: LayerParams, p_ext: f64, d: f64) -> TheoryResult<Self> {
        model.validate()?;
        geom.validate()?;
        if !(p_ext > 0.0 && p_ext.is_finite()) {
            return Err(TheoryError::InvalidParam {
                name: "p_ext",
                value: p_ext,
                reason: "must be > 0",
            });
        }
        if !(d > 0.0 && d.is_finite()) {
            return Err(TheoryError::InvalidParam {
                name: "d",
                value: d,
                reason: "must be > 0",
            });
        }
        let n = geom.n;
        let h = geom.height / (n - 1) as f64;
        // the residual's round-off floor (tol_eff) grows with D/h²: above
        // MAX_TOL_FLOOR (F is O(0.1)) a start could pass for converged
        if roundoff_floor(d, h) > MAX_TOL_FLOOR {
            return Err(TheoryError::InvalidParam {
                name: "d",
                value: d,
                reason: "D/h² is so large that round-off in D ρ'' exceeds 1e-4 of a residual of \
                         F (O(0.1)): use a smaller D or fewer grid points",
            });
        }
        let y: Vec<f64> = (0..n).map(|i| i as f64 * h).collect();
        let sigma_yy = y
            .iter()
            .map(|&yi| p_ext + geom.g * geom.nu_m * (geom.height - yi))
            .collect();
        Ok(Self {
            model,
            geom,
            p_ext,
            d,
            y,
            sigma_yy,
            h,
            source: None,
        })
    }

    /// The same layer on a different grid.
    pub fn with_n(&self, n: usize) -> TheoryResult<Self> {
        let mut g = self.geom.clone();
        g.n = n;
        Self::new(self.model.clone(), g, self.p_ext, self.d)
    }

    /// The same layer with an added source term S_i: D ρ'' + F + S = 0 (manufactured solutions).
    pub fn with_source(mut self, source: Vec<f64>) -> TheoryResult<Self> {
        if source.len() != self.n() {
            return Err(TheoryError::InvalidInput(format!(
                "source has {} points, grid has {}",
                source.len(),
                self.n()
            )));
        }
        self.source = Some(source);
        Ok(self)
    }

    /// Number of grid points.
    pub fn n(&self) -> usize {
        self.y.len()
    }

    /// Grid spacing h.
    pub fn h(&self) -> f64 {
        self.h
    }

    /// Grid y_i.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// Hydrostatic σ_yy(y_i) = P_ext + g ν_m (H − y_i) (docs/physics.md §5.4).
    pub fn sigma_yy(&self) -> &[f64] {
        &self.sigma_yy
    }

    /// Convert a plate force per box (F) into τ = F/Lx (docs/physics.md §5.4).
    pub fn tau_from_force(&self, force: f64) -> f64 {
        force / self.geom.lx
    }

    fn check_tau(tau: f64) -> TheoryResult<()> {
        if tau >= 0.0 && tau.is_finite() {
            Ok(())
        } else {
            Err(TheoryError::InvalidParam {
                name: "tau",
                value: tau,
                reason: "shear stress must be finite and ≥ 0",
            })
        }
    }

    /// s(δ(y_i)) for all i at shear stress τ.
    pub(super) fn s_profile(&self, tau: f64) -> Vec<f64> {
        self.sigma_yy
            .iter()
            .map(|&sy| self.model.s(tau / sy))
            .collect()
    }

    /// Steady residual R_i = D(Lρ)_i + F(ρ_i, δ_i) + S_i and its tridiagonal Jacobian.
    pub(super) fn residual_jacobian(
        &self,
        rho: &[f64],
        s: &[f64],
        res: &mut [f64],
        sub: &mut [f64],
        diag: &mut [f64],
        sup: &mut [f64],
    ) {
        let n = rho.len();
        let c = self.d / (self.h * self.h);
        for i in 0..n {
            let (f, df) = self.model.f_and_drho_s(rho[i], s[i]);
            let lap = if i == 0 {
                sub[i] = 0.0;
                sup[i] = 2.0 * c;
                2.0 * (rho[1] - rho[0])
            } else if i == n - 1 {
                sub[i] = 2.0 * c;
                sup[i] = 0.0;
                2.0 * (rho[n - 2] - rho[n - 1])
            } else {
                sub[i] = c;
                sup[i] = c;
                rho[i - 1] - 2.0 * rho[i] + rho[i + 1]
            };
            diag[i] = -2.0 * c + df;
            res[i] = c * lap + f + self.source.as_ref().map_or(0.0, |src| src[i]);
        }
    }

    fn residual_norm(&self, rho: &[f64], s: &[f64], w: &mut Work) -> f64 {
        let Work {
            res,
            sub,
            diag,
            sup,
            ..
        } = w;
        self.residual_jacobian(rho, s, res, sub, diag, sup);
        max_abs(res)
    }

    /// ∂R_i/∂τ = ∂_δF(ρ_i, δ_i)/σ_yy,i, with s_i = s(δ_i) precomputed.
    pub(super) fn dres_dtau(&self, tau: f64, rho: &[f64], s: &[f64], out: &mut [f64]) {
        let m = &self.model;
        for i in 0..rho.len() {
            let sy = self.sigma_yy[i];
            let delta = tau / sy;
            out[i] = -2.0 * m.big_a * delta * m.rho_star * m.rho_star * s[i] * (1.0 - rho[i]) / sy;
        }
    }

    /// Effective residual tolerance: the user tolerance, floored at round-off of D(Lρ).
    pub(super) fn tol_eff(&self) -> f64 {
        self.geom.tol.max(roundoff_floor(self.d, self.h))
    }

    /// Newton solve of the steady problem at fixed τ from `rho` (overwritten); returns iterations.
    fn newton_force(&self, s: &[f64], rho: &mut [f64], w: &mut Work) -> TheoryResult<usize> {
        let tol = self.tol_eff();
        let mut rn = self.residual_norm(rho, s, w);
        for it in 0..self.geom.max_newton {
            if !rn.is_finite() {
                return Err(TheoryError::NonFinite("layer Newton residual"));
            }
            if rn <= tol {
                return Ok(it);
            }
            for i in 0..rho.len() {
                w.x1[i] = -w.res[i];
            }
            w.solve_x1()?;
            let step = max_abs(&w.x1);
            let mut alpha = 1.0;
            loop {
                for i in 0..rho.len() {
                    w.trial[i] = (rho[i] + alpha * w.x1[i]).clamp(0.0, 1.0);
                }
                let trial = std::mem::take(&mut w.trial);
                let rt = self.residual_norm(&trial, s, w);
                w.trial = trial;
                if rt <= (1.0 - 1e-4 * alpha) * rn || alpha < 1.0 / 1024.0 {
                    rho.copy_from_slice(&w.trial);
                    rn = rt;
                    break;
                }
                alpha *= 0.5;
            }
            if alpha * step < 1e-15 && rn <= 1e3 * tol {
                return Ok(it + 1);
            }
        }
        // recompute so that w.res matches rho
        let rn = self.residual_norm(rho, s, w);
        if rn <= tol {
            return Ok(self.geom.max_newton);
        }
        Err(TheoryError::NoConvergence {
            what: "layer Newton (force-driven)",
            iterations: self.geom.max_newton,
            residual: rn,
        })
    }

    /// Leading eigenvalue of D L + diag(∂_ρF) at (ρ, τ): < 0 means linearly stable under force control.
    pub fn lambda_max(&self, tau: f64, rho: &[f64]) -> f64 {
        let n = rho.len();
        let c = self.d / (self.h * self.h);
        let mut diag = vec![0.0; n];
        let mut off2 = vec![0.0; n];
        for i in 0..n {
            let s = self.model.s(tau / self.sigma_yy[i]);
            diag[i] = -2.0 * c + self.model.f_and_drho_s(rho[i], s).1;
            if i > 0 {
                // symmetrized: boundary rows carry 2c, so the products are 2c² there
                let a = if i == 1 || i == n - 1 {
                    2.0 * c * c
                } else {
                    c * c
                };
                off2[i] = a;
            }
        }
        sym_tridiag_max_eig(&diag, &off2, 1e-12 * (4.0 * c + 1.0))
    }

    /// Strain rate and velocity profile for (ρ, τ): μ_f(γ̇)γ̇ = q(ρ)τ, Vx by the trapezoidal rule.
    pub fn velocity(&self, tau: f64, rho: &[f64]) -> TheoryResult<(Vec<f64>, Vec<f64>)> {
        let n = rho.len();
        let mut gdot = vec![0.0; n];
        for i in 0..n {
            gdot[i] = self
                .model
                .strain_rate_at(self.model.q(rho[i]) * tau, self.sigma_yy[i])?
                .0;
        }
        let mut vx = vec![0.0; n];
        for i in 1..n {
            vx[i] = vx[i - 1] + 0.5 * self.h * (gdot[i - 1] + gdot[i]);
        }
        Ok((gdot, vx))
    }

    /// The viscosity factor μ_f(σ_yy)/μ_f of each cell ([`ModelParams::mu_factor`]):
    /// fixed for a layer, so a solve takes it once for all its evaluations.
    pub(super) fn mu_factors(&self) -> Vec<f64> {
        self.sigma_yy
            .iter()
            .map(|&sy| self.model.mu_factor(sy))
            .collect()
    }

    /// Vx(H), ∂Vx(H)/∂ρ_i (into `dv_drho`) and ∂Vx(H)/∂τ; `mu_k` is
    /// [`Layer::mu_factors`].
    pub(super) fn v_top_derivs(
        &self,
        tau: f64,
        rho: &[f64],
        mu_k: &[f64],
        dv_drho: &mut [f64],
    ) -> TheoryResult<(f64, f64)> {
        let n = rho.len();
        let (mut v, mut dvt) = (0.0, 0.0);
        for i in 0..n {
            let wgt = if i == 0 || i == n - 1 {
                0.5 * self.h
            } else {
                self.h
            };
            let (q, dq) = self.model.q_and_dq(rho[i]);
            let (g, dg) = self.model.strain_rate_scaled(q * tau, mu_k[i])?;
            v += wgt * g;
            dvt += wgt * dg * q;
            dv_drho[i] = wgt * dg * dq * tau;
        }
        Ok((v, dvt))
    }

    /// Front width estimate in cells: 2 sqrt(2D)/(1 − ρ−(δ_M)) / h.
    pub fn front_cells(&self) -> f64 {
        let dm = delta_maxwell_closed(&self.model);
        let rm = self.model.roots(dm).minus.unwrap_or(0.0);
        2.0 * (2.0 * self.d).sqrt() / (1.0 - rm) / self.h
    }

    /// Assemble a [`LayerSolution`] (velocity, stability, front) from a converged (ρ, τ).
    pub fn solution(
        &self,
        tau: f64,
        rho: Vec<f64>,
        iterations: usize,
    ) -> TheoryResult<LayerSolution> {
        let (gdot, vx) = self.velocity(tau, &rho)?;
        if rho.iter().chain(vx.iter()).any(|x| !x.is_finite()) {
            return Err(TheoryError::NonFinite("layer solution"));
        }
        let lambda_max = self.lambda_max(tau, &rho);
        let solid = rho.iter().all(|&r| r >= 1.0 - 1e-12);
        let mark = 0.5 * (1.0 + self.model.rho_star);
        let front_y = (1..rho.len()).rev().find_map(|i| {
            let (a, b) = (rho[i - 1], rho[i]);
            ((a - mark) * (b - mark) <= 0.0 && a != b)
                .then(|| self.y[i - 1] + (a - mark) / (a - b) * self.h)
        });
        Ok(LayerSolution {
            y: self.y.clone(),
            sigma_yy: self.sigma_yy.clone(),
            delta: self.sigma_yy.iter().map(|&s| tau / s).collect(),
            v_top: *vx.last().unwrap_or(&0.0),
            gdot,
            vx,
            tau,
            branch: if solid { Branch::Solid } else { Branch::Fluid },
            lambda_max,
            stability: Stability::from_rate(if lambda_max.abs() < 1e-9 {
                0.0
            } else {
                lambda_max
            }),
            front_y,
            front_cells: self.front_cells(),
            rho,
            iterations,
        })
    }

    /// Local-equilibrium initial guess: fluid branch ρ−(δ) above the Maxwell height, solid below, joined by a tanh front.
    pub fn maxwell_guess(&self, tau: f64) -> Vec<f64> {
        let m = &self.model;
        let dm = delta_maxwell_closed(m);
        let rm = m.roots(dm).minus.unwrap_or(0.0);
        let w = 2.0 * (2.0 * self.d).sqrt() / (1.0 - rm);
        let gn = self.geom.g * self.geom.nu_m;
        // σ_yy(y_M) = τ/δ_M
        let y_m = if gn > 0.0 {
            self.geom.height - (tau / dm - self.p_ext) / gn
        } else if tau / self.p_ext > dm {
            -1e300
        } else {
            1e300
        };
        self.y
            .iter()
            .zip(&self.sigma_yy)
            .map(|(&y, &sy)| {
                let delta = tau / sy;
                let rf = m.roots(delta.max(m.delta_star)).minus.unwrap_or(m.rho_star);
                let solid_frac = 0.5 * (1.0 - ((y - y_m) / w).tanh());
                (rf + (1.0 - rf) * solid_frac).clamp(0.0, 1.0)
            })
            .collect()
    }

    /// Most fluid steady state at τ by monotone pseudo-transient continuation from a constant sub-solution.
    ///
    /// ρ_lo = ρ−(δ_max) (or 0 if δ_max < δ*) lies below every steady state and F(ρ_lo, δ(y)) ≥ 0,
    /// so backward-Euler steps with dt < 1/max ∂_ρF increase monotonically to the minimal steady state;
    /// Newton is tried whenever the residual is small, and accepted only if it lands above the
    /// iterate on a stable state.
    fn ptc_minimal(&self, tau: f64, s: &[f64], w: &mut Work) -> TheoryResult<(Vec<f64>, usize)> {
        let m = &self.model;
        let n = self.n();
        let s_min = s.iter().cloned().fold(f64::INFINITY, f64::min);
        let delta_max = s
            .iter()
            .zip(&self.sigma_yy)
            .map(|(_, &sy)| tau / sy)
            .fold(0.0, f64::max);
        let rho_lo = m.roots(delta_max).minus.unwrap_or(0.0);
        let rs = m.rho_star;
        let rc = ((1.0 + 2.0 * rs) / 3.0).clamp(0.0, 1.0);
        let lmax = m.f_and_drho_s(rc, s_min).1.max(0.0);
        let dt = if lmax > 0.0 {
            (0.5 / lmax).min(50.0)
        } else {
            50.0
        };
        let tol = self.tol_eff();
        let mut rho = vec![rho_lo; n];
        let mut old = vec![0.0; n];
        let mut cand = vec![0.0; n];
        let max_steps = 200_000usize;
        let mut last_try = 0usize;
        for step in 0..max_steps {
            old.copy_from_slice(&rho);
            // one BE step: (ρ − old)/dt − R(ρ) = 0, Newton from old
            let mut conv = false;
            for _ in 0..30 {
                let Work {
                    res,
                    sub,
                    diag,
                    sup,
                    x1,
                    tmp,
                    ..
                } = w;
                self.residual_jacobian(&rho, s, res, sub, diag, sup);
                for i in 0..n {
                    x1[i] = res[i] - (rho[i] - old[i]) / dt;
                    diag[i] -= 1.0 / dt;
                }
                let rn = max_abs(x1);
                if rn <= tol {
                    conv = true;
                    break;
                }
                for v in x1.iter_mut() {
                    *v = -*v;
                }
                solve_tridiagonal(sub, diag, sup, x1, tmp)?;
                for i in 0..n {
                    rho[i] = (rho[i] + x1[i]).clamp(0.0, 1.0);
                }
                if max_abs(x1) < 1e-14 {
                    conv = true;
                    break;
                }
            }
            if !conv {
                return Err(TheoryError::NoConvergence {
                    what: "pseudo-transient backward-Euler step",
                    iterations: 30,
                    residual: f64::NAN,
                });
            }
            let rn = self.residual_norm(&rho, s, w);
            if !rn.is_finite() {
                return Err(TheoryError::NonFinite("pseudo-transient residual"));
            }
            if rn <= tol {
                return Ok((rho, step + 1));
            }
            let change = rho
                .iter()
                .zip(&old)
                .fold(0.0_f64, |a, (x, y)| a.max((x - y).abs()));
            if (rn < 1e-3 || change < 1e-6) && step >= last_try + 5 {
                last_try = step;
                cand.copy_from_slice(&rho);
                if let Ok(it) = self.newton_force(s, &mut cand, w) {
                    // the steady state the iterate approaches from below, not
                    // another one Newton jumped to (ρ ≡ 1 is above every
                    // iterate and stable below τ_c)
                    let above = cand.iter().zip(&rho).all(|(c, r)| *c >= r - 1e-7);
                    let near = cand
                        .iter()
                        .zip(&rho)
                        .all(|(c, r)| (c - r).abs() <= NEWTON_NEAR);
                    if above && near && self.lambda_max(tau, &cand) <= 1e-9 {
                        return Ok((cand.clone(), step + 1 + it));
                    }
                }
            }
        }
        Err(TheoryError::NoConvergence {
            what: "pseudo-transient continuation",
            iterations: max_steps,
            residual: f64::NAN,
        })
    }

    /// Steady states at given τ (force-driven plate): the most fluid one and the solid one, with stability.
    /// Which fluid state is returned: the fast path's, when Newton from the Maxwell-front guess
    /// converges to a fluid, linearly stable state (that it is the most fluid one is not checked
    /// there), else the monotone pseudo-transient method's (`ptc_minimal`).
    pub fn solve_force(&self, tau: f64) -> TheoryResult<ForceSolutions> {
        Self::check_tau(tau)?;
        let n = self.n();
        let s = self.s_profile(tau);
        let mut w = Work::new(n);
        // Fast path: Newton from the Maxwell-front guess, accepted if it is a fluid, linearly
        // stable state
        let mut fluid: Option<(Vec<f64>, usize)> = None;
        let mut rho = self.maxwell_guess(tau);
        if rho.iter().any(|&r| r < 1.0 - 1e-6) {
            if let Ok(it) = self.newton_force(&s, &mut rho, &mut w) {
                let is_fluid = rho.iter().any(|&r| r < 1.0 - 1e-9);
                if is_fluid && self.lambda_max(tau, &rho) < -1e-9 {
                    fluid = Some((rho, it));
                }
            }
        }
        if fluid.is_none() {
            let (rho, it) = self.ptc_minimal(tau, &s, &mut w)?;
            if rho.iter().any(|&r| r < 1.0 - 1e-9) {
                fluid = Some((rho, it));
            }
        }
        let solid = self.solution(tau, vec![1.0; n], 0)?;
        let fluid = match fluid {
            Some((rho, it)) => Some(self.solution(tau, rho, it)?),
            None => None,
        };
        Ok(ForceSolutions { fluid, solid })
    }

    /// The most fluid steady state at τ computed only by the monotone pseudo-transient method (reference path).
    pub fn solve_force_minimal(&self, tau: f64) -> TheoryResult<LayerSolution> {
        Self::check_tau(tau)?;
        let s = self.s_profile(tau);
        let mut w = Work::new(self.n());
        let (rho, it) = self.ptc_minimal(tau, &s, &mut w)?;
        self.solution(tau, rho, it)
    }

    /// Newton solve at fixed τ from a given initial profile (any branch; used for manufactured solutions).
    pub fn solve_force_from(&self, tau: f64, guess: Vec<f64>) -> TheoryResult<LayerSolution> {
        Self::check_tau(tau)?;
        if guess.len() != self.n() {
            return Err(TheoryError::InvalidInput("guess length ≠ grid size".into()));
        }
        let s = self.s_profile(tau);
        let mut w = Work::new(self.n());
        let mut rho = guess;
        let it = self.newton_force(&s, &mut rho, &mut w)?;
        self.solution(tau, rho, it)
    }

    /// Bordered Newton in (ρ, τ) for R(ρ, τ) = 0, Vx(H; ρ, τ) = V, from (rho, tau).
    fn bordered_newton(
        &self,
        v: f64,
        rho: &mut [f64],
        tau: &mut f64,
        w: &mut Work,
    ) -> TheoryResult<usize> {
        let n = rho.len();
        let tol = self.tol_eff();
        let vtol = 1e-12;
        let mut dvdr = vec![0.0; n];
        let mut b = vec![0.0; n];
        let mu_k = self.mu_factors();
        let eval = |rho: &[f64],
                    tau: f64,
                    w: &mut Work,
                    dvdr: &mut [f64],
                    b: &mut [f64]|
         -> TheoryResult<(f64, f64, f64)> {
            let s = self.s_profile(tau);
            let Work {
                res,
                sub,
                diag,
                sup,
                ..
            } = w;
            self.residual_jacobian(rho, &s, res, sub, diag, sup);
            self.dres_dtau(tau, rho, &s, b);
            let (vt, dvt) = self.v_top_derivs(tau, rho, &mu_k, dvdr)?;
            let g = (vt - v) / v;
            Ok((max_abs(res).max(g.abs() * tol / vtol), g, dvt))
        };
        let (mut merit, mut g, mut dvt) = eval(rho, *tau, w, &mut dvdr, &mut b)?;
        let mut trial = vec![0.0; n];
        for it in 0..self.geom.max_newton {
            if !merit.is_finite() {
                return Err(TheoryError::NonFinite("bordered Newton"));
            }
            if max_abs(&w.res) <= tol && g.abs() <= vtol {
                return Ok(it);
            }
            // J x1 = −R, J x2 = b
            for i in 0..n {
                w.x1[i] = -w.res[i];
                w.x2[i] = b[i];
            }
            w.solve_x1()?;
            w.solve_x2()?;
            // constraint row: (c·Δρ + d Δτ)/V = −g
            let (mut c1, mut c2) = (0.0, 0.0);
            for i in 0..n {
                c1 += dvdr[i] * w.x1[i];
                c2 += dvdr[i] * w.x2[i];
            }
            let den = dvt - c2;
            if den.abs() < 1e-300 || !den.is_finite() {
                return Err(TheoryError::Singular("bordered Newton (V-fold?)"));
            }
            let dtau = (-g * v - c1) / den;
            let mut alpha = 1.0;
            let rho_old: Vec<f64> = rho.to_vec();
            let tau_old = *tau;
            loop {
                let mut tn = tau_old + alpha * dtau;
                if tn <= 0.0 {
                    tn = 0.5 * tau_old;
                }
                for i in 0..n {
                    trial[i] = (rho_old[i] + alpha * (w.x1[i] - w.x2[i] * dtau)).clamp(0.0, 1.0);
                }
                let (mt, gt, dvtt) = eval(&trial, tn, w, &mut dvdr, &mut b)?;
                if mt <= (1.0 - 1e-4 * alpha) * merit || alpha < 1.0 / 1024.0 {
                    rho.copy_from_slice(&trial);
                    *tau = tn;
                    merit = mt;
                    g = gt;
                    dvt = dvtt;
                    break;
                }
                alpha *= 0.5;
            }
        }
        Err(TheoryError::NoConvergence {
            what: "bordered Newton (velocity-driven)",
            iterations: self.geom.max_newton,
            residual: merit,
        })
    }

    fn check_v(v: f64) -> TheoryResult<()> {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(TheoryError::InvalidParam {
                name: "v",
                value: v,
                reason: "plate velocity must be finite and > 0 (V = 0 is the solid state ρ ≡ 1 for any τ ≤ τ_c)",
            })
        }
    }

    /// Estimate τ for plate velocity V from the Maxwell-front guess (monotone in τ; Brent).
    /// Where the velocity is undefined above some τ (a shear-thinning law with a stress
    /// maximum), the bracket stops at the largest τ that has one; a V beyond that τ's
    /// velocity is [`TheoryError::NoSolution`] naming the largest reachable V.
    fn tau_guess(&self, v: f64) -> TheoryResult<f64> {
        let v_top = |tau: f64| -> TheoryResult<f64> {
            let rho = self.maxwell_guess(tau);
            self.velocity(tau, &rho).map(|(_, vx)| vx[vx.len() - 1])
        };
        let mut hi = self.p_ext * delta_maxwell_closed(&self.model);
        let mut defined = 0.0;
        let mut k = 0;
        loop {
            match v_top(hi) {
                Ok(vt) if vt >= v => break,
                Ok(_) => defined = hi,
                Err(e) => {
                    hi = last_defined(defined, hi, &v_top).ok_or(e)?;
                    let vmax = v_top(hi)?;
                    if vmax < v {
                        return Err(TheoryError::NoSolution(format!(
                            "plate velocity {v:.4e} is beyond the largest this law reaches \
                             ({vmax:.4e} at τ = {hi:.4e}: the fluid stress cannot grow further)"
                        )));
                    }
                    break;
                }
            }
            hi *= 2.0;
            k += 1;
            if k > 2000 || !hi.is_finite() {
                return Err(TheoryError::NoBracket("τ for the requested V"));
            }
        }
        let vg = |tau: f64| v_top(tau).map_or(f64::INFINITY, |vt| vt - v);
        let mut lo = 0.5 * hi;
        let mut k = 0;
        while vg(lo) > 0.0 {
            lo *= 0.5;
            k += 1;
            if k > 2000 || lo == 0.0 {
                return Err(TheoryError::NoBracket("τ for the requested V"));
            }
        }
        brent_root(vg, lo, hi, 1e-10 * hi, 200)
    }

    /// Velocity-driven plate: the unique point of the fluid branch with Vx(H) = V (module doc).
    pub fn solve_velocity(&self, v: f64) -> TheoryResult<LayerSolution> {
        Self::check_v(v)?;
        let tau0 = self.tau_guess(v)?;
        let mut rho = self.maxwell_guess(tau0);
        let mut tau = tau0;
        let mut w = Work::new(self.n());
        match self.bordered_newton(v, &mut rho, &mut tau, &mut w) {
            Ok(it) if rho.iter().any(|&r| r < 1.0) => self.solution(tau, rho, it),
            _ => self.solve_velocity_by_continuation(v),
        }
    }

    /// Velocity-driven solve from a given start (ρ, τ), e.g. the neighbouring point of a continuation.
    pub fn solve_velocity_from(
        &self,
        v: f64,
        rho: Vec<f64>,
        tau: f64,
    ) -> TheoryResult<LayerSolution> {
        Self::check_v(v)?;
        Self::check_tau(tau)?;
        let mut rho = rho;
        let mut tau = tau;
        let mut w = Work::new(self.n());
        let it = self.bordered_newton(v, &mut rho, &mut tau, &mut w)?;
        self.solution(tau, rho, it)
    }

    /// Fallback: a fluid state from pseudo-transient continuation, then natural continuation in log V.
    fn solve_velocity_by_continuation(&self, v: f64) -> TheoryResult<LayerSolution> {
        let m = &self.model;
        let d1 = super::homogeneous::delta_solid_closed(m).unwrap_or(2.0 * m.delta_star);
        let mut tau_a = 1.5 * d1 * self.p_ext;
        let start = loop {
            let sol = self.solve_force_minimal(tau_a)?;
            if sol.branch == Branch::Fluid && sol.v_top > 0.0 {
                break sol;
            }
            tau_a *= 2.0;
            if tau_a > 1e12 {
                return Err(TheoryError::NoSolution(
                    "no fluid state found for any τ".into(),
                ));
            }
        };
        let (mut rho, mut tau, mut lv) = (start.rho, start.tau, start.v_top.ln());
        let target = v.ln();
        let mut step = 0.5_f64;
        let mut w = Work::new(self.n());
        while (target - lv).abs() > 1e-14 {
            let dl = (target - lv).clamp(-step, step);
            let mut r2 = rho.clone();
            let mut t2 = tau;
            match self.bordered_newton((lv + dl).exp(), &mut r2, &mut t2, &mut w) {
                Ok(_) if r2.iter().any(|&r| r < 1.0) => {
                    rho = r2;
                    tau = t2;
                    lv += dl;
                    step = (step * 1.5).min(1.0);
                }
                _ => {
                    step *= 0.5;
                    if step < 1e-6 {
                        return Err(TheoryError::NoConvergence {
                            what: "continuation in V",
                            iterations: 0,
                            residual: (target - lv).abs(),
                        });
                    }
                }
            }
        }
        let it = self.bordered_newton(v, &mut rho, &mut tau, &mut w)?;
        self.solution(tau, rho, it)
    }

    /// Trace the fluid branch at the given plate velocities (sorted ascending), by continuation in V.
    pub fn trace_branch(&self, vs: &[f64]) -> TheoryResult<Vec<BranchPoint>> {
        let mut vs: Vec<f64> = vs.to_vec();
        vs.sort_by(|a, b| a.total_cmp(b));
        let mut out = Vec::with_capacity(vs.len());
        let mut prev: Option<LayerSolution> = None;
        for &v in &vs {
            let sol = match &prev {
                Some(p) => self
                    .solve_velocity_from(v, p.rho.clone(), p.tau)
                    .or_else(|_| self.solve_velocity(v))?,
                None => self.solve_velocity(v)?,
            };
            out.push(BranchPoint {
                v,
                tau: sol.tau,
                lambda_max: sol.lambda_max,
                stability: sol.stability,
                front_y: sol.front_y,
                rho_top: *sol.rho.last().unwrap_or(&1.0),
            });
            prev = Some(sol);
        }
        Ok(out)
    }

    /// τ_c: the solid layer ρ ≡ 1 is linearly stable (force control) iff τ < τ_c.
    pub fn tau_solid_threshold(&self) -> TheoryResult<f64> {
        let ones = vec![1.0; self.n()];
        let f = |tau: f64| self.lambda_max(tau, &ones);
        let mut hi = self.p_ext
            * super::homogeneous::delta_solid_closed(&self.model).ok_or_else(|| {
                TheoryError::NoSolution("ρ* ≤ 1/2: the solid never loses stability".into())
            })?;
        let mut k = 0;
        while f(hi) < 0.0 {
            hi *= 1.5;
            k += 1;
            if k > 200 {
                return Err(TheoryError::NoBracket("τ_c"));
            }
        }
        brent_root(f, 0.0, hi, 1e-12 * hi, 200)
    }

    /// τ_fold (minimum of τ along the fluid branch) and the plate velocity there, by Brent minimization in log V.
    pub fn tau_fold(&self, v_lo: f64, v_hi: f64) -> TheoryResult<(f64, f64)> {
        Self::check_v(v_lo)?;
        Self::check_v(v_hi)?;
        // coarse scan to bracket the minimum
        let k = 24;
        let vs: Vec<f64> = (0..=k)
            .map(|i| (v_lo.ln() + (v_hi.ln() - v_lo.ln()) * i as f64 / k as f64).exp())
            .collect();
        let pts = self.trace_branch(&vs)?;
        let (imin, _) = pts
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.tau.total_cmp(&b.1.tau))
            .ok_or(TheoryError::NoBracket("τ_fold"))?;
        if imin == 0 || imin == k {
            return Err(TheoryError::NoBracket(
                "τ_fold (minimum at the end of the V range)",
            ));
        }
        let (a, b) = (vs[imin - 1].ln(), vs[imin + 1].ln());
        let start = self.solve_velocity(vs[imin])?;
        let f = |lv: f64| -> f64 {
            self.solve_velocity_from(lv.exp(), start.rho.clone(), start.tau)
                .map(|s| s.tau)
                .unwrap_or(f64::INFINITY)
        };
        let (lv, tau) = brent_min(f, a, b, 1e-6, 200)?;
        Ok((tau, lv.exp()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn case_a(n: usize, d: f64) -> Layer {
        let g = LayerParams {
            n,
            ..Default::default()
        };
        Layer::new(ModelParams::default(), g, 50.0, d).unwrap()
    }

    #[test]
    fn force_driven_case_a_has_fluid_and_solid() {
        let l = case_a(401, 5.0);
        let tau_c = l.tau_solid_threshold().unwrap();
        // Between fold and τ_c both are stable.
        let tau = 0.5 * (tau_c + 50.0 * delta_maxwell_closed(&l.model)) + 0.5;
        let fs = l.solve_force(tau).unwrap();
        let fl = fs.fluid.as_ref().expect("fluid state");
        assert_eq!(fl.stability, Stability::Stable);
        assert!(fl.v_top > 0.0);
        // the fast path agrees with the monotone reference path
        let reference = l.solve_force_minimal(tau).unwrap();
        let diff = fl
            .rho
            .iter()
            .zip(&reference.rho)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(diff < 1e-7, "fast vs monotone path: {diff}");
        // solid stable below τ_c, unstable above
        assert_eq!(fs.solid.stability, Stability::Stable);
        let above = l.solve_force(tau_c * 1.01).unwrap();
        assert_eq!(above.solid.stability, Stability::Unstable);
        assert_eq!(above.stable().len(), 1);
    }

    #[test]
    fn velocity_driven_tau_root() {
        let l = case_a(401, 5.0);
        for &v in &[0.05, 5.0, 50.0] {
            let sol = l.solve_velocity(v).unwrap();
            assert!((sol.v_top - v).abs() < 1e-9 * v, "V {v}: {}", sol.v_top);
            // the force-driven solve at that τ reproduces the same V (when force-stable)
            if sol.stability == Stability::Stable {
                let fs = l.solve_force(sol.tau).unwrap();
                let f = fs.fluid.unwrap();
                assert!((f.v_top - v).abs() < 1e-6 * v, "{} vs {v}", f.v_top);
            }
        }
    }

    #[test]
    fn extreme_cases_no_nan() {
        // thin boundary layers
        let l = case_a(2001, 1e-3);
        let sol = l.solve_velocity(5.0).unwrap();
        assert!(sol.rho.iter().all(|r| r.is_finite()));
        assert!((sol.v_top - 5.0).abs() < 1e-8);
        // front sits at the Maxwell height for small D
        let dm = delta_maxwell_closed(&l.model);
        let y_front = sol.front_y.unwrap();
        let i = ((y_front / l.h()).round() as usize).min(l.n() - 1);
        assert!(
            (sol.delta[i] - dm).abs() < 2e-3,
            "δ at front {} vs δ_M {dm}",
            sol.delta[i]
        );
        // A = 100
        let m = ModelParams {
            big_a: 100.0,
            ..Default::default()
        };
        let l = Layer::new(m, LayerParams::default(), 50.0, 5.0).unwrap();
        assert!(l.solve_velocity(5.0).unwrap().v_top > 0.0);
        // V → 0 and V very large
        let l = case_a(401, 5.0);
        let tau_c = l.tau_solid_threshold().unwrap();
        let small = l.solve_velocity(1e-6).unwrap();
        assert!(
            (small.tau - tau_c).abs() < 1e-2 * tau_c,
            "{} vs τ_c {tau_c}",
            small.tau
        );
        assert_eq!(small.stability, Stability::Unstable);
        let big = l.solve_velocity(1e6).unwrap();
        assert!((big.v_top / 1e6 - 1.0).abs() < 1e-9);
        assert!((big.tau - 1e6 * 12.0 / 100.0).abs() < 1e-3 * big.tau);
        // δ exactly at the thresholds (top of the layer): the solid is stable
        // below τ_c and marginal at it; a fluid state, where one is
        // returned, is fluid, stable (force drive) and above the fold
        let (tau_fold, _) = l.tau_fold(1e-3, 1e2).unwrap();
        for tau in [
            50.0 * l.model.delta_star,
            50.0 * super::super::homogeneous::delta_solid_closed(&l.model).unwrap(),
            tau_c,
        ] {
            let fs = l.solve_force(tau).unwrap();
            if tau < tau_c {
                assert_eq!(fs.solid.stability, Stability::Stable, "solid at τ = {tau}");
            } else {
                assert!(
                    fs.solid.lambda_max.abs() < 1e-6,
                    "λ of the solid at τ_c: {}",
                    fs.solid.lambda_max
                );
            }
            if let Some(f) = &fs.fluid {
                assert!(
                    f.rho.iter().any(|&r| r < 0.99),
                    "a fluid state at τ = {tau}"
                );
                assert!(
                    f.lambda_max <= 1e-9 && tau >= tau_fold - 1e-6,
                    "fluid at τ = {tau}"
                );
            }
        }
        // above the fold and below τ_c the fluid state exists beside the solid
        let mid = 0.5 * (tau_fold + tau_c);
        let fs = l.solve_force(mid).unwrap();
        let f = fs.fluid.expect("a fluid state between τ_fold and τ_c");
        assert_eq!(
            (f.stability, fs.solid.stability),
            (Stability::Stable, Stability::Stable)
        );
        // invalid inputs are errors, not NaN
        assert!(l.solve_velocity(0.0).is_err());
        assert!(l.solve_velocity(f64::NAN).is_err());
        assert!(l.solve_force(-1.0).is_err());
        assert!(Layer::new(ModelParams::default(), LayerParams::default(), 0.0, 5.0).is_err());
        // a D whose round-off floor would pass the start for converged
        let huge = Layer::new(ModelParams::default(), LayerParams::default(), 50.0, 1e12);
        assert!(matches!(
            huge,
            Err(TheoryError::InvalidParam { name: "d", .. })
        ));
        assert!(Layer::new(ModelParams::default(), LayerParams::default(), 50.0, 1e4).is_ok());
    }

    /// Case (a)'s layer (P_ext = 50, D = 5) with a shear-thinning law.
    fn thinning_layer(gdot_c: f64, n: f64, mu_inf: f64) -> Layer {
        let m = ModelParams {
            shear_thinning: Some(super::super::model::ShearThinning { gdot_c, n, mu_inf }),
            ..Default::default()
        };
        Layer::new(m, LayerParams::default(), 50.0, 5.0).unwrap()
    }

    /// A shear-thinning law with a stress maximum (μ_∞ = 0, n = 2): a V the
    /// layer can reach is solved, one beyond the largest is `NoSolution`
    /// naming it (it was a bracket error on an infinite endpoint).
    #[test]
    fn a_velocity_beyond_a_stress_maximum_is_named() {
        let l = thinning_layer(1.0, 2.0, 0.0);
        let ok = l.solve_velocity(1.0).unwrap();
        assert!((ok.v_top - 1.0).abs() < 1e-8, "{}", ok.v_top);
        let err = l.solve_velocity(1e4).unwrap_err();
        assert!(
            matches!(&err, TheoryError::NoSolution(m) if m.contains("beyond the largest")),
            "{err}"
        );
    }

    /// Without gravity δ = τ/P_ext is uniform and the no-flux Laplacian's
    /// constant mode leads, so the solid loses stability exactly where the
    /// homogeneous solid does: τ_c = P_ext δ_solid (closed form).
    #[test]
    fn without_gravity_tau_c_is_p_ext_times_delta_solid() {
        let geom = LayerParams {
            g: 0.0,
            ..LayerParams::default()
        };
        let l = Layer::new(ModelParams::default(), geom, 50.0, 5.0).unwrap();
        let want = 50.0 * super::super::homogeneous::delta_solid_closed(&l.model).unwrap();
        let tau_c = l.tau_solid_threshold().unwrap();
        assert!(
            (tau_c - want).abs() < 1e-9 * want,
            "τ_c = {tau_c} against {want}"
        );
    }

    #[test]
    fn fold_is_where_force_stability_changes() {
        let l = case_a(201, 5.0);
        let (tau_f, v_f) = l.tau_fold(1e-3, 1e2).unwrap();
        let tau_c = l.tau_solid_threshold().unwrap();
        assert!(tau_f < tau_c);
        let at = l.solve_velocity(v_f).unwrap();
        assert!(at.lambda_max.abs() < 2e-3, "λ at fold {}", at.lambda_max);
        assert_eq!(
            l.solve_velocity(2.0 * v_f).unwrap().stability,
            Stability::Stable
        );
        assert_eq!(
            l.solve_velocity(0.5 * v_f).unwrap().stability,
            Stability::Unstable
        );
        // below the fold only the solid exists under force control
        let fs = l.solve_force(tau_f * 0.999).unwrap();
        assert!(fs.fluid.is_none());
        assert_eq!(fs.stable().len(), 1);
    }

    #[test]
    fn shear_thinning_layer() {
        let l = thinning_layer(0.5, 0.8, 1.0);
        let sol = l.solve_velocity(5.0).unwrap();
        assert!((sol.v_top - 5.0).abs() < 1e-9);
        let newt = case_a(401, 5.0).solve_velocity(5.0).unwrap();
        // shear-thinning needs less stress for the same V
        assert!(sol.tau < newt.tau);
    }
}
