//! The lab's whole jobs, one per command of the `humanflow` tool: an options struct whose
//! fields are the command's flags, and one call that does the work and returns what the
//! command prints and writes. Errors name the flag or the file at fault.

pub mod eval;
pub mod render;
pub mod split;
pub mod track;
pub mod train_data;

pub use eval::{EvalJob, EvalRun};
pub use render::RenderJob;
pub use split::SplitJob;
pub use track::{TrackJob, Tracked};
pub use train_data::TrainDataJob;
