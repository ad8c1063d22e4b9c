//! The lab's tests (`humanflow-lab`): motion loading and other bodies, the evaluation of Table I,
//! the training material.
//! One test binary with a module per topic, so that the crates link once.

#[path = "../common/mod.rs"]
mod common;

mod evaluation;
mod motion;
mod training_data;
