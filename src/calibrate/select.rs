//! Which Couette stops feed the calibration (docs/calibration.md §2).
//!
//! Owns the selection rules and the jam bracket; fits nothing. A stop is a
//! calibration point when it lies on the fluid branch (ρ < [`FLUID_RHO`] and
//! γ̇ > [`FLOW_Z`] standard errors above zero) and passed the stationarity
//! test of the measurement (`stationary`: neither ρ nor γ̇ drifts within the
//! record window, docs/measurement.md). Both ramp directions are kept, each
//! point tagged with its direction.

use super::Run;
use crate::fit::Point;
use crate::measure::stats::Estimate;

/// ρ below which a stop is on the fluid branch (the jammed stops measure
/// ρ ≥ 0.99 on the full tier, the last flowing ones ≤ 0.6; 0.9 is the
/// jump threshold of the ramp analysis, `compare::analysis::JAMMED_RHO`).
pub const FLUID_RHO: f64 = crate::compare::analysis::JAMMED_RHO;

pub use crate::measure::fit::FLOW_Z;

/// Direction of the ramp at a stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Shear stress rising (up to and including the top stop).
    Up,
    /// Shear stress falling.
    Down,
}

/// One selected stop.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CalPoint {
    /// Engine of the run.
    pub engine: String,
    /// External pressure.
    pub p_ext: f64,
    /// Seed of the run.
    pub seed: u64,
    /// Segment of the stop.
    pub segment: usize,
    /// Ramp direction.
    pub direction: Direction,
    /// Imposed δ.
    pub delta_set: f64,
    /// Measured δ.
    pub delta: Estimate,
    /// ρ.
    pub rho: Estimate,
    /// γ̇.
    pub gamma_dot: Estimate,
    /// q, q_x, q_y.
    pub q: [Estimate; 3],
    /// −σ^f_yx (positive in the direction of shear).
    pub fluid_shear: Estimate,
}

/// Why a stop was left out (counts per run group).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Excluded {
    /// Jammed or nearly (ρ ≥ [`FLUID_RHO`]).
    pub solid: usize,
    /// On the fluid branch but γ̇ not significantly positive.
    pub creeping: usize,
    /// On the fluid branch but drifting in its window.
    pub not_stationary: usize,
}

/// The measured jam bracket of a down ramp: the last flowing and the first
/// jammed δ (δ2 lies between them; δ* of F must too).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct JamBracket {
    /// δ of the first jammed stop on the way down.
    pub jammed: f64,
    /// δ of the last flowing stop before it.
    pub flowing: f64,
}

/// Selected points and what was left out, for a set of runs.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Selection {
    /// The calibration points.
    pub points: Vec<CalPoint>,
    /// Left out, by reason.
    pub excluded: Excluded,
    /// Jam brackets of the runs' down ramps (seed, bracket).
    pub brackets: Vec<(u64, JamBracket)>,
}

impl Selection {
    /// The union of the jam brackets: [smallest jammed δ, largest flowing δ].
    pub fn bracket(&self) -> Option<(f64, f64)> {
        let lo = self.brackets.iter().map(|b| b.1.jammed).reduce(f64::min)?;
        let hi = self.brackets.iter().map(|b| b.1.flowing).reduce(f64::max)?;
        Some((lo, hi))
    }
}

fn fluid(rho: &Estimate) -> bool {
    rho.mean.is_finite() && rho.mean < FLUID_RHO
}

/// The down ramp's jam bracket of one run (protocol order of its stops).
fn jam_bracket(run: &Run) -> Option<JamBracket> {
    let top = run.stops.iter().map(|s| s.delta_set).reduce(f64::max)?;
    let first_top = run.stops.iter().position(|s| s.delta_set == top)?;
    let down = &run.stops[first_top..];
    down.windows(2).find_map(|w| {
        (fluid(&w[0].result.rho) && !fluid(&w[1].result.rho)).then_some(JamBracket {
            jammed: w[1].delta_set,
            flowing: w[0].delta_set,
        })
    })
}

/// Select the calibration points of the given ramp runs.
pub fn select(runs: &[&Run]) -> Selection {
    let mut sel = Selection::default();
    for run in runs {
        if let Some(b) = jam_bracket(run) {
            sel.brackets.push((run.seed, b));
        }
        let top = run
            .stops
            .iter()
            .map(|s| s.delta_set)
            .fold(f64::NEG_INFINITY, f64::max);
        let mut past_top = false;
        for s in &run.stops {
            let direction = if past_top {
                Direction::Down
            } else {
                Direction::Up
            };
            if s.delta_set == top {
                past_top = true;
            }
            let r = &s.result;
            if !fluid(&r.rho) {
                sel.excluded.solid += 1;
                continue;
            }
            let g = r.gamma_dot;
            if !(g.mean > FLOW_Z * g.err && g.err.is_finite()) {
                sel.excluded.creeping += 1;
                continue;
            }
            if !r.stationary {
                sel.excluded.not_stationary += 1;
                continue;
            }
            sel.points.push(CalPoint {
                engine: run.engine.clone(),
                p_ext: run.p_ext,
                seed: run.seed,
                segment: s.segment,
                direction,
                delta_set: s.delta_set,
                delta: r.delta,
                rho: r.rho,
                gamma_dot: g,
                q: [r.q, r.q_x, r.q_y],
                fluid_shear: Estimate {
                    mean: -r.sigma_fluid[3].mean,
                    err: r.sigma_fluid[3].err,
                },
            });
        }
    }
    sel
}

/// (ρ, q_k) points, k = 0 (q), 1 (q_x), 2 (q_y).
pub fn q_points(points: &[CalPoint], k: usize) -> Vec<Point> {
    points
        .iter()
        .map(|p| Point {
            x: p.rho,
            y: p.q[k],
        })
        .collect()
}

/// (γ̇, −σ^f_yx) points.
pub fn viscosity_points(points: &[CalPoint]) -> Vec<Point> {
    points
        .iter()
        .map(|p| Point {
            x: p.gamma_dot,
            y: p.fluid_shear,
        })
        .collect()
}

/// (δ, ρ) points of the fluid branch.
pub fn branch_points(points: &[CalPoint]) -> Vec<Point> {
    points
        .iter()
        .map(|p| Point {
            x: p.delta,
            y: p.rho,
        })
        .collect()
}
