//! # granflow
//!
//! A validation harness for dense granular shear flow (Volfson, Tsimring &
//! Aranson, "MD simulations and continuum theory of partially fluidized shear
//! granular flows"): a native 2D soft-disc DEM equivalent to LAMMPS
//! `pair_style gran/hooke/history`, reference decks for LAMMPS/LIGGGHTS,
//! one measurement pipeline for either engine's dumps, and the continuum
//! order-parameter theory.
//!
//! Codemap (every module; ARCHITECTURE.md has a paragraph on each, and
//! docs/physics.md the physics they implement):
//! - [`math`]: the vector types and disc geometry of this 2D build.
//! - [`rng`]: SplitMix64, so that a scene and a seed always give the same packing.
//! - [`error`]: the library's [`Error`]: scene, dump and I/O failures naming file, field or line.
//! - [`scene`]: TOML scene files → validated [`scene::Scene`].
//! - [`engine`]: the native DEM (state, neighbour grid, contact law, integrator, plates).
//! - [`dump`]: LAMMPS-format dump writer and the one streaming reader.
//! - [`run`]: executes a scene's protocol and writes a run directory.
//! - [`host`]: whether other processes take the host's cores (the thread team's start).
//! - [`monitor`]: per-step instability detection of a native run.
//! - [`checkpoint`]: checkpoints and restart of a native run.
//! - [`measure`]: order parameter, stress split, strain rate, error bars.
//! - [`fit`]: the fitting core (least squares that report convergence, χ², dof, covariance).
//! - [`calibrate`]: the Letter's constitutive relations fitted per engine, and the thick-layer prediction.
//! - [`theory`]: the continuum order-parameter theory.
//! - [`reference`](mod@reference): LAMMPS / LIGGGHTS decks from a scene, their runners and output checks.
//! - [`compare`]: agreement between engines (trajectories, ensembles, golden records, outcomes).
//! - [`plot`]: PNG charts for the theory CLI and the validation report.
//! - [`table`]: typed column tables written as CSV and (feature `parquet`) Parquet.
//!
//! The binary, `src/bin/granflow.rs`, is the command line (clap).
//! `tests/suite/architecture.rs` checks that this list names every module.

pub mod calibrate;
pub mod checkpoint;
pub mod compare;
pub mod dump;
pub mod engine;
pub mod error;
pub mod fit;
pub mod host;
pub mod math;
pub mod measure;
pub mod monitor;
pub mod plot;
pub mod reference;
pub mod rng;
pub mod run;
pub mod scene;
pub mod table;
pub mod theory;

pub use error::{Error, Result};
