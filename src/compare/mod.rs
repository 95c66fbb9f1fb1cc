//! Agreement between engines: trajectories (deterministic tier) and
//! ensembles of measured means (statistical tier).

pub mod analysis;
pub mod convergence;
pub mod ensemble;
pub mod error_time;
pub mod golden;
pub mod layer_run;
pub mod outcome;
pub mod prepared;
pub mod quantity;
pub mod relax;
pub mod roundoff;
pub mod suite;
pub mod trajectory;
pub mod validation;
