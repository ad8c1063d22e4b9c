//! # humanflow-lab
//!
//! The laboratory around the `humanflow` engine: what measures a motion model and what trains
//! one. Nothing here is needed to run the model; a robot stack embeds `humanflow` alone.
//!
//! - [`protocol`]: the paper's corruption protocols (pose noise, occlusion of 10 % of the
//!   frames, of the lower body, forecasting).
//! - [`metrics`], [`baselines`], [`eval`]: SPEC §6's metrics, the interpolating and smoothing
//!   baselines, and the evaluation of the paper's Table I over a set of clips;
//!   [`follow_sweep`]: rows of the model at several followings from one run.
//! - [`split`]: a data split by clip or by held-out style, with the training clips' mean pose.
//! - [`body`]: other bodies, mirror images and speeds of a clip's motion, through forward
//!   kinematics.
//! - [`synth`]: scenes built around a motion (boxes, room scans) and the training material of
//!   the motion model ([`training`], `make-train-data`'s shards).
//! - [`render`]: truth, observation and prediction as PNG strips and GIFs.
//! - [`jobs`]: the whole jobs of `eval`, `track`, `render`, `split` and `make-train-data`, on
//!   [`inputs`] (the one loader of weights, motion files, split clips and scans), with
//!   [`provenance`] (what produced a result) and [`report`] (progress and notes).

pub mod baselines;
pub mod body;
pub mod error;
pub mod eval;
pub mod follow_sweep;
pub mod inputs;
pub mod jobs;
pub mod metrics;
pub mod protocol;
pub mod provenance;
pub mod render;
pub mod report;
pub mod split;
pub mod synth;
pub mod training;

pub use error::{Error, Result};
