//! The measurement pipeline: contact classes, order parameter, stress
//! partition, strain rate and error bars, for frames from either engine.

pub mod stats;
pub mod contacts;
pub mod frame;
pub mod snapshot;
