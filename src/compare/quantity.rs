//! The stop quantities the comparison reads off a measured stop, by name:
//! one typed accessor per quantity instead of string paths into JSON.
//!
//! Owns the names (they appear in summary.json's `quantity` and in the
//! golden diffs, so they never change) and the rule that a still-relaxing
//! stop's quantity carries half its window drift as a systematic error.

use crate::measure::stats::{Drift, Estimate};
use crate::measure::stop::{ProfileBin, StopResult};

/// A quantity of a measured stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopQuantity {
    /// Order parameter ρ.
    Rho,
    /// Measured δ.
    Delta,
    /// Shear rate γ̇.
    GammaDot,
    /// q.
    Q,
    /// Packing fraction ν.
    Nu,
    /// q_x.
    QX,
    /// q_y.
    QY,
    /// Layer height.
    Height,
}

/// Quantities compared per stop between engines.
pub const STOP_QUANTITIES: [StopQuantity; 5] = [
    StopQuantity::Rho,
    StopQuantity::Delta,
    StopQuantity::GammaDot,
    StopQuantity::Q,
    StopQuantity::Nu,
];

impl StopQuantity {
    /// The name in records and checks.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rho => "rho",
            Self::Delta => "delta",
            Self::GammaDot => "gamma_dot",
            Self::Q => "q",
            Self::Nu => "nu",
            Self::QX => "q_x",
            Self::QY => "q_y",
            Self::Height => "height",
        }
    }

    /// Its estimate in a stop.
    pub fn of(self, r: &StopResult) -> Estimate {
        match self {
            Self::Rho => r.rho,
            Self::Delta => r.delta,
            Self::GammaDot => r.gamma_dot,
            Self::Q => r.q,
            Self::Nu => r.nu,
            Self::QX => r.q_x,
            Self::QY => r.q_y,
            Self::Height => r.height,
        }
    }

    /// The drift record that bounds the bias of this quantity, if any.
    pub fn drift(self, r: &StopResult) -> Option<&Drift> {
        match self {
            Self::Rho => Some(&r.drift_rho),
            Self::GammaDot => Some(&r.drift_gamma_dot),
            _ => None,
        }
    }

    /// [`Self::of`] with the drift of a still-relaxing stop as a systematic
    /// error (see [`with_drift`]); d the difference of the half-window means.
    pub fn with_drift(self, r: &StopResult) -> Estimate {
        let d = self
            .drift(r)
            .map_or(0.0, |d| (d.first.mean - d.second.mean).abs());
        with_drift(self.of(r), d)
    }
}

impl std::fmt::Display for StopQuantity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A profile bin's quantity compared between engines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinQuantity {
    /// ρ(y).
    Rho,
    /// Vx(y).
    Vx,
}

impl BinQuantity {
    /// The name in checks ("rho", "vx").
    pub fn name(self) -> &'static str {
        match self {
            Self::Rho => "rho",
            Self::Vx => "vx",
        }
    }

    /// Its estimate in a bin.
    pub fn of(self, b: &ProfileBin) -> Estimate {
        match self {
            Self::Rho => b.rho,
            Self::Vx => b.vx,
        }
    }

    /// The estimate with the bin's half-window drift as a systematic error.
    pub fn with_drift(self, b: &ProfileBin) -> Estimate {
        match self {
            Self::Rho => with_drift(b.rho, b.rho_drift),
            Self::Vx => with_drift(b.vx, b.vx_drift),
        }
    }
}

/// err² + (d/2)² when the drift d is finite and positive: the change of the
/// mean with averaging time bounds the bias of a stop still relaxing (short
/// holds bias, docs/physics.md §6.4).
pub fn with_drift(e: Estimate, d: f64) -> Estimate {
    if d.is_finite() && d > 0.0 {
        Estimate {
            mean: e.mean,
            err: (e.err * e.err + 0.25 * d * d).sqrt(),
        }
    } else {
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drift_adds_half_its_size_in_quadrature_and_nothing_when_absent() {
        let e = Estimate {
            mean: 1.0,
            err: 0.3,
        };
        assert_eq!(with_drift(e, 0.8).err, (0.09f64 + 0.16).sqrt());
        assert_eq!(with_drift(e, f64::NAN), e);
        assert_eq!(with_drift(e, 0.0), e);
    }

    #[test]
    fn names_are_those_of_the_records() {
        let names: Vec<&str> = STOP_QUANTITIES.iter().map(|q| q.name()).collect();
        assert_eq!(names, ["rho", "delta", "gamma_dot", "q", "nu"]);
    }
}
