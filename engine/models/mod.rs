//! The models, assembled from the ops and read like SPEC §2 and §4: the motion autoencoder
//! (E, E_B, D), the scene encoder E_S, the denoiser and the policy — layers only; the motion
//! model is [`motion::MotionModel`], and [`crate::HumanFlow`] (above models and sampling)
//! loads everything from a weights file.

pub mod autoencoder;
pub mod denoiser;
pub mod denoiser_fused;
pub mod motion;
/// The motion model's module by its earlier name.
#[doc(hidden)]
pub use motion as humanflow;
pub mod load;
pub mod policy;
pub mod policy_fused;
pub mod policy_weights;
pub mod scene_encoder;
pub mod transformer;
pub mod transformer_fused;
pub mod transformer_weights;
