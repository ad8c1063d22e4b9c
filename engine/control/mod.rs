//! MAV navigation among humans (SPEC §5): the linear MAV model with exact zero-order-hold
//! discretisation ([`mav`]) and the scenario MPC on Clarabel ([`mpc`]). (Baselines and
//! closed-loop simulation build on them.)

pub mod dagger;
pub mod episodes;
pub mod mav;
pub mod mpc;
#[cfg(feature = "render")]
pub mod picture;
pub mod planners;
pub mod policy_data;
pub mod policy_frame;
pub mod sim;
