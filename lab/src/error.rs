//! The lab's error type: the engine's errors, wrapped, and what the lab itself refuses.

use thiserror::Error;

/// The lab's result.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A failure of the lab, or of the engine below it.
#[derive(Debug, Error)]
pub enum Error {
    /// The engine's error (weights, GPU, files read through the engine).
    #[error(transparent)]
    Engine(#[from] humanflow::Error),
    /// A bad argument of a call.
    #[error("{call}: {problem}")]
    Input {
        /// The call refused.
        call: String,
        /// What is wrong, naming the argument.
        problem: String,
    },
    /// A job's setting refused, named as its command-line flag (`--stride 0: …`), or an input
    /// it cannot use, named by its file.
    #[error("{0}")]
    Setting(String),
    /// Reading or writing a file failed.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A file could not be written.
    #[error("writing {file}: {problem}")]
    Write {
        /// The file.
        file: String,
        /// What went wrong.
        problem: String,
    },
}

// The engine's own error types convert here through `humanflow::Error`.
humanflow::engine_error_conversions!(Error);
