//! Human motion in and out: BVH mocap ([`bvh`]), joint maps to the 22 SMPL joints
//! ([`skeleton`]), clips at 10 fps in metres with z up ([`clip`]), windows, the canonical frame
//! and observations ([`window`]), tracking metrics ([`metrics`]), the evaluation of the
//! paper's Table I ([`eval`]), the data split with its mean pose ([`split`]), and other bodies,
//! mirror images and speeds of a clip's motion ([`body`]).

pub mod baselines;
pub mod body;
pub mod bvh;
pub mod clip;
pub mod eval;
pub mod follow;
pub mod input;
pub mod joints_file;
pub mod metrics;
pub mod protocol;
#[cfg(feature = "render")]
pub mod render;
pub mod skeleton;
pub mod split;
pub mod window;
