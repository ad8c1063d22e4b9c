//! # humanflow
//!
//! A GPU inference engine, written on `[wgpu]` with hand-written WGSL compute shaders, for
//! HumanFlow — the latent diffusion model that tracks and forecasts 3D human motion from
//! noisy, occluded joint observations conditioned on a 3D scene — and for the flow-matching
//! MAV policy that flies on its latents.
//!
//! The crate is layered so that data flows one way:
//! file → weights → executable → GPU → one readback.
//!
//! - [`gpu`]: adapter and device selection ([`gpu::Gpu`]), tensors in GPU buffers
//!   ([`gpu::Tensor`]), the pipeline cache, and [`gpu::Program`]: a flat list of prepared
//!   dispatches recorded into one compute pass and submitted at once.
//! - [`ops`]: one launcher per kernel family in `shaders/`; each checks shapes, specialises its
//!   pipeline with `override` constants and records dispatches into a [`gpu::Program`].
//! - [`reference`](mod@reference): plain-Rust (f64-accumulating) definitions of what every kernel computes,
//!   used by the tests and by the self-check of `humanflow info --self-check`.
//!
//! Kernels know nothing of models; models know nothing of files; the CLI only wires them.

pub mod api;
pub mod error;
pub mod gpu;
pub mod io;
pub mod model;
pub mod models;
pub mod motion;
pub mod ops;
pub mod reference;
pub mod rng;
pub mod sampling;
pub mod scene;
pub mod selfcheck;
pub mod shaders;
pub mod streaming;
pub mod tracking;
pub mod verify;
pub mod weights;

pub use api::{shipped_file, source_tree, Model};
pub use error::{Error, Result};
pub use gpu::{Gpu, Program, Tensor};
pub use model::HumanFlow;
