//! The crate's error type: every failure is typed and says what it is about.

use thiserror::Error;

/// Result with the crate's [`Error`](enum@Error).
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the engine.
#[derive(Debug, Error)]
pub enum Error {
    /// No adapter matched the request; lists what was found.
    #[error("no GPU adapter fits: {wanted}; adapters found: {found}")]
    NoAdapter {
        /// What was asked for (backends, name filter, power preference).
        wanted: String,
        /// Every adapter wgpu enumerated, one `name (backend, type)` each, or "none".
        found: String,
    },
    /// The adapter refused to create a device.
    #[error("could not create a device on adapter {adapter}: {source}")]
    Device {
        /// Adapter name.
        adapter: String,
        /// wgpu's error.
        source: wgpu::RequestDeviceError,
    },
    /// A kernel was asked for shapes it cannot run.
    #[error("{op}: {problem}")]
    Shape {
        /// The op (kernel family and role), e.g. `linear`.
        op: String,
        /// What is wrong, with the offending sizes.
        problem: String,
    },
    /// A tensor was given data of the wrong length for its shape.
    #[error("tensor {name}: shape {shape:?} needs {expected} values, got {got}")]
    DataLength {
        /// Tensor name.
        name: String,
        /// Declared shape.
        shape: Vec<usize>,
        /// Product of the shape.
        expected: usize,
        /// Length supplied.
        got: usize,
    },
    /// The GPU reported an error (validation, out of memory, lost device) while running.
    #[error("GPU error during {during}: {message}")]
    Gpu {
        /// What the engine was doing.
        during: String,
        /// wgpu's message.
        message: String,
    },
    /// A weights (or golden) file has problems; every one is listed.
    #[error("{file}: {} problem(s):{}", problems.len(), problems.iter().map(|p| format!("\n  - {p}")).collect::<String>())]
    Weights {
        /// The file.
        file: String,
        /// Each problem, naming the tensor, shape or key.
        problems: Vec<String>,
    },
    /// A file could not be read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// An output file (a shard of training material, a table) could not be written.
    #[error("writing {file}: {problem}")]
    Write {
        /// The file.
        file: String,
        /// What went wrong, naming the tensor where one is at fault.
        problem: String,
    },
    /// Inputs given to a model call are inconsistent.
    #[error("{call}: {problem}")]
    Input {
        /// The call, e.g. `encode_noisy`.
        call: String,
        /// What is wrong.
        problem: String,
    },
    /// Motion input (BVH, joint arrays, evaluation) failed.
    #[error(transparent)]
    Motion(#[from] crate::motion::clip::MotionError),
    /// A point cloud failed to load.
    #[error(transparent)]
    Pcd(#[from] crate::scene::pcd::PcdError),
    /// A mesh failed to load.
    #[error(transparent)]
    Mesh(#[from] crate::scene::mesh::MeshError),
    /// The scenario MPC refused its input or failed.
    /// Reading a buffer back failed.
    #[error("reading back {name} failed: {message}")]
    Readback {
        /// Tensor name.
        name: String,
        /// Why.
        message: String,
    },
}

impl Error {
    /// Shorthand for a [`Error::Shape`].
    pub fn shape(op: impl Into<String>, problem: impl Into<String>) -> Self {
        Error::Shape {
            op: op.into(),
            problem: problem.into(),
        }
    }
}

impl From<crate::motion::bvh::BvhError> for Error {
    fn from(e: crate::motion::bvh::BvhError) -> Self {
        Error::Motion(e.into())
    }
}

impl From<crate::motion::window::WindowError> for Error {
    fn from(e: crate::motion::window::WindowError) -> Self {
        Error::Motion(e.into())
    }
}

impl From<crate::motion::joints_file::JointsFileError> for Error {
    fn from(e: crate::motion::joints_file::JointsFileError) -> Self {
        Error::Motion(e.into())
    }
}

/// For a crate above the engine whose error type has an `Engine(humanflow::Error)` variant:
/// `From` for each of the engine's own error types, through [`Error`](enum@Error), so that `?` on any engine
/// call converts. The list of those types lives here, beside the conversions into [`Error`](enum@Error).
#[macro_export]
macro_rules! engine_error_conversions {
    ($target:ty) => {
        $crate::engine_error_conversions!(
            $target:
            $crate::motion::clip::MotionError,
            $crate::motion::bvh::BvhError,
            $crate::motion::window::WindowError,
            $crate::motion::joints_file::JointsFileError,
            $crate::scene::pcd::PcdError,
            $crate::scene::mesh::MeshError
        );
    };
    ($target:ty: $($t:ty),*) => {$(
        impl From<$t> for $target {
            fn from(e: $t) -> Self {
                Self::Engine(e.into())
            }
        }
    )*};
}
