//! Navigation's whole jobs, one per command of the `humanflow` tool: an options struct whose
//! fields are the command's flags, and one call that flies or labels and returns what the
//! command prints. Errors name the flag or the file at fault.

/// A job's setting refused, named as its command-line flag (the lab's `Error::Setting`).
pub(crate) fn bad(problem: impl Into<String>) -> crate::Error {
    crate::Error::Lab(humanflow_lab::Error::Setting(problem.into()))
}

pub mod fly;
pub mod policy_data;

pub use fly::{Check, DrawSet, Fallback, FlyJob, FlyRun, PlannerKind, Replan};
pub use policy_data::{parse_shard, replay, PolicyDataJob, PolicyDataRun, ReplayReport};
