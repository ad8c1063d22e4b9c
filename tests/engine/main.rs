//! The engine's tests (the `humanflow` crate): kernels against their f64 references, fused against
//! unfused, parity with PyTorch, loaders against a hostile corpus and fuzzing, the GPU's limits,
//! streaming.
//! One test binary with a module per topic, so that the crates link once.

#[path = "../common/mod.rs"]
mod common;

mod adapter;
mod corpus;
mod encoder_layer;
mod f16;
mod fused;
mod fuzz;
mod hostile_gpu;
mod kernels;
mod linear;
mod manifest;
mod memory_plan;
mod parity;
mod policy_act;
mod shaders;
mod streaming;
mod weights_errors;
mod window;
