//! The models, assembled from the ops and read like SPEC §2 and §4: the motion autoencoder
//! (E, E_B, D), the scene encoder E_S, the denoiser, the policy, and [`humanflow::HumanFlow`]
//! which loads them all from a weights file.

pub mod autoencoder;
pub mod denoiser;
pub mod humanflow;
pub mod policy;
pub mod scene_encoder;
pub mod scope;
pub mod transformer;
