//! Continuum order-parameter (OP) theory of partially fluidized shear flow.
//!
//! Reproduces the continuum side of Volfson, Tsimring & Aranson, "MD
//! simulations and continuum theory of partially fluidized shear granular
//! flows" (the Letter), summarised in docs/physics.md §5. The derivations
//! and the measured numbers are in docs/theory.md.
//!
//! Codemap:
//! - [`model`]: `F(ρ,δ)` (Letter Eq. FF), `q`, `q_x`, `q_y`, `μ_f(γ̇)`, the
//!   sign of the OP equation and its derivation.
//! - [`params`]: the serde parameter file (JSON or TOML, unknown keys rejected).
//! - [`homogeneous`]: thin Couette layer: branches, stability, thresholds,
//!   quasi-static hysteresis ramp with a fluctuation model.
//! - [`layer`]: thick layer under gravity, steady 1D BVP in `y`, force- and
//!   velocity-driven plate, continuation along the fluid branch.
//! - [`convergence`]: manufactured-solution and grid-refinement studies, timing.
//! - [`transient`]: implicit BDF2 solver for `∂ρ/∂t = Dρ'' + F`.
//! - [`fit`]: least-squares fit of `D` to measured profiles, with uncertainty.
//! - [`numeric`]: tridiagonal solver, Brent root/minimum, Sturm eigenvalue
//!   bound, seeded RNG.
//! - [`cli`]: `granflow theory bifurcation|layer`.
//! - [`error`]: the error type [`TheoryError`].
//!
//! Sibling modules are referenced with `super::`. From the rest of the crate
//! the theory uses three items only: `crate::plot` (the charts of [`cli`]),
//! `crate::dump::writer::refuse_non_regular` (the output-path check that
//! every command shares, in [`cli`]) and `crate::rng::SplitMix64` (the seeded
//! fluctuations of [`numeric`]). It uses nothing of the engines, the
//! measurement, the fitting core or the calibration (the last two use the
//! theory, not the reverse).
//! `tests/suite/architecture.rs` checks this.

#![warn(missing_docs)]
// Numerical kernels index several arrays in lockstep; index loops are clearer there.
#![allow(clippy::needless_range_loop)]

pub mod cli;
pub mod convergence;
pub mod error;
pub mod fit;
pub mod homogeneous;
pub mod layer;
pub mod model;
pub mod numeric;
pub mod params;
pub mod transient;

pub use self::error::{TheoryError, TheoryResult};
pub use self::layer::{Layer, LayerSolution};
pub use self::model::ModelParams;
pub use self::params::TheoryParams;
