//! The whole system loaded from one weights file: the motion model (E, E_B, D, E_S, the
//! denoiser and its schedule) and/or the policy, with one-call methods for each stage — each
//! call plans its GPU work and runs it once. For repeated calls, plan once with
//! [`crate::sampling`] (`TrackForecastPlan`, `SamplingPlan`, `ActPlan`) and run many times.

use crate::error::{Error, Result};
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::autoencoder::MotionEncoder;
use crate::models::motion::MotionModel;
use crate::models::policy::Policy;
use crate::sampling::ddpm::{NoiseSource, SamplingPlan};
use crate::sampling::flow::ActPlan;
use crate::weights::Weights;

/// The system: motion model and/or policy, as the weights file holds them.
pub struct HumanFlow {
    motion: Option<MotionModel>,
    policy: Option<Policy>,
}

fn input(call: &str, what: &str, got: usize, want: usize) -> Result<()> {
    if got != want {
        return Err(Error::Input {
            call: call.into(),
            problem: format!("{what} holds {got} values, expected {want}"),
        });
    }
    Ok(())
}

fn batch_of(call: &str, what: &str, len: usize, per: usize) -> Result<usize> {
    if per == 0 || len == 0 || !len.is_multiple_of(per) {
        return Err(Error::Input {
            call: call.into(),
            problem: format!("{what} holds {len} values, not a positive multiple of {per}"),
        });
    }
    Ok(len / per)
}

impl HumanFlow {
    /// Load every part the weights file holds.
    pub fn load(gpu: &Gpu, w: &Weights) -> Result<Self> {
        let c = w.config();
        Ok(HumanFlow {
            motion: c
                .motion
                .as_ref()
                .map(|_| MotionModel::load(gpu, w))
                .transpose()?,
            policy: c
                .policy
                .as_ref()
                .zip(w.manifest().policy.as_ref())
                .map(|(p, spec)| Policy::load(gpu, w, spec, p))
                .transpose()?,
        })
    }

    /// The motion model, or an error naming what is missing.
    pub fn motion(&self) -> Result<&MotionModel> {
        self.motion.as_ref().ok_or_else(|| Error::Input {
            call: "motion model".into(),
            problem: "the weights hold no motion model".into(),
        })
    }

    /// The policy, or an error naming what is missing.
    pub fn policy(&self) -> Result<&Policy> {
        self.policy.as_ref().ok_or_else(|| Error::Input {
            call: "policy".into(),
            problem: "the weights hold no policy".into(),
        })
    }

    fn run_encoder(
        gpu: &Gpu,
        enc: &MotionEncoder,
        call: &str,
        window: usize,
        x: &[f32],
    ) -> Result<Vec<f32>> {
        let b = batch_of(call, "input", x.len(), window * enc.in_features())?;
        let xt = Tensor::from_f32(gpu, call, &[b, window, enc.in_features()], x)?;
        let mut p = Program::new();
        let z = enc.record(gpu, &mut p, &xt, b, window)?;
        p.keep(&z);
        p.run(gpu)?;
        z.read_f32(gpu)
    }

    /// z = E(h) for clean motion `[B, T, 3J]`; returns `[B, T', d]`.
    pub fn encode(&self, gpu: &Gpu, motion: &[f32]) -> Result<Vec<f32>> {
        let m = self.motion()?;
        Self::run_encoder(gpu, m.encoder(), "encode", m.config().window, motion)
    }

    /// z_noisy = E_B(observation) for `[B, T, 3J + J]` (filled joints ++ visibility mask).
    pub fn encode_noisy(&self, gpu: &Gpu, observation: &[f32]) -> Result<Vec<f32>> {
        let m = self.motion()?;
        Self::run_encoder(
            gpu,
            m.noisy_encoder(),
            "encode_noisy",
            m.config().window,
            observation,
        )
    }

    /// h = D(z) for latents `[B, T', d]`; returns `[B, T, 3J]`.
    pub fn decode(&self, gpu: &Gpu, z: &[f32]) -> Result<Vec<f32>> {
        let m = self.motion()?;
        let (tok, d) = (m.config().latent_tokens, m.config().latent_dim);
        let b = batch_of("decode", "z", z.len(), tok * d)?;
        let zt = Tensor::from_f32(gpu, "decode.z", &[b, tok, d], z)?;
        let mut p = Program::new();
        let h = m.decoder().record(gpu, &mut p, &zt, b, tok)?;
        p.keep(&h);
        p.run(gpu)?;
        h.read_f32(gpu)
    }

    /// z_S = E_S(grid) for occupancy grids `[B, X, Y, Z]`; returns `[B, d_S]`.
    pub fn encode_scene(&self, gpu: &Gpu, grids: &[f32]) -> Result<Vec<f32>> {
        let m = self.motion()?;
        let g = m.config().scene_encoder.grid;
        let b = batch_of("encode_scene", "grid", grids.len(), g.iter().product())?;
        let gt = Tensor::from_f32(gpu, "encode_scene.grid", &[b, g[0], g[1], g[2]], grids)?;
        let mut p = Program::new();
        let z = m.scene_encoder().record(gpu, &mut p, &gt, b)?;
        p.keep(&z);
        p.run(gpu)?;
        z.read_f32(gpu)
    }

    /// One denoiser evaluation x̂0 = f(x_t, z_noisy, t, z_S) for a batch; `t` per sample.
    pub fn denoise_step(
        &self,
        gpu: &Gpu,
        x_t: &[f32],
        z_noisy: &[f32],
        t: &[u32],
        z_scene: &[f32],
    ) -> Result<Vec<f32>> {
        let m = self.motion()?;
        let (tok, d, ds) = (
            m.config().latent_tokens,
            m.config().latent_dim,
            m.config().scene_encoder.out_features,
        );
        let b = t.len();
        input("denoise_step", "x_t", x_t.len(), b * tok * d)?;
        input("denoise_step", "z_noisy", z_noisy.len(), b * tok * d)?;
        input("denoise_step", "z_scene", z_scene.len(), b * ds)?;
        if let Some((i, &bad)) = t
            .iter()
            .enumerate()
            .find(|(_, &v)| v as usize >= m.denoiser().train_steps())
        {
            return Err(Error::Input {
                call: "denoise_step".into(),
                problem: format!(
                    "timestep {bad} of sample {i} is past the {} training steps",
                    m.denoiser().train_steps()
                ),
            });
        }
        let xt = Tensor::from_f32(gpu, "x_t", &[b, tok, d], x_t)?;
        let zn = Tensor::from_f32(gpu, "z_noisy", &[b, tok, d], z_noisy)?;
        let zs = Tensor::from_f32(gpu, "z_scene", &[b, ds], z_scene)?;
        let tt = Tensor::from_u32(gpu, "t", &[b], t)?;
        let mut p = Program::new();
        let cond = m
            .denoiser()
            .record_conditioning(gpu, &mut p, &zn, &zs, b, tok)?;
        let x0 = m
            .denoiser()
            .record_step(gpu, &mut p, &cond, &xt, &tt, b, tok)?;
        p.keep(&x0);
        p.run(gpu)?;
        x0.read_f32(gpu)
    }

    /// The whole sampling loop for S samples in one batch: z_noisy `[S, T', d]`, z_S `[S or 1, d_S]`,
    /// noise rows `[rows, S, T', d]` injected, or `None` to draw them from `seed`.
    /// Returns (final x̂0 `[S, T', d]`, decoded motion `[S, T, 3J]`).
    pub fn sample(
        &self,
        gpu: &Gpu,
        z_noisy: &[f32],
        z_scene: &[f32],
        noise: Option<&[f32]>,
        seed: u64,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let m = self.motion()?;
        let (tok, d, ds) = (
            m.config().latent_tokens,
            m.config().latent_dim,
            m.config().scene_encoder.out_features,
        );
        let s = batch_of("sample", "z_noisy", z_noisy.len(), tok * d)?;
        let scene_rows = batch_of("sample", "z_scene", z_scene.len(), ds)?;
        let source = if noise.is_some() {
            NoiseSource::Injected
        } else {
            NoiseSource::Generated
        };
        let plan = SamplingPlan::new(gpu, m, s, scene_rows, source)?;
        plan.write_inputs(gpu, z_noisy, z_scene, seed, noise)?;
        plan.run(gpu)
    }

    /// The policy's act() for a batch: z_noisy `[B, T', d]`, z_S `[B, d]`, state `[B, 8]` = [goal,
    /// velocity, pitch, roll], y(0) `[B, 3T]` or `None` to draw it from `seed`. Returns the
    /// controls `[B, horizon, 3]`.
    pub fn act(
        &self,
        gpu: &Gpu,
        z_noisy: &[f32],
        z_scene: &[f32],
        state: &[f32],
        y0: Option<&[f32]>,
        seed: u64,
    ) -> Result<Vec<f32>> {
        let p = self.policy()?;
        let c = p.config();
        let b = batch_of("act", "state", state.len(), c.state_features())?;
        input(
            "act",
            "z_noisy",
            z_noisy.len(),
            b * c.latent_tokens * c.latent_dim,
        )?;
        input("act", "z_scene", z_scene.len(), b * c.latent_dim)?;
        if let Some(y) = y0 {
            input("act", "y0", y.len(), b * c.y_len())?;
        }
        let plan = ActPlan::new(gpu, p, b, y0.is_none())?;
        plan.write_inputs(gpu, z_noisy, z_scene, state, y0, seed)?;
        plan.run(gpu)
    }
}
