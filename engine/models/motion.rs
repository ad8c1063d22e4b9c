//! The motion model loaded from a weights file: E, E_B, D, E_S, the denoiser and its schedule.
//! Models only record their layers; the sampling loops are in [`crate::sampling`], and the
//! one-call [`crate::HumanFlow`] wrapper sits above both.

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::models::autoencoder::{MotionDecoder, MotionEncoder};
use crate::models::denoiser::Denoiser;
use crate::models::load;
use crate::models::scene_encoder::SceneEncoder;
use crate::weights::{MotionConfig, Weights};

/// The motion model on the GPU.
pub struct MotionModel {
    cfg: MotionConfig,
    encoder: MotionEncoder,
    noisy_encoder: MotionEncoder,
    decoder: MotionDecoder,
    scene_encoder: SceneEncoder,
    denoiser: Denoiser,
    alphas_cumprod: Vec<f64>,
    mean_pose: Vec<f32>,
}

impl MotionModel {
    /// Load from validated weights.
    pub fn load(gpu: &Gpu, w: &Weights) -> Result<Self> {
        let cfg = w.config().motion.clone().ok_or_else(|| Error::Weights {
            file: w.file().into(),
            problems: vec!["the file holds no motion model (config has no `motion`)".into()],
        })?;
        let d = cfg.pose_dim();
        let spec = w.manifest().motion.as_ref().ok_or_else(|| Error::Weights {
            file: w.file().into(),
            problems: vec!["the file's manifest holds no motion model".into()],
        })?;
        let width = cfg.path.as_ref().map(|p| p.latent_dim);
        let path = spec.path.as_ref();
        Ok(MotionModel {
            encoder: MotionEncoder::load(
                gpu,
                w,
                &spec.encoder,
                path.zip(width).map(|(p, n)| (&p.encoder, n)),
                &cfg.encoder,
                d,
            )?,
            noisy_encoder: MotionEncoder::load(
                gpu,
                w,
                &spec.noisy_encoder,
                path.zip(width).map(|(p, n)| (&p.noisy_encoder, n)),
                &cfg.noisy_encoder,
                d,
            )?,
            decoder: MotionDecoder::load(
                gpu,
                w,
                &spec.decoder,
                path.zip(width).map(|(p, n)| (&p.decoder, n)),
                &cfg.decoder,
                d,
            )?,
            scene_encoder: SceneEncoder::load(gpu, w, &spec.scene_encoder, &cfg.scene_encoder)?,
            denoiser: Denoiser::load(gpu, w, &spec.denoiser, &cfg)?,
            alphas_cumprod: load::values(w, &spec.alphas_cumprod)?
                .iter()
                .map(|&v| v as f64)
                .collect(),
            mean_pose: load::values(w, &spec.mean_pose)?.to_vec(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MotionConfig {
        &self.cfg
    }

    /// ᾱ_t for every training step, as stored in the file.
    pub fn alphas_cumprod(&self) -> &[f64] {
        &self.alphas_cumprod
    }

    /// The inference timesteps, decreasing.
    pub fn timesteps(&self) -> &[usize] {
        &self.cfg.diffusion.inference_timesteps
    }

    /// Mean joint configuration `[J·3]` (pelvis-relative, canonical frame).
    pub fn mean_pose(&self) -> &[f32] {
        &self.mean_pose
    }

    /// [`Self::mean_pose`] as a frame of the 22 joints, in metres as f64 (what windows are
    /// built with).
    pub fn mean_frame(&self) -> crate::motion::window::Frame {
        let m = &self.mean_pose;
        std::array::from_fn(|j| [m[3 * j] as f64, m[3 * j + 1] as f64, m[3 * j + 2] as f64])
    }

    /// E (with the path encoder where the file has a trajectory path).
    pub fn encoder(&self) -> &MotionEncoder {
        &self.encoder
    }

    /// E_B.
    pub fn noisy_encoder(&self) -> &MotionEncoder {
        &self.noisy_encoder
    }

    /// D.
    pub fn decoder(&self) -> &MotionDecoder {
        &self.decoder
    }

    /// E_S.
    pub fn scene_encoder(&self) -> &SceneEncoder {
        &self.scene_encoder
    }

    /// The denoiser.
    pub fn denoiser(&self) -> &Denoiser {
        &self.denoiser
    }
}
