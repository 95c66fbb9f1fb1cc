//! Error type of the theory module.

use std::path::PathBuf;

/// Result alias used throughout [`super`].
pub type TheoryResult<T> = Result<T, TheoryError>;

/// Everything that can go wrong in the continuum solvers; no solver returns NaN instead.
#[derive(Debug, thiserror::Error)]
pub enum TheoryError {
    /// A parameter is outside its admissible range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParam {
        /// Parameter name as in the params file.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// Invalid input that is not a single scalar parameter.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// An iterative solver did not converge.
    #[error("{what} did not converge after {iterations} iterations (residual {residual:.3e})")]
    NoConvergence {
        /// Which solver.
        what: &'static str,
        /// Iterations spent.
        iterations: usize,
        /// Last residual norm.
        residual: f64,
    },
    /// A non-finite number appeared (overflow, or a NaN in the input).
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
    /// A linear system was singular to working precision.
    #[error("singular linear system in {0}")]
    Singular(&'static str),
    /// The requested solution does not exist for these parameters.
    #[error("no solution: {0}")]
    NoSolution(String),
    /// A root or minimum could not be bracketed.
    #[error("could not bracket {0}")]
    NoBracket(&'static str),
    /// Reading a params file failed.
    #[error("cannot read params file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A params file is malformed or has unknown keys (the message names the key).
    #[error("params file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// Parser message (names the unknown or malformed key).
        message: String,
    },
}
