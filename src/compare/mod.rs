//! Agreement between engines: trajectories (deterministic tier) and
//! ensembles of measured means (statistical tier).

pub mod ensemble;
pub mod trajectory;
