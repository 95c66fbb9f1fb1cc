//! xtask's integration tests, one binary (see tests/suite/main.rs of the
//! granflow package for why).
mod cli;
mod jobs;
