//! # granflow
//!
//! A validation harness for dense granular shear flow (Volfson, Tsimring &
//! Aranson, "MD simulations and continuum theory of partially fluidized shear
//! granular flows"): a native 2D soft-disc DEM equivalent to LAMMPS
//! `pair_style gran/hooke/history`, reference decks for LAMMPS/LIGGGHTS,
//! one measurement pipeline for either engine's dumps, and the continuum
//! order-parameter theory.
//!
//! Codemap:
//! - [`math`]: the one place where the dimension lives.
//! - [`scene`]: TOML scene files → validated [`scene::Scene`].
//! - [`engine`]: the native DEM (state, neighbour grid, contact law, integrator, plates).
//! - [`dump`]: LAMMPS-format dump writer (and reader).
//! - [`run`]: executes a scene's protocol and writes a run directory.
//! - [`monitor`]: per-step instability detection of a native run.
//! - [`checkpoint`]: checkpoints and restart of a native run.
//! - [`measure`]: order parameter, stress split, strain rate, error bars.
//! - [`fit`]: the fitting core (least squares that report convergence, χ², dof, covariance).
//! - [`calibrate`]: the Letter's constitutive relations fitted per engine, and the thick-layer prediction.
//! - [`theory`]: the continuum order-parameter theory.
//! - [`reference`]: LAMMPS / LIGGGHTS decks from a scene, and their runners.

pub mod calibrate;
pub mod checkpoint;
pub mod compare;
pub mod dump;
pub mod engine;
pub mod error;
pub mod fit;
pub mod math;
pub mod measure;
pub mod monitor;
pub mod plot;
pub mod reference;
pub mod rng;
pub mod run;
pub mod scene;
pub mod theory;

pub use error::{Error, Result};
