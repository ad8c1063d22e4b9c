//! # humanflow-navigation
//!
//! The MAV that flies among people on HumanFlow's latents (SPEC §5), on top of the `humanflow`
//! engine:
//!
//! - [`mav`]: the linear MAV model with exact zero-order-hold discretisation.
//! - [`mpc`]: the scenario MPC on Clarabel; [`esdf`]: the scene's signed distance field.
//! - [`planners`]: the scenario MPC on HumanFlow futures and the learned policy with its
//!   safety layer ([`safety`]: its checks, the reachable set and the fallbacks); [`dc`]: the
//!   DC baselines (static, constant-velocity, reachable); [`policy_frame`]: what the policy
//!   sees.
//! - [`Policy`]: the shipped policy and its safety layer, one call per control step.
//! - [`sim`], [`episodes`], [`summary`]: the closed-loop simulator, the paper's episodes in
//!   scenes and their table rows;
//!   [`picture`]: flights as PNGs.
//! - [`policy_data`], [`dagger`], [`expert`]: the expert's training data for the policy.

pub mod dagger;
pub mod dc;
pub mod episodes;
pub mod error;
pub mod esdf;
pub mod expert;
pub mod jobs;
pub mod mav;
pub mod mpc;
pub mod picture;
pub mod planners;
pub mod policy;
pub mod policy_data;
pub mod policy_frame;
pub mod safety;
pub mod sim;
pub mod summary;

pub use error::{Error, Result};
pub use policy::{Policy, PolicyInput, DEFAULT_POLICY_FILES};
