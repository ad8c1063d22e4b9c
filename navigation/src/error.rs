//! Navigation's error type: the MPC's and the calls' own, and the lab's and engine's wrapped.

use thiserror::Error;

/// Navigation's result.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A failure of navigation, or of the crates below it.
#[derive(Debug, Error)]
pub enum Error {
    /// The engine's error (weights, GPU, files read through the engine).
    #[error(transparent)]
    Engine(#[from] humanflow::Error),
    /// The lab's error (episodes' clips, scenes, protocols).
    #[error(transparent)]
    Lab(#[from] humanflow_lab::Error),
    /// The MPC refused its problem or its solver failed.
    #[error(transparent)]
    Mpc(#[from] crate::mpc::MpcError),
    /// A bad argument of a call.
    #[error("{call}: {problem}")]
    Input {
        /// The call refused.
        call: String,
        /// What is wrong, naming the argument.
        problem: String,
    },
}

// The engine's own error types convert here through `humanflow::Error`.
humanflow::engine_error_conversions!(Error);
