//! Library error type: every failure at the edges (scene files, dumps, I/O)
//! names the file, the field or line, and a fix.

use std::path::PathBuf;

/// Errors raised by the library. The hot loop of the engine cannot fail; these
/// come from parsing, validation and I/O.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The scene file is not valid TOML or has unknown/mistyped keys.
    #[error("{file}: {message}")]
    SceneParse {
        /// The scene file.
        file: PathBuf,
        /// What the parser said, with line and column.
        message: String,
    },
    /// A scene field has an impossible value.
    #[error("{file}: field `{field}`: {message}")]
    SceneInvalid {
        /// The scene file.
        file: PathBuf,
        /// Dotted path of the offending field, e.g. `contact.kn`.
        field: String,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// An I/O failure on a named file.
    #[error("{file}: {source}")]
    Io {
        /// The file being read or written.
        file: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A run record (JSON of a measured run) cannot be used.
    #[error("{file}: {message}")]
    Record {
        /// The record file.
        file: PathBuf,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A checkpoint cannot be used (missing, unreadable, another scene).
    #[error("{file}: {message}")]
    Checkpoint {
        /// The checkpoint file.
        file: PathBuf,
        /// What is wrong and what to do.
        message: String,
    },
    /// A run became numerically unstable and was stopped.
    #[error("{file}: unstable at step {step}: {message}")]
    Unstable {
        /// The scene file.
        file: PathBuf,
        /// Step at which the instability was detected.
        step: u64,
        /// Which grains, what happened, the likely cause and what was kept.
        message: String,
    },
    /// A dump file is malformed or truncated.
    #[error("{file}{}: {message}", line_suffix(*.line))]
    Dump {
        /// The dump file.
        file: PathBuf,
        /// 1-based line number; 0 where there is none (a binary dump, whose
        /// messages name the byte, or the file as a whole).
        line: u64,
        /// What is wrong.
        message: String,
    },
    /// A reference engine's binary is not on PATH.
    #[error("`{binary}` not found on PATH; install it with `{install}`")]
    EngineMissing {
        /// Binary name (`lmp`, `liggghts`).
        binary: String,
        /// Command that installs it.
        install: String,
    },
    /// A reference engine run stopped with an instability error (lost atoms)
    /// or finished with output that the native monitor would have stopped
    /// on (non-finite values, grains outside the box, deep overlaps, energy
    /// growth without driving): `reference::check`.
    #[error("`{binary}` run in {dir}: unstable at step {step}: {message}")]
    ReferenceUnstable {
        /// Binary name.
        binary: String,
        /// Deck directory it ran in.
        dir: PathBuf,
        /// Step of the first problem found (see the message for lost atoms).
        step: u64,
        /// Which grains, what was found where, the likely cause.
        message: String,
    },
    /// A reference engine run failed.
    #[error("`{binary}` failed in {dir} ({status}): {error_line}{}", if context.is_empty() { String::new() } else { format!("\n{context}") })]
    EngineFailed {
        /// Binary name.
        binary: String,
        /// Deck directory it ran in.
        dir: PathBuf,
        /// Exit status.
        status: String,
        /// The engine's own `ERROR` line.
        error_line: String,
        /// Last lines of output when no `ERROR` line was printed.
        context: String,
    },
}

/// Library result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Wrap an I/O error with the file it concerns.
    pub fn io(file: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            file: file.into(),
            source,
        }
    }
}

/// `:line` of a dump error, nothing for line 0.
fn line_suffix(line: u64) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(":{line}")
    }
}
