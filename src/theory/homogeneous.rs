//! Homogeneous (thin Couette) layer: steady branches of `dρ/dt = F(ρ, δ)`,
//! their stability, the two thresholds, the Maxwell point, the linear
//! relaxation rates, and the quasi-static hysteresis ramp with a fluctuation model.
//!
//! Thresholds (closed form, from the roots of F, Letter Eq. FF; derivation in
//! [`super::model`] and `docs/theory.md`):
//! - fluid branch exists iff `1 − s(δ) ≥ 0` iff `δ ≥ δ_fluid = δ*` (saddle-node of ρ±);
//! - solid `ρ = 1` stable iff `G(1) > 0` iff `s > (2ρ* − 1)/ρ*²` iff
//!   `δ < δ_solid = sqrt(δ*² + ln[ρ*²/(2ρ* − 1)]/A)` (transcritical, ρ+ = 1; needs ρ* > 1/2);
//! - Maxwell point (equal "free energy" of ρ− and 1, `∫_{ρ−}^1 F dρ = 0`): for the cubic
//!   `F = −(ρ−1)(ρ−ρ+)(ρ−ρ−)` this is `ρ+ = (1 + ρ−)/2`, i.e. `sqrt(1 − s) = (1 − ρ*)/(3ρ*)`,
//!   `δ_M = sqrt(δ*² − ln[1 − ((1 − ρ*)/(3ρ*))²]/A)`; a solid/fluid front is stationary there.
//!
//! # Fluctuation model of the ramp
//!
//! `ρ = 1` is an exact fixed point of `dρ/dt = F` for every δ, so a deterministic
//! solver started at 1 never leaves it. Two models are provided ([`FluctuationKind`]):
//! - `Floor` (default, `eps = 1e-3`): the state is projected onto `ρ ≤ 1 − ε` after every
//!   step (RK4): the solid is "almost" jammed, a fraction ε of contacts is always fluid.
//!   Deterministic; the up-jump then happens once the growth `∫ ∂_ρF(1) dt` (= `∫ −G(1) dt`) of the
//!   perturbation ε reaches O(1): `δ_up ≈ δ_solid + sqrt(2 r ln(u_m/ε)/κ)`,
//!   `κ = −∂_δ G(1)|δ_solid`, `u_m = 1 − mark` (dynamic bifurcation delay).
//! - `Noise`: Euler–Maruyama for `dρ = F dt + a dW` with a seeded RNG, reflected at
//!   ρ = 1 and ρ = 0; ensembles over seeds give the jump-point distribution.
//!
//! A jump is recorded when ρ crosses `mark = (1 + ρ*)/2` (downwards on the way up,
//! upwards on the way down): the fluid branch never exceeds ρ* and the solid sits above 1 − ε.
//! The down-jump (slow passage through the saddle-node at δ*) is delayed by
//! `δ* − δ_down ≈ Ω (ab)^(−1/3) r^(2/3)`, `Ω = 2.33811` (first zero of Ai),
//! `a = 1 − ρ*`, `b = 2Aδ*ρ*²(1 − ρ*)`.

use serde::{Deserialize, Serialize};

use super::error::{TheoryError, TheoryResult};
use super::model::ModelParams;
use super::numeric::{brent_min, brent_root, Rng};

/// Linear stability of a steady state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stability {
    /// All perturbations decay.
    Stable,
    /// Some perturbation grows.
    Unstable,
    /// Zero eigenvalue (at a bifurcation point, to 1e-12).
    Marginal,
}

impl Stability {
    /// Classify an eigenvalue (growth rate) λ of `d(δρ)/dt = λ δρ`.
    pub fn from_rate(lambda: f64) -> Self {
        if lambda.abs() <= 1e-12 {
            Stability::Marginal
        } else if lambda < 0.0 {
            Stability::Stable
        } else {
            Stability::Unstable
        }
    }
}

/// One δ of the bifurcation diagram: the three roots of F and their growth rates `∂_ρF`.
#[derive(Clone, Debug, Serialize)]
pub struct BranchPoint {
    /// Normalized shear stress δ.
    pub delta: f64,
    /// Growth rate ∂_ρF(1, δ) = −G(1, δ) of the solid state.
    pub rate_solid: f64,
    /// Stability of ρ = 1.
    pub solid: Stability,
    /// ρ− (stable fluid branch), if δ ≥ δ*.
    pub rho_minus: Option<f64>,
    /// Growth rate ∂_ρF(ρ−).
    pub rate_minus: Option<f64>,
    /// ρ+ (middle branch), if δ ≥ δ*.
    pub rho_plus: Option<f64>,
    /// Growth rate ∂_ρF(ρ+).
    pub rate_plus: Option<f64>,
}

/// The homogeneous branches at the given δ values, with the stability of each root.
pub fn branches(model: &ModelParams, deltas: &[f64]) -> Vec<BranchPoint> {
    deltas
        .iter()
        .map(|&delta| {
            let r = model.roots(delta);
            let rate_solid = model.df_drho(1.0, delta);
            BranchPoint {
                delta,
                rate_solid,
                solid: Stability::from_rate(rate_solid),
                rho_minus: r.minus,
                rate_minus: r.minus.map(|x| model.df_drho(x, delta)),
                rho_plus: r.plus,
                rate_plus: r.plus.map(|x| model.df_drho(x, delta)),
            }
        })
        .collect()
}

/// Linear relaxation rates λ = |∂F/∂ρ| at the stable roots (relaxation time 1/λ).
#[derive(Clone, Debug, Serialize)]
pub struct RelaxationRates {
    /// Normalized shear stress δ.
    pub delta: f64,
    /// λ at ρ = 1 if it is stable there.
    pub solid: Option<f64>,
    /// ρ− and λ there if the fluid branch exists (it is always stable).
    pub fluid: Option<(f64, f64)>,
}

/// λ = |∂F/∂ρ| at each stable homogeneous root (beyond the Letter; compare with the MD OP relaxation time).
pub fn relaxation_rates(model: &ModelParams, delta: f64) -> RelaxationRates {
    let ls = model.df_drho(1.0, delta);
    let r = model.roots(delta);
    RelaxationRates {
        delta,
        solid: (ls < 0.0).then_some(-ls),
        fluid: r.minus.map(|x| (x, model.df_drho(x, delta).abs())),
    }
}

/// The thresholds of the homogeneous bifurcation diagram, closed form and numerical.
#[derive(Clone, Debug, Serialize)]
pub struct Thresholds {
    /// δ below which no fluid branch exists (= δ*), closed form.
    pub delta_fluid_closed: f64,
    /// Same, numerically: root in δ of min_ρ G(ρ, δ) (Brent minimum inside Brent root).
    pub delta_fluid_numeric: f64,
    /// δ above which ρ = 1 is unstable, closed form (None if ρ* ≤ 1/2: never).
    pub delta_solid_closed: Option<f64>,
    /// Same, numerically: root in δ of ∂_ρF(1, δ) after a bracketing scan.
    pub delta_solid_numeric: Option<f64>,
    /// Maxwell point δ_M, closed form.
    pub delta_maxwell_closed: f64,
    /// Maxwell point, numerically: root of ∫_{ρ−}^{1} F dρ (Simpson, exact for the cubic).
    pub delta_maxwell_numeric: f64,
    /// ρ− at δ_solid: where the up-jump lands quasi-statically.
    pub rho_minus_at_solid: Option<f64>,
}

/// Closed-form δ_fluid = δ* (s(δ) = 1).
pub fn delta_fluid_closed(m: &ModelParams) -> f64 {
    m.delta_star
}

/// Closed-form δ_solid = sqrt(δ*² + ln[ρ*²/(2ρ*−1)]/A), None if ρ* ≤ 1/2.
pub fn delta_solid_closed(m: &ModelParams) -> Option<f64> {
    let rs = m.rho_star;
    (2.0 * rs - 1.0 > 0.0)
        .then(|| (m.delta_star.powi(2) + (rs * rs / (2.0 * rs - 1.0)).ln() / m.big_a).sqrt())
}

/// Closed-form Maxwell point δ_M = sqrt(δ*² − ln[1 − ((1−ρ*)/(3ρ*))²]/A).
pub fn delta_maxwell_closed(m: &ModelParams) -> f64 {
    let k = (1.0 - m.rho_star) / (3.0 * m.rho_star);
    (m.delta_star.powi(2) - (1.0 - k * k).ln() / m.big_a).sqrt()
}

/// Bracket a sign change of `f` on `[lo, lo + step·k]`, k doubling, up to `hi_max`.
fn bracket_up<F: FnMut(f64) -> f64>(
    mut f: F,
    lo: f64,
    step: f64,
    hi_max: f64,
) -> Option<(f64, f64)> {
    let f0 = f(lo);
    let mut a = lo;
    let mut h = step;
    while a < hi_max {
        let b = (a + h).min(hi_max);
        if f(b).signum() != f0.signum() {
            return Some((a, b));
        }
        a = b;
        h *= 1.5;
    }
    None
}

/// The thresholds of the homogeneous layer, each in closed form and by numerical root finding.
pub fn thresholds(m: &ModelParams) -> TheoryResult<Thresholds> {
    m.validate()?;
    // δ_fluid numerically: the fluid roots exist iff min_ρ G(ρ, δ) ≤ 0.
    let min_g = |delta: f64| -> f64 {
        brent_min(|r| m.g(r, delta), 0.0, 1.0, 1e-11, 200)
            .map(|(_, v)| v)
            .unwrap_or(f64::NAN)
    };
    let (a, b) = bracket_up(min_g, 0.0, 0.01, 10.0).ok_or(TheoryError::NoBracket("δ_fluid"))?;
    let delta_fluid_numeric = brent_root(min_g, a, b, 1e-15, 200)?;
    // δ_solid numerically: the growth rate of ρ = 1 changes sign, searched up
    // to twice the closed form's value where there is one (which can lie
    // beyond 10 for small A), and up to 10 otherwise; no sign change there
    // while the closed form has one is an error, not "never unstable"
    let rate1 = |delta: f64| m.df_drho(1.0, delta);
    let closed = delta_solid_closed(m);
    let hi = closed.map_or(10.0, |c| (2.0 * c).max(10.0));
    let delta_solid_numeric = match (bracket_up(rate1, 0.0, 0.01, hi), closed) {
        (Some((a, b)), _) => Some(brent_root(rate1, a, b, 1e-15, 200)?),
        (None, Some(_)) => return Err(TheoryError::NoBracket("δ_solid")),
        (None, None) => None,
    };
    // Maxwell point numerically.
    let area = |delta: f64| -> f64 {
        let lo = m.roots(delta).minus.unwrap_or(m.rho_star);
        let mid = 0.5 * (lo + 1.0);
        (1.0 - lo) / 6.0 * (m.f(lo, delta) + 4.0 * m.f(mid, delta) + m.f(1.0, delta))
    };
    let dl = delta_fluid_numeric;
    let (a, b) = bracket_up(area, dl, 1e-4, 10.0).ok_or(TheoryError::NoBracket("δ_Maxwell"))?;
    let delta_maxwell_numeric = brent_root(area, a, b, 1e-15, 200)?;
    let delta_solid_closed = closed;
    Ok(Thresholds {
        delta_fluid_closed: delta_fluid_closed(m),
        delta_fluid_numeric,
        delta_solid_closed,
        delta_solid_numeric,
        delta_maxwell_closed: delta_maxwell_closed(m),
        delta_maxwell_numeric,
        rho_minus_at_solid: delta_solid_closed.and_then(|d| m.roots(d).minus),
    })
}

/// Which fluctuation model keeps the ramp off the exact fixed point ρ = 1.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum FluctuationKind {
    /// Deterministic floor: ρ ≤ 1 − ε.
    Floor,
    /// Additive noise of amplitude `amplitude`, reflected at 0 and 1.
    Noise,
}

/// Fluctuation model parameters (module doc).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct FluctuationParams {
    /// `floor` or `noise`.
    pub kind: FluctuationKind,
    /// Floor ε of the `floor` model (ρ ≤ 1 − ε).
    pub eps: f64,
    /// Noise amplitude a of `dρ = F dt + a dW`.
    pub amplitude: f64,
    /// RNG seed of the `noise` model.
    pub seed: u64,
}

impl Default for FluctuationParams {
    fn default() -> Self {
        Self {
            kind: FluctuationKind::Floor,
            eps: 1e-3,
            amplitude: 1e-2,
            seed: 1,
        }
    }
}

/// Steps one ramp may take at least ([`RampParams::validate`]).
const MAX_RAMP_STEPS: f64 = 1e8;
/// Samples one ramp may record.
const MAX_RAMP_SAMPLES: f64 = 1e7;
/// Seeds of one noise row of the sensitivity table.
const MAX_NOISE_SEEDS: usize = 10_000;

/// Parameters of the quasi-static ramp δ(t) up and down, and of its sensitivity table.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RampParams {
    /// Start and end of the ramp in δ.
    pub delta_min: f64,
    /// Turning point of the ramp in δ.
    pub delta_max: f64,
    /// Ramp rate |dδ/dt| (default 5e-4: δ steps of 0.01 held 20 time units, as the MD ramp).
    pub rate: f64,
    /// Largest time step (also limited to 0.5/|∂_ρF|).
    pub dt_max: f64,
    /// Sampling interval in δ of the recorded trajectory.
    pub record_step: f64,
    /// Fluctuation model.
    pub fluctuation: FluctuationParams,
    /// Floors ε of the sensitivity table.
    pub sensitivity_eps: Vec<f64>,
    /// Ramp rates of the sensitivity table.
    pub sensitivity_rates: Vec<f64>,
    /// Noise amplitudes of the sensitivity table.
    pub sensitivity_noise: Vec<f64>,
    /// Seeds per noise row of the sensitivity table.
    pub noise_seeds: usize,
}

impl Default for RampParams {
    fn default() -> Self {
        Self {
            delta_min: 0.1,
            delta_max: 0.5,
            rate: 5e-4,
            dt_max: 0.05,
            record_step: 0.0025,
            fluctuation: FluctuationParams::default(),
            sensitivity_eps: vec![1e-2, 1e-3, 1e-4, 1e-6],
            sensitivity_rates: vec![5e-3, 5e-4, 5e-5],
            sensitivity_noise: vec![1e-3, 1e-2, 3e-2],
            noise_seeds: 8,
        }
    }
}

impl RampParams {
    /// Check ranges.
    pub fn validate(&self) -> TheoryResult<()> {
        let bad = |name: &'static str, value: f64, reason: &'static str| {
            Err(TheoryError::InvalidParam {
                name,
                value,
                reason,
            })
        };
        if !(self.delta_min >= 0.0 && self.delta_min < self.delta_max && self.delta_max.is_finite())
        {
            return bad(
                "ramp.delta_min",
                self.delta_min,
                "need 0 ≤ delta_min < delta_max",
            );
        }
        if !(self.dt_max > 0.0 && self.dt_max.is_finite()) {
            return bad("ramp.dt_max", self.dt_max, "must be > 0");
        }
        if self.record_step.is_nan() || self.record_step <= 0.0 {
            return bad("ramp.record_step", self.record_step, "must be > 0");
        }
        // a ramp takes at least 2 (δmax − δmin)/(rate dt_max) steps and records
        // 2 (δmax − δmin)/record_step samples: bounded, so that a mistyped value
        // is refused at once instead of running for hours (the defaults:
        // 32,000 steps, the slowest sensitivity row 320,000; 320 samples)
        let span = 2.0 * (self.delta_max - self.delta_min);
        let rates = std::iter::once(("ramp.rate", self.rate)).chain(
            self.sensitivity_rates
                .iter()
                .map(|&r| ("ramp.sensitivity_rates", r)),
        );
        for (name, rate) in rates {
            if !(rate > 0.0 && rate.is_finite()) {
                return bad(name, rate, "must be > 0");
            }
            if span / (rate * self.dt_max) > MAX_RAMP_STEPS {
                return bad(
                    name,
                    rate,
                    "the ramp would take more than 1e8 steps of dt_max: raise the rate or dt_max",
                );
            }
        }
        if span / self.record_step > MAX_RAMP_SAMPLES {
            return bad(
                "ramp.record_step",
                self.record_step,
                "the ramp would record more than 1e7 samples: raise record_step",
            );
        }
        if self.noise_seeds > MAX_NOISE_SEEDS {
            return bad(
                "ramp.noise_seeds",
                self.noise_seeds as f64,
                "at most 10,000 seeds per noise row",
            );
        }
        let f = &self.fluctuation;
        if !(f.eps >= 0.0 && f.eps < 0.5) {
            return bad("ramp.fluctuation.eps", f.eps, "must lie in [0, 0.5)");
        }
        if !(f.amplitude >= 0.0 && f.amplitude.is_finite()) {
            return bad("ramp.fluctuation.amplitude", f.amplitude, "must be ≥ 0");
        }
        Ok(())
    }
}

/// One recorded point of the ramp trajectory.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct RampSample {
    /// δ at this point.
    pub delta: f64,
    /// ρ at this point.
    pub rho: f64,
    /// True on the way up.
    pub up: bool,
}

/// Result of one up-and-down ramp.
#[derive(Clone, Debug, Serialize)]
pub struct RampResult {
    /// Recorded trajectory.
    pub samples: Vec<RampSample>,
    /// δ where ρ fell below the mark on the way up (None: stayed solid).
    pub delta_up: Option<f64>,
    /// δ where ρ rose above the mark on the way down (None: stayed fluid).
    pub delta_down: Option<f64>,
    /// The mark (1 + ρ*)/2.
    pub mark: f64,
    /// Number of time steps taken.
    pub steps: usize,
}

/// Integrate `dρ/dt = F(ρ, δ(t))` along δ up from delta_min to delta_max and back (module doc for the model).
pub fn ramp(m: &ModelParams, p: &RampParams) -> TheoryResult<RampResult> {
    m.validate()?;
    p.validate()?;
    let fl = &p.fluctuation;
    let mark = 0.5 * (1.0 + m.rho_star);
    let ceiling = match fl.kind {
        FluctuationKind::Floor => 1.0 - fl.eps,
        FluctuationKind::Noise => 1.0,
    };
    let mut rng = Rng::new(fl.seed);
    let sc = Schedule {
        p,
        t_half: (p.delta_max - p.delta_min) / p.rate,
    };
    let mut rho = ceiling;
    let mut t = 0.0;
    let mut steps = 0usize;
    let mut samples = Vec::new();
    let mut next_rec = 0.0;
    let mut jumps = Jumps {
        mark,
        up: None,
        down: None,
    };
    let rec_dt = p.record_step / p.rate;
    let t_end = 2.0 * sc.t_half;
    while t < t_end {
        let d0 = sc.delta_at(t);
        if t >= next_rec {
            samples.push(RampSample {
                delta: d0,
                rho,
                up: t <= sc.t_half,
            });
            next_rec += rec_dt;
        }
        let lam = m.df_drho(rho, d0).abs();
        let mut dt = p.dt_max.min(0.5 / (lam + 1e-12));
        // do not step over the turning point
        if t < sc.t_half && t + dt > sc.t_half {
            dt = sc.t_half - t;
        }
        dt = dt.min(t_end - t).max(1e-12);
        let rho_old = rho;
        rho = match fl.kind {
            FluctuationKind::Floor => sc.rk4(m, rho, t, dt).min(ceiling),
            FluctuationKind::Noise => noisy_step(
                m.f(rho, d0),
                rho,
                dt,
                fl.amplitude * dt.sqrt() * rng.normal(),
            ),
        };
        if !rho.is_finite() {
            return Err(TheoryError::NonFinite("homogeneous ramp"));
        }
        let t_new = t + dt;
        jumps.observe(
            t_new <= sc.t_half + 1e-12,
            (rho_old, rho),
            (d0, sc.delta_at(t_new)),
        );
        t = t_new;
        steps += 1;
    }
    samples.push(RampSample {
        delta: sc.delta_at(t_end),
        rho,
        up: false,
    });
    Ok(RampResult {
        samples,
        delta_up: jumps.up,
        delta_down: jumps.down,
        mark,
        steps,
    })
}

/// The ramp's δ(t): up at `rate` from δ_min for `t_half`, then down.
struct Schedule<'a> {
    p: &'a RampParams,
    t_half: f64,
}

impl Schedule<'_> {
    fn delta_at(&self, t: f64) -> f64 {
        let p = self.p;
        if t <= self.t_half {
            p.delta_min + p.rate * t
        } else {
            p.delta_max - p.rate * (t - self.t_half)
        }
    }

    /// One classical Runge–Kutta step of dρ/dt = F(ρ, δ(t)) from (t, ρ).
    fn rk4(&self, m: &ModelParams, rho: f64, t: f64, dt: f64) -> f64 {
        let d0 = self.delta_at(t);
        let dm = self.delta_at(t + 0.5 * dt);
        let d1 = self.delta_at(t + dt);
        let k1 = m.f(rho, d0);
        let k2 = m.f(rho + 0.5 * dt * k1, dm);
        let k3 = m.f(rho + 0.5 * dt * k2, dm);
        let k4 = m.f(rho + dt * k3, d1);
        rho + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    }
}

/// One Euler–Maruyama step of drift `f` and kick `noise`, reflected into
/// [0, 1].
fn noisy_step(f: f64, rho: f64, dt: f64, noise: f64) -> f64 {
    // ρ += F dt + noise, as one increment
    let mut rho = rho + (f * dt + noise);
    if rho > 1.0 {
        rho = 2.0 - rho;
    }
    if rho < 0.0 {
        rho = -rho;
    }
    rho.clamp(0.0, 1.0)
}

/// The ramp's jumps: the δ where ρ first falls through `mark` on the way
/// up, and then first rises through it on the way down (linear in δ
/// within the step).
struct Jumps {
    mark: f64,
    up: Option<f64>,
    down: Option<f64>,
}

impl Jumps {
    /// A step from ρ `r.0` to `r.1` while δ went from `d.0` to `d.1`.
    fn observe(&mut self, up: bool, (rho_old, rho): (f64, f64), (d0, d1): (f64, f64)) {
        let mark = self.mark;
        if up && self.up.is_none() && rho_old >= mark && rho < mark {
            let w = (rho_old - mark) / (rho_old - rho);
            self.up = Some(d0 + w * (d1 - d0));
        }
        if !up && self.up.is_some() && self.down.is_none() && rho_old <= mark && rho > mark {
            let w = (mark - rho_old) / (rho - rho_old);
            self.down = Some(d0 + w * (d1 - d0));
        }
    }
}

/// One row of the jump-point sensitivity table.
#[derive(Clone, Debug, Serialize)]
pub struct SensitivityRow {
    /// `floor` or `noise`.
    pub kind: FluctuationKind,
    /// ε (floor) or noise amplitude.
    pub level: f64,
    /// Ramp rate.
    pub rate: f64,
    /// Up-jump δ (mean over seeds for noise; None if no jump in any run).
    pub delta_up: Option<f64>,
    /// Standard deviation of the up-jump over seeds (0 for floor).
    pub delta_up_std: f64,
    /// Down-jump δ (mean over seeds for noise).
    pub delta_down: Option<f64>,
    /// Standard deviation of the down-jump over seeds.
    pub delta_down_std: f64,
    /// Leading-order floor prediction δ_solid + sqrt(2 r ln(u_m/ε)/κ) (floor rows only).
    pub delta_up_predicted: Option<f64>,
    /// Leading-order prediction δ* − Ω (ab)^(−1/3) r^(2/3) of the down-jump.
    pub delta_down_predicted: f64,
    /// Runs that jumped up / total runs.
    pub jumped: (usize, usize),
}

/// Leading-order delayed up-jump for the floor model (module doc).
pub fn predicted_up_floor(m: &ModelParams, eps: f64, rate: f64) -> Option<f64> {
    let d1 = delta_solid_closed(m)?;
    let um = 1.0 - 0.5 * (1.0 + m.rho_star);
    if eps <= 0.0 || eps >= um {
        return None;
    }
    // κ = −∂_δ G(1, δ) at δ_solid = 2Aδ ρ*² s(δ).
    let kappa = 2.0 * m.big_a * d1 * m.rho_star.powi(2) * m.s(d1);
    Some(d1 + (2.0 * rate * (um / eps).ln() / kappa).sqrt())
}

/// Leading-order delayed down-jump through the saddle-node at δ* (module doc).
pub fn predicted_down(m: &ModelParams, rate: f64) -> f64 {
    const OMEGA: f64 = 2.338_107_410_459_767;
    let a = 1.0 - m.rho_star;
    let b = 2.0 * m.big_a * m.delta_star * m.rho_star.powi(2) * (1.0 - m.rho_star);
    m.delta_star - OMEGA * (a * b).powf(-1.0 / 3.0) * rate.powf(2.0 / 3.0)
}

fn mean_std(v: &[f64]) -> (Option<f64>, f64) {
    if v.is_empty() {
        return (None, 0.0);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (Some(mean), var.sqrt())
}

/// Jump points vs floor ε × ramp rate and vs noise amplitude × ramp rate (the sensitivity table).
pub fn ramp_sensitivity(m: &ModelParams, p: &RampParams) -> TheoryResult<Vec<SensitivityRow>> {
    let mut rows = Vec::new();
    for &rate in &p.sensitivity_rates {
        for &eps in &p.sensitivity_eps {
            let mut q = p.clone();
            q.rate = rate;
            q.fluctuation.kind = FluctuationKind::Floor;
            q.fluctuation.eps = eps;
            let r = ramp(m, &q)?;
            rows.push(SensitivityRow {
                kind: FluctuationKind::Floor,
                level: eps,
                rate,
                delta_up: r.delta_up,
                delta_up_std: 0.0,
                delta_down: r.delta_down,
                delta_down_std: 0.0,
                delta_up_predicted: predicted_up_floor(m, eps, rate),
                delta_down_predicted: predicted_down(m, rate),
                jumped: (usize::from(r.delta_up.is_some()), 1),
            });
        }
        for &amp in &p.sensitivity_noise {
            let (mut ups, mut downs) = (Vec::new(), Vec::new());
            for k in 0..p.noise_seeds.max(1) {
                let mut q = p.clone();
                q.rate = rate;
                q.fluctuation.kind = FluctuationKind::Noise;
                q.fluctuation.amplitude = amp;
                q.fluctuation.seed = p.fluctuation.seed.wrapping_add(k as u64 * 7919);
                let r = ramp(m, &q)?;
                if let Some(u) = r.delta_up {
                    ups.push(u);
                }
                if let Some(d) = r.delta_down {
                    downs.push(d);
                }
            }
            let (mu, su) = mean_std(&ups);
            let (md, sd) = mean_std(&downs);
            rows.push(SensitivityRow {
                kind: FluctuationKind::Noise,
                level: amp,
                rate,
                delta_up: mu,
                delta_up_std: su,
                delta_down: md,
                delta_down_std: sd,
                delta_up_predicted: None,
                delta_down_predicted: predicted_down(m, rate),
                jumped: (ups.len(), p.noise_seeds.max(1)),
            });
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_closed_form_vs_numeric() {
        for m in [
            ModelParams::default(),
            ModelParams {
                big_a: 100.0,
                ..Default::default()
            },
            ModelParams {
                rho_star: 0.7,
                delta_star: 0.2,
                big_a: 10.0,
                ..Default::default()
            },
        ] {
            let t = thresholds(&m).unwrap();
            assert!(
                (t.delta_fluid_closed - t.delta_fluid_numeric).abs() < 1e-10,
                "{t:?}"
            );
            let (c, n) = (
                t.delta_solid_closed.unwrap(),
                t.delta_solid_numeric.unwrap(),
            );
            assert!((c - n).abs() < 1e-10, "{c} {n}");
            assert!(
                (t.delta_maxwell_closed - t.delta_maxwell_numeric).abs() < 1e-10,
                "{t:?}"
            );
            assert!(t.delta_fluid_closed < t.delta_maxwell_closed && t.delta_maxwell_closed < c);
        }
        let t = thresholds(&ModelParams::default()).unwrap();
        // ρ* = 0.6: s1 = 5/9, ρ−(δ1) = 0.2
        assert!(
            (t.delta_solid_closed.unwrap() - (0.0676f64 + (1.8f64).ln() / 25.0).sqrt()).abs()
                < 1e-15
        );
        assert!((t.rho_minus_at_solid.unwrap() - 0.2).abs() < 1e-12);
        // ρ* ≤ 1/2: the solid never loses stability.
        let m = ModelParams {
            rho_star: 0.45,
            ..Default::default()
        };
        let t = thresholds(&m).unwrap();
        assert!(t.delta_solid_closed.is_none() && t.delta_solid_numeric.is_none());
    }

    #[test]
    fn sign_choice_reproduces_md_stability() {
        let m = ModelParams::default();
        let b = branches(&m, &[0.2, 0.28, 0.35]);
        // below δ*: only the solid, stable
        assert_eq!(b[0].solid, Stability::Stable);
        assert!(b[0].rho_minus.is_none());
        // bistable window: solid and ρ− stable, ρ+ unstable
        assert_eq!(b[1].solid, Stability::Stable);
        assert!(b[1].rate_minus.unwrap() < 0.0 && b[1].rate_plus.unwrap() > 0.0);
        // above δ1: solid unstable, ρ− stable
        assert_eq!(b[2].solid, Stability::Unstable);
        assert!(b[2].rate_minus.unwrap() < 0.0);
        // at the thresholds: marginal
        let t = thresholds(&m).unwrap();
        let bt = branches(&m, &[t.delta_solid_closed.unwrap(), m.delta_star]);
        assert_eq!(bt[0].solid, Stability::Marginal);
        assert!(bt[1].rate_minus.unwrap().abs() < 1e-12);
        let rr = relaxation_rates(&m, 0.28);
        assert!(rr.solid.unwrap() > 0.0 && rr.fluid.unwrap().1 > 0.0);
    }

    /// The relaxation rates against their closed forms (model.rs's module
    /// doc): on the fluid branch λ = 2ρ*(1 − ρ−)√(1 − s), on the solid
    /// λ = G(1) = (1 − ρ*)² − ρ*²(1 − s) where that is positive, with
    /// s = exp[−A(δ² − δ*²)] and ρ− = ρ*(1 − √(1 − s)).
    #[test]
    fn relaxation_rates_have_their_closed_forms() {
        let m = ModelParams::default();
        let (rs, a, ds) = (m.rho_star, m.big_a, m.delta_star);
        for delta in [0.27, 0.29, 0.31, 0.36] {
            let s = (-a * (delta * delta - ds * ds)).exp();
            let root = (1.0 - s).sqrt();
            let minus = rs * (1.0 - root);
            let g1 = (1.0 - rs).powi(2) - rs * rs * (1.0 - s);
            let rr = relaxation_rates(&m, delta);
            let (x, lf) = rr.fluid.expect("the fluid branch exists above δ*");
            assert!((x - minus).abs() < 1e-14, "ρ− at {delta}");
            let want = 2.0 * rs * (1.0 - minus) * root;
            assert!(
                (lf - want).abs() < 1e-13 * want.max(1.0),
                "λ fluid at {delta}: {lf} vs {want}"
            );
            match rr.solid {
                Some(ls) => assert!(g1 > 0.0 && (ls - g1).abs() < 1e-13, "λ solid at {delta}"),
                None => assert!(g1 <= 0.0, "the solid is stable at {delta}: G(1) = {g1}"),
            }
        }
        // below δ* there is no fluid branch, and the solid relaxes at G(1)
        let rr = relaxation_rates(&m, 0.2);
        assert!(rr.fluid.is_none() && rr.solid.is_some_and(|l| l > 0.0));
    }

    /// δ_solid beyond the old search limit of 10 (small A: ρ* = 0.51, A = 0.02
    /// gives 11.3 in closed form) is found numerically too.
    #[test]
    fn delta_solid_beyond_ten_is_found() {
        let m = ModelParams {
            rho_star: 0.51,
            big_a: 0.02,
            ..Default::default()
        };
        let t = thresholds(&m).unwrap();
        let (c, n) = (
            t.delta_solid_closed.unwrap(),
            t.delta_solid_numeric.unwrap(),
        );
        assert!(c > 10.0 && (c - n).abs() < 1e-9 * c, "{c} vs {n}");
    }

    /// A ramp that would run for hours is refused at once, naming the field.
    #[test]
    fn ramps_beyond_the_step_sample_and_seed_limits_are_refused() {
        type Edit = fn(&mut RampParams);
        let cases: [(&str, Edit); 4] = [
            ("ramp.rate", |p| p.rate = 1e-9),
            ("ramp.sensitivity_rates", |p| {
                p.sensitivity_rates = vec![5e-4, 1e-10]
            }),
            ("ramp.record_step", |p| p.record_step = 1e-9),
            ("ramp.noise_seeds", |p| p.noise_seeds = 1_000_000),
        ];
        for (field, edit) in cases {
            let mut p = RampParams::default();
            edit(&mut p);
            match p.validate() {
                Err(TheoryError::InvalidParam { name, .. }) => assert_eq!(name, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        assert!(RampParams::default().validate().is_ok());
    }

    #[test]
    fn ramp_hysteresis_and_predictions() {
        let m = ModelParams::default();
        let p = RampParams::default();
        let r = ramp(&m, &p).unwrap();
        let t = thresholds(&m).unwrap();
        let (up, down) = (r.delta_up.unwrap(), r.delta_down.unwrap());
        assert!(up > t.delta_solid_closed.unwrap() && up < 0.40, "{up}");
        assert!(down < m.delta_star && down > 0.2, "{down}");
        let pu = predicted_up_floor(&m, p.fluctuation.eps, p.rate).unwrap();
        assert!((up - pu).abs() < 0.01, "up {up} predicted {pu}");
        let pd = predicted_down(&m, p.rate);
        assert!((down - pd).abs() < 0.005, "down {down} predicted {pd}");
        // ε = 0: exact fixed point, never leaves the solid.
        let mut q = p.clone();
        q.fluctuation.eps = 0.0;
        assert!(ramp(&m, &q).unwrap().delta_up.is_none());
        // noise: jumps, and no NaN
        q.fluctuation.kind = FluctuationKind::Noise;
        q.fluctuation.amplitude = 0.01;
        let r = ramp(&m, &q).unwrap();
        assert!(r.delta_up.is_some() && r.delta_down.is_some());
    }
}
