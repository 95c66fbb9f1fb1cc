//! One measured thick-layer run against the continuum theory: the theory's
//! layer built from the run's measured height and area fraction, the run's
//! last-stop profiles in the theory's frame, D fitted with unit weights, the
//! RMS residuals at a D and the theory's profile. The validation report's
//! transient layer section, its μ_f-law comparison and its plots read these;
//! the calibrated prediction (every seed, residuals weighted by their
//! errors) is `calibrate::layer` (docs/calibration.md §4).
//!
//! Owns the rule that maps a measured layer onto the theory's (unit-mass
//! grains of mean diameter 1: ν_m = 4ν/π), which `calibrate::layer` shares.
//! Reads no files and formats no text.

use crate::scene::Scene;
use crate::theory::fit::{fit_d, Drive, FitOptions, ProfileData};
use crate::theory::layer::{Layer, LayerParams};
use crate::theory::model::ModelParams;
use crate::theory::numeric::interp_linear;

use super::suite::RunRecord;

/// What a layer scene imposes: the plate pressure, the top plate's speed and
/// the box width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerCase {
    /// P_ext (`measure::pipeline::normal_load`; NaN when the scene has none).
    pub p_ext: f64,
    /// Prescribed x-velocity of the velocity-driven plate.
    pub v: f64,
    /// Box width.
    pub lx: f64,
}

impl LayerCase {
    /// The case of a scene.
    pub fn of(scene: &Scene) -> Self {
        LayerCase {
            // NaN without a normal load: the theory's layer refuses it
            p_ext: crate::measure::pipeline::normal_load(scene).unwrap_or(f64::NAN),
            v: scene.plate_velocity(),
            lx: scene.domain.lx,
        }
    }
}

/// The theory's layer of height `height` at measured area fraction `nu`.
pub fn theory_layer(
    model: &ModelParams,
    height: f64,
    nu: f64,
    p_ext: f64,
    lx: f64,
    d: f64,
) -> Option<Layer> {
    let geom = LayerParams {
        height,
        nu_m: nu * 4.0 / std::f64::consts::PI,
        lx,
        ..LayerParams::default()
    };
    Layer::new(model.clone(), geom, p_ext, d).ok()
}

/// The layer of a run's last stop.
fn run_layer(model: &ModelParams, r: &RunRecord, case: LayerCase, d: f64) -> Option<Layer> {
    let stop = r.stops.last()?;
    let (height, nu) = (stop.result.height.mean, stop.result.nu.mean);
    theory_layer(model, height, nu, case.p_ext, case.lx, d)
}

/// A run's last-stop profiles in the theory's frame (y from the bottom
/// plate's centre line; bins with a non-finite ρ or Vx left out), with the
/// layer height and area fraction.
pub fn profile_data(r: &RunRecord) -> Option<(ProfileData, f64, f64)> {
    let stop = r.stops.last()?;
    let profile = &stop.result.profile;
    let height = stop.result.height.mean;
    let nu = stop.result.nu.mean;
    let y0 = profile.first().map(|b| b.y)? - 0.5 * height / profile.len() as f64;
    let mut data = ProfileData::default();
    for b in profile {
        if b.rho.mean.is_finite() && b.vx.mean.is_finite() {
            data.y_rho.push(b.y - y0);
            data.rho.push(b.rho.mean);
            data.y_vx.push(b.y - y0);
            data.vx.push(b.vx.mean);
        }
    }
    Some((data, height, nu))
}

/// D fitted to a run's profiles with unit weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnitDFit {
    /// D at the minimum.
    pub d: f64,
    /// Its Gauss–Newton error.
    pub err: f64,
    /// Mean square residual at the minimum (unit weights: not a χ²).
    pub mean_square: f64,
}

/// D fitted to a run's profiles with `model` (start D = 5, the Letter's
/// case (a)); `None` when the layer or the fit fails.
pub fn fit_d_unit(model: &ModelParams, r: &RunRecord, case: LayerCase) -> Option<UnitDFit> {
    let (data, height, nu) = profile_data(r)?;
    let layer = theory_layer(model, height, nu, case.p_ext, case.lx, 5.0)?;
    let f = fit_d(
        &layer,
        Drive::Velocity(case.v),
        &data,
        &FitOptions::default(),
    )
    .ok()?;
    Some(UnitDFit {
        d: f.d,
        err: f.sigma_gn,
        mean_square: f.reduced_chi2,
    })
}

/// RMS residuals (ρ, Vx) of `model` at diffusion `d` against a run.
pub fn rms(model: &ModelParams, r: &RunRecord, case: LayerCase, d: f64) -> Option<(f64, f64)> {
    let (data, height, nu) = profile_data(r)?;
    let layer = theory_layer(model, height, nu, case.p_ext, case.lx, d)?;
    let sol = layer.solve_velocity(case.v).ok()?;
    let rms = |ys: &[f64], vs: &[f64], model: &[f64]| {
        let n = ys.len().max(1) as f64;
        (ys.iter()
            .zip(vs)
            .map(|(&y, &m)| (interp_linear(&sol.y, model, y) - m).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    Some((
        rms(&data.y_rho, &data.rho, &sol.rho),
        rms(&data.y_vx, &data.vx, &sol.vx),
    ))
}

/// The theory's profile (y, ρ, Vx) for a run's layer at diffusion `d`.
pub fn theory_profile(
    model: &ModelParams,
    r: &RunRecord,
    case: LayerCase,
    d: f64,
) -> Option<Vec<(f64, f64, f64)>> {
    let sol = run_layer(model, r, case, d)?.solve_velocity(case.v).ok()?;
    Some(
        sol.y
            .iter()
            .zip(&sol.rho)
            .zip(&sol.vx)
            .map(|((y, r), v)| (*y, *r, *v))
            .collect(),
    )
}
