//! Model building blocks assembled from the ops. (The HumanFlow models themselves — E, E_B, D,
//! E_S, the denoiser and the policy — are built from these, SPEC §2 and §4.)

pub mod transformer;
