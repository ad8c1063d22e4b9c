//! MAV navigation among humans (SPEC §5): the linear MAV model with exact zero-order-hold
//! discretisation ([`mav`]). (Scenario MPC, baselines and closed-loop simulation build on it.)

pub mod mav;
