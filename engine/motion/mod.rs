//! Human motion in: BVH mocap ([`bvh`]) and joint arrays ([`joints_file`], [`input`]), joint maps
//! to the 22 SMPL joints ([`skeleton`]), clips at 10 fps in metres with z up ([`clip`]),
//! windows, the canonical frame and observations ([`window`]), and the output following what is
//! seen ([`follow`]). Evaluation, baselines, splits and other bodies are in `humanflow-lab`.

pub mod bvh;
pub mod clip;
pub mod follow;
pub mod input;
pub mod joints_file;
pub mod skeleton;
pub mod window;
