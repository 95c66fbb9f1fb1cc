//! The fitted OP model of the Letter: `F(ρ, δ)`, the constitutive ratios
//! `q`, `q_x`, `q_y`, the fluid viscosity `μ_f(γ̇)`, and the sign of the OP equation.
//!
//! # The OP equation and its sign
//!
//! The Letter (Eq. GL) writes `Dρ/Dt = D∇²ρ − F(ρ, δ)` with (Eq. FF)
//!
//! ```text
//! F(ρ, δ) = (1 − ρ) G(ρ, δ),   G = ρ² − 2ρ*ρ + ρ*² s(δ),   s(δ) = exp[−A(δ² − δ*²)].
//! ```
//!
//! The roots in ρ are `ρ = 1` and `ρ± = ρ*(1 ± sqrt(1 − s))` (real for `δ ≥ δ*`),
//! so `F = −(ρ − 1)(ρ − ρ+)(ρ − ρ−)`. Linearizing `dρ/dt = σ F` (σ = ±1)
//! about a root `r` gives `d(ρ − r)/dt = σ ∂_ρF(r) (ρ − r)`, stable iff `σ ∂_ρF(r) < 0`, with
//!
//! ```text
//! ∂_ρF(1)  = −G(1) = −[(1 − ρ*)² − ρ*²(1 − s)]
//! ∂_ρF(ρ−) = (1 − ρ−)(ρ− − ρ+) = −2ρ*(1 − ρ−) sqrt(1 − s)   < 0
//! ∂_ρF(ρ+) = (1 − ρ+)(ρ+ − ρ−) = +2ρ*(1 − ρ+) sqrt(1 − s)   > 0 while ρ+ < 1
//! ```
//!
//! With σ = +1: `ρ = 1` is stable iff `G(1) > 0` iff `s > (2ρ* − 1)/ρ*²` iff
//! `δ < δ1`; `ρ−` is stable wherever it exists (`δ > δ*`); `ρ+` is the unstable
//! middle branch joining them (saddle-node with `ρ−` at `δ*`, transcritical
//! exchange with `ρ = 1` at `δ1`). That is exactly the MD picture of the Letter
//! (solid up to `δ1 ≈ 0.32`, drop to the small-ρ branch, re-jamming at
//! `δ2 ≈ 0.23 < δ1`). With σ = −1 every stability is reversed: the solid would be
//! stable only *above* `δ1`, the observed small-ρ branch `ρ−` would be unstable,
//! and for `ρ < ρ−`, where `F > 0`, `dρ/dt = −F < 0` drives ρ below 0 without
//! bound: there is no bounded stable fluid state at all. Hence the Letter's `−F` is a sign
//! slip for *this* `F` (it holds for `F` defined as the derivative of the free
//! energy, `F_Letter = −F_fit`); every solver of this module integrates
//! **`Dρ/Dt = D∇²ρ + F(ρ, δ)`** (docs/physics.md §5.2) with [`ModelParams::f`]
//! and [`ModelParams::df_drho`] as they stand (the ramp test in
//! homogeneous.rs fails with the other sign: its jumps would not happen).

use serde::{Deserialize, Serialize};

use super::error::{TheoryError, TheoryResult};

/// Shear-thinning law `μ_f(γ̇) = μ_∞ + (μ_f − μ_∞) / (1 + (γ̇/γ̇_c)^n)` (beyond the Letter).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ShearThinning {
    /// Crossover strain rate γ̇_c.
    pub gdot_c: f64,
    /// Exponent n (> 0; the fluid stress μγ̇ is monotone for n ≤ 1 or μ_∞ large enough).
    pub n: f64,
    /// High-rate viscosity μ_∞ (≥ 0; below μ_f the law thins, above it
    /// thickens, as the Couette stops measure: σ^f_yx grows faster than γ̇).
    pub mu_inf: f64,
}

impl Default for ShearThinning {
    fn default() -> Self {
        Self {
            gdot_c: 1.0,
            n: 0.5,
            mu_inf: 0.0,
        }
    }
}

/// Parameters of the OP model; defaults are the Letter's fitted values.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ModelParams {
    /// ρ* in F (Letter Eq. FF; 0.6).
    pub rho_star: f64,
    /// A in F (Letter Eq. FF; 25). Alias `A`.
    #[serde(alias = "A")]
    pub big_a: f64,
    /// δ* in F (Letter Eq. FF; 0.26).
    pub delta_star: f64,
    /// Exponent a of q(ρ) = (1 − ρ)^a (Letter Fig. 2a; 2.5). Alias `a`.
    #[serde(alias = "a")]
    pub q_exp: f64,
    /// Exponent b of q_x(ρ) = (1 − ρ)^b (Letter Fig. 2b; 1.9). Alias `b`.
    #[serde(alias = "b")]
    pub qx_exp: f64,
    /// Inner exponent c of q_y(ρ) = (1 − ρ^c)^b' (Letter Fig. 2b; 1.2). Alias `c`.
    #[serde(alias = "c")]
    pub qy_inner_exp: f64,
    /// Outer exponent b' of q_y(ρ) = (1 − ρ^c)^b' (Letter Fig. 2b; 1.9). Alias `b_prime`.
    #[serde(alias = "b_prime")]
    pub qy_exp: f64,
    /// Newtonian fluid viscosity μ_f, σ^f_yx = μ_f γ̇ (Letter Fig. 3; 12); μ_0 of the shear-thinning law.
    pub mu_f: f64,
    /// Optional shear-thinning of μ_f (absent: Newtonian, as in the Letter).
    pub shear_thinning: Option<ShearThinning>,
    /// Optional inner exponent c of q(ρ) = (1 − ρ^c)^a (absent: the Letter's
    /// (1 − ρ)^a; the calibration uses it when the power law's local exponent
    /// drifts with ρ, docs/calibration.md §3.1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_inner_exp: Option<f64>,
    /// Optional pressure dependence of μ_f (absent: one μ_f everywhere).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mu_f_pressure: Option<MuPressure>,
}

/// μ_f(σ_yy) = μ_f (σ_yy / p_ref)^β: the fluid viscosity's dependence on the
/// local normal stress, fitted across the Couette pressures
/// (docs/calibration.md §3.2); multiplies every viscosity of the law.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MuPressure {
    /// Reference pressure at which μ_f holds.
    pub p_ref: f64,
    /// Exponent β.
    pub beta: f64,
}

impl Default for ModelParams {
    fn default() -> Self {
        Self {
            rho_star: 0.6,
            big_a: 25.0,
            delta_star: 0.26,
            q_exp: 2.5,
            qx_exp: 1.9,
            qy_inner_exp: 1.2,
            qy_exp: 1.9,
            mu_f: 12.0,
            shear_thinning: None,
            q_inner_exp: None,
            mu_f_pressure: None,
        }
    }
}

/// The three roots of F in ρ at fixed δ (Letter Eq. FF).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Roots {
    /// ρ+ = ρ*(1 + sqrt(1 − s)), the unstable middle branch (None for δ < δ*).
    pub plus: Option<f64>,
    /// ρ− = ρ*(1 − sqrt(1 − s)), the stable fluid branch (None for δ < δ*).
    pub minus: Option<f64>,
}

fn check(name: &'static str, value: f64, ok: bool, reason: &'static str) -> TheoryResult<()> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(TheoryError::InvalidParam {
            name,
            value,
            reason,
        })
    }
}

impl ModelParams {
    /// Check that every parameter is finite and in its admissible range.
    pub fn validate(&self) -> TheoryResult<()> {
        check(
            "rho_star",
            self.rho_star,
            self.rho_star > 0.25 && self.rho_star < 1.0,
            "must lie in (0.25, 1) (Maxwell point needs ρ* > 1/4)",
        )?;
        check("big_a", self.big_a, self.big_a > 0.0, "must be > 0")?;
        check(
            "big_a",
            self.big_a,
            self.big_a * self.delta_star * self.delta_star < 700.0,
            "A δ*² must be < 700 (exp overflow)",
        )?;
        check(
            "delta_star",
            self.delta_star,
            self.delta_star > 0.0,
            "must be > 0",
        )?;
        check(
            "q_exp",
            self.q_exp,
            self.q_exp >= 1.0,
            "must be ≥ 1 (q differentiable at ρ = 1)",
        )?;
        check("qx_exp", self.qx_exp, self.qx_exp > 0.0, "must be > 0")?;
        check(
            "qy_inner_exp",
            self.qy_inner_exp,
            self.qy_inner_exp > 0.0,
            "must be > 0",
        )?;
        check("qy_exp", self.qy_exp, self.qy_exp > 0.0, "must be > 0")?;
        check("mu_f", self.mu_f, self.mu_f > 0.0, "must be > 0")?;
        if let Some(c) = self.q_inner_exp {
            check(
                "q_inner_exp",
                c,
                c >= 1.0,
                "must be ≥ 1 (q differentiable at ρ = 0)",
            )?;
        }
        if let Some(mp) = &self.mu_f_pressure {
            check(
                "mu_f_pressure.p_ref",
                mp.p_ref,
                mp.p_ref > 0.0,
                "must be > 0",
            )?;
            check(
                "mu_f_pressure.beta",
                mp.beta,
                mp.beta.abs() < 10.0,
                "must be finite, |β| < 10",
            )?;
        }
        if let Some(st) = &self.shear_thinning {
            check(
                "shear_thinning.gdot_c",
                st.gdot_c,
                st.gdot_c > 0.0,
                "must be > 0",
            )?;
            check("shear_thinning.n", st.n, st.n > 0.0, "must be > 0")?;
            check(
                "shear_thinning.mu_inf",
                st.mu_inf,
                st.mu_inf >= 0.0,
                "must be ≥ 0 (below mu_f the law thins, above it thickens)",
            )?;
        }
        Ok(())
    }

    /// s(δ) = exp[−A(δ² − δ*²)] (Letter Eq. FF).
    #[inline]
    pub fn s(&self, delta: f64) -> f64 {
        (-self.big_a * (delta * delta - self.delta_star * self.delta_star)).exp()
    }

    /// G(ρ, δ) = ρ² − 2ρ*ρ + ρ*² s(δ), so that F = (1 − ρ) G (Letter Eq. FF).
    #[inline]
    pub fn g(&self, rho: f64, delta: f64) -> f64 {
        let rs = self.rho_star;
        rho * rho - 2.0 * rs * rho + rs * rs * self.s(delta)
    }

    /// F(ρ, δ) = (1 − ρ)(ρ² − 2ρ*ρ + ρ*² exp[−A(δ² − δ*²)]) (Letter Eq. FF).
    #[inline]
    pub fn f(&self, rho: f64, delta: f64) -> f64 {
        (1.0 - rho) * self.g(rho, delta)
    }

    /// F and ∂F/∂ρ together, given s(δ) precomputed (hot path of the layer solver).
    #[inline]
    pub fn f_and_drho_s(&self, rho: f64, s: f64) -> (f64, f64) {
        let rs = self.rho_star;
        let g = rho * rho - 2.0 * rs * rho + rs * rs * s;
        let one = 1.0 - rho;
        (one * g, -g + one * 2.0 * (rho - rs))
    }

    /// ∂F/∂ρ = −G + (1 − ρ)(2ρ − 2ρ*).
    #[inline]
    pub fn df_drho(&self, rho: f64, delta: f64) -> f64 {
        self.f_and_drho_s(rho, self.s(delta)).1
    }

    /// ∂F/∂δ = −2Aδ ρ*² s(δ) (1 − ρ).
    #[inline]
    pub fn df_ddelta(&self, rho: f64, delta: f64) -> f64 {
        let rs = self.rho_star;
        -2.0 * self.big_a * delta * rs * rs * self.s(delta) * (1.0 - rho)
    }

    /// The non-trivial roots ρ± of F at δ (closed form, Letter Eq. FF).
    pub fn roots(&self, delta: f64) -> Roots {
        let disc = 1.0 - self.s(delta);
        if disc < 0.0 {
            return Roots {
                plus: None,
                minus: None,
            };
        }
        let r = disc.sqrt();
        Roots {
            plus: Some(self.rho_star * (1.0 + r)),
            minus: Some(self.rho_star * (1.0 - r)),
        }
    }

    /// q(ρ) = (1 − ρ)^a = σ^f_yx / σ_yx (Letter Fig. 2a), ρ clamped to [0, 1];
    /// (1 − ρ^c)^a with [`ModelParams::q_inner_exp`] = c.
    #[inline]
    pub fn q(&self, rho: f64) -> f64 {
        match self.q_inner_exp {
            None => (1.0 - rho).clamp(0.0, 1.0).powf(self.q_exp),
            Some(c) => (1.0 - rho.clamp(0.0, 1.0).powf(c))
                .clamp(0.0, 1.0)
                .powf(self.q_exp),
        }
    }

    /// dq/dρ = −a (1 − ρ)^(a−1), or −a c ρ^(c−1) (1 − ρ^c)^(a−1).
    #[inline]
    pub fn dq(&self, rho: f64) -> f64 {
        match self.q_inner_exp {
            None => -self.q_exp * (1.0 - rho).clamp(0.0, 1.0).powf(self.q_exp - 1.0),
            Some(c) => {
                let r = rho.clamp(0.0, 1.0);
                -self.q_exp
                    * c
                    * r.powf(c - 1.0)
                    * (1.0 - r.powf(c)).clamp(0.0, 1.0).powf(self.q_exp - 1.0)
            }
        }
    }

    /// (q(ρ), dq/dρ) together, with two powers instead of five: q is
    /// [`ModelParams::q`] bit for bit, and dq reuses them (r^(c−1) = r^c / r,
    /// u^(a−1) = q / u where r, u > 0), so it differs from
    /// [`ModelParams::dq`] by rounding only (a few ulp; tested). The layer
    /// solves take it in every cell of every Newton evaluation.
    #[inline]
    pub fn q_and_dq(&self, rho: f64) -> (f64, f64) {
        let a = self.q_exp;
        // the inner term (ρ or ρ^c) and −a times its derivative
        let (rc, k) = match self.q_inner_exp {
            None => (rho, -a),
            Some(c) => {
                let r = rho.clamp(0.0, 1.0);
                let rc = r.powf(c);
                let r_cm1 = if r > 0.0 { rc / r } else { r.powf(c - 1.0) };
                (rc, -a * c * r_cm1)
            }
        };
        let u = (1.0 - rc).clamp(0.0, 1.0);
        let q = u.powf(a);
        let u_am1 = if u > 0.0 { q / u } else { u.powf(a - 1.0) };
        (q, k * u_am1)
    }

    /// The factor μ_f(σ_yy)/μ_f of [`MuPressure`] (1 without it).
    pub fn mu_factor(&self, sigma_yy: f64) -> f64 {
        self.mu_f_pressure
            .map_or(1.0, |m| (sigma_yy / m.p_ref).max(0.0).powf(m.beta))
    }

    /// [`ModelParams::strain_rate`] at normal stress σ_yy: every viscosity
    /// scaled by [`ModelParams::mu_factor`], so γ̇ solves σ_f(γ̇) = σ / factor.
    pub fn strain_rate_at(&self, sigma: f64, sigma_yy: f64) -> TheoryResult<(f64, f64)> {
        self.strain_rate_scaled(sigma, self.mu_factor(sigma_yy))
    }

    /// [`ModelParams::strain_rate_at`] with its factor `k` =
    /// [`ModelParams::mu_factor`] already known (a layer's is fixed per cell).
    #[inline]
    pub fn strain_rate_scaled(&self, sigma: f64, k: f64) -> TheoryResult<(f64, f64)> {
        let (g, dg) = self.strain_rate(sigma / k)?;
        Ok((g, dg / k))
    }

    /// q_x(ρ) = (1 − ρ)^b = σ^f_xx / σ_xx (Letter Fig. 2b).
    pub fn qx(&self, rho: f64) -> f64 {
        (1.0 - rho).clamp(0.0, 1.0).powf(self.qx_exp)
    }

    /// q_y(ρ) = (1 − ρ^c)^b' = σ^f_yy / σ_yy (Letter Fig. 2b).
    pub fn qy(&self, rho: f64) -> f64 {
        (1.0 - rho.clamp(0.0, 1.0).powf(self.qy_inner_exp))
            .clamp(0.0, 1.0)
            .powf(self.qy_exp)
    }

    /// Fluid viscosity μ_f(γ̇): constant μ_f (Letter Fig. 3) or the [`ShearThinning`] law.
    pub fn mu_f_at(&self, gdot: f64) -> f64 {
        match &self.shear_thinning {
            None => self.mu_f,
            Some(st) => {
                let x = (gdot.abs() / st.gdot_c).powf(st.n);
                st.mu_inf + (self.mu_f - st.mu_inf) / (1.0 + x)
            }
        }
    }

    /// Fluid shear stress σ_f(γ̇) = μ_f(γ̇) γ̇ and its derivative dσ_f/dγ̇.
    pub fn fluid_stress(&self, gdot: f64) -> (f64, f64) {
        match &self.shear_thinning {
            None => (self.mu_f * gdot, self.mu_f),
            Some(st) => {
                let g = gdot.max(0.0);
                let x = (g / st.gdot_c).powf(st.n);
                let d0 = self.mu_f - st.mu_inf;
                let sig = st.mu_inf * g + d0 * g / (1.0 + x);
                // d/dg [g/(1+x)] = (1 + x − n x)/(1+x)²
                let dsig = st.mu_inf + d0 * (1.0 + (1.0 - st.n) * x) / ((1.0 + x) * (1.0 + x));
                (sig, dsig)
            }
        }
    }

    /// Strain rate γ̇ ≥ 0 with σ_f(γ̇) = σ (smallest root), and dγ̇/dσ; errors if σ exceeds the law's maximum.
    pub fn strain_rate(&self, sigma: f64) -> TheoryResult<(f64, f64)> {
        if !sigma.is_finite() {
            return Err(TheoryError::NonFinite("fluid stress"));
        }
        if self.shear_thinning.is_none() {
            return Ok((sigma / self.mu_f, 1.0 / self.mu_f));
        }
        if sigma <= 0.0 {
            let (_, d) = self.fluid_stress(0.0);
            return Ok((0.0, 1.0 / d));
        }
        // Bracket: σ_f(γ̇) ≤ μ_f γ̇, so the root is ≥ σ/μ_f; expand upwards.
        let mut lo = 0.0;
        let mut hi = sigma / self.mu_f;
        let mut prev = 0.0;
        loop {
            let (s_hi, _) = self.fluid_stress(hi);
            if s_hi >= sigma {
                break;
            }
            if s_hi < prev || hi > 1e300 {
                return Err(TheoryError::NoSolution(format!(
                    "fluid stress {sigma:.4e} exceeds the maximum of the shear-thinning law \
                     (σ_f(γ̇) stops increasing at γ̇ ≈ {hi:.3e})"
                )));
            }
            prev = s_hi;
            lo = hi;
            hi *= 2.0;
        }
        // Safeguarded Newton inside [lo, hi].
        let mut x = 0.5 * (lo + hi);
        for _ in 0..200 {
            let (s, ds) = self.fluid_stress(x);
            let r = s - sigma;
            if r > 0.0 {
                hi = x;
            } else {
                lo = x;
            }
            let mut xn = if ds > 0.0 { x - r / ds } else { f64::NAN };
            if !(xn > lo && xn < hi) {
                xn = 0.5 * (lo + hi);
            }
            if (xn - x).abs() <= 1e-15 * x.max(1e-300) || hi - lo <= 1e-15 * hi {
                x = xn;
                break;
            }
            x = xn;
        }
        let (_, ds) = self.fluid_stress(x);
        if ds <= 0.0 {
            return Err(TheoryError::NoSolution(format!(
                "shear-thinning law is not monotone at γ̇ = {x:.3e} (dσ_f/dγ̇ = {ds:.3e})"
            )));
        }
        Ok((x, 1.0 / ds))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roots_are_roots_and_derivatives_match() {
        let m = ModelParams::default();
        for &d in &[0.27, 0.29, 0.31, 0.4] {
            let r = m.roots(d);
            for x in [r.plus.unwrap(), r.minus.unwrap(), 1.0] {
                assert!(m.f(x, d).abs() < 1e-14, "F({x},{d}) = {}", m.f(x, d));
            }
            let h = 1e-6;
            let rho = 0.37;
            let fd = (m.f(rho + h, d) - m.f(rho - h, d)) / (2.0 * h);
            assert!((fd - m.df_drho(rho, d)).abs() < 1e-8);
            let fd = (m.f(rho, d + h) - m.f(rho, d - h)) / (2.0 * h);
            assert!((fd - m.df_ddelta(rho, d)).abs() < 1e-7);
        }
        assert!(m.roots(0.25).plus.is_none());
    }

    #[test]
    fn q_and_dq_give_q_exactly_and_dq_to_rounding() {
        // the Letter's power law and the calibrated (1 − ρ^c)^a forms,
        // exponents below and above 1 (docs/calibration.md)
        for (a, c) in [
            (1.5, None),
            (0.8, None),
            (2.85, Some(1.316)),
            (2.2, Some(0.9)),
        ] {
            let m = ModelParams {
                q_exp: a,
                q_inner_exp: c,
                ..Default::default()
            };
            for k in 0..=1000 {
                let rho = k as f64 / 1000.0;
                let (q, dq) = m.q_and_dq(rho);
                assert_eq!(q.to_bits(), m.q(rho).to_bits(), "q at ρ = {rho}");
                let want = m.dq(rho);
                let tol = 1e-14 * want.abs().max(f64::MIN_POSITIVE);
                assert!(
                    (dq - want).abs() <= tol || dq == want,
                    "dq at ρ = {rho}, a = {a}, c = {c:?}: {dq} against {want}"
                );
            }
        }
    }

    #[test]
    fn shear_thinning_inverse() {
        let mut m = ModelParams {
            shear_thinning: Some(ShearThinning {
                gdot_c: 0.5,
                n: 0.7,
                mu_inf: 0.0,
            }),
            ..Default::default()
        };
        m.validate().unwrap();
        for &g in &[1e-6, 0.1, 1.0, 10.0, 1e4] {
            let (s, _) = m.fluid_stress(g);
            let (g2, dg) = m.strain_rate(s).unwrap();
            assert!((g2 - g).abs() < 1e-10 * g.max(1e-6), "{g} {g2}");
            let (s2, _) = m.fluid_stress(g2 * (1.0 + 1e-6));
            assert!(((s2 - s) / (g2 * 1e-6) - 1.0 / dg).abs() < 1e-4 / dg);
        }
        // n > 1 with μ_∞ = 0 has a stress maximum: a clear error beyond it.
        m.shear_thinning = Some(ShearThinning {
            gdot_c: 1.0,
            n: 2.0,
            mu_inf: 0.0,
        });
        let err = m.strain_rate(100.0).unwrap_err();
        assert!(matches!(err, TheoryError::NoSolution(_)), "{err}");
        assert_eq!(
            ModelParams::default().strain_rate(24.0).unwrap(),
            (2.0, 1.0 / 12.0)
        );
        // thickening (μ∞ > μ0, the Couette stops' trend): monotone, inverted
        // to round-off, between the two viscosities at every rate
        m.shear_thinning = Some(ShearThinning {
            gdot_c: 0.3,
            n: 1.0,
            mu_inf: 30.0,
        });
        m.validate().unwrap();
        for &g in &[1e-6, 0.1, 1.0, 10.0, 1e4] {
            let (s, ds) = m.fluid_stress(g);
            assert!(ds > 0.0 && s > 12.0 * g && s < 30.0 * g, "{g}: {s} {ds}");
            let (g2, _) = m.strain_rate(s).unwrap();
            assert!((g2 - g).abs() < 1e-10 * g.max(1e-6), "{g} {g2}");
        }
    }
}
