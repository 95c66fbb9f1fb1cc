//! The measurement pipeline: contact classes, order parameter, stress
//! partition, strain rate and error bars, for frames from either engine.

pub mod branch;
pub mod contacts;
pub mod files;
pub mod fit;
pub mod frame;
pub mod pipeline;
pub mod snapshot;
pub mod stats;
pub mod stop;
