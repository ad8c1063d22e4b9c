//! Navigation's tests (`humanflow-navigation`): the MAV model, the MPCs, the ESDF, the policy's
//! frame, the safety layer and closed-loop episodes.
//! One test binary with a module per topic, so that the crates link once.

#[path = "../common/mod.rs"]
mod common;

mod episodes;
mod mav;
mod mpc;
mod policy_flights;
mod policy_frame;
mod safety_layer;
mod scene;
