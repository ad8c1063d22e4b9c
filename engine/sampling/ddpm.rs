//! DDPM sampling of the motion latent (SPEC §3) and the tracking + forecasting executable.

use crate::error::{Error, Result};
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::motion::MotionModel;
use crate::ops::{elementwise, random, sampler};
use crate::weights::config::StartRule;

/// Where the sampler's noise comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoiseSource {
    /// The in-shader generator: a seed per run, one stream per noise row.
    Generated,
    /// Noise rows uploaded by the caller (for verification against a reference framework).
    Injected,
}

/// The noise rows a loop draws: one for the start and one per step that adds noise, padded to
/// one per step plus one (SPEC §8 `sample.noise`).
pub fn noise_rows(model: &MotionModel) -> usize {
    model.timesteps().len()
}

/// The loop's noise rows, [samples, tokens, d] each.
fn noise_tensors(gpu: &Gpu, model: &MotionModel, samples: usize) -> Vec<Tensor> {
    let c = model.config();
    (0..noise_rows(model))
        .map(|_| Tensor::zeros(gpu, "noise", &[samples, c.latent_tokens, c.latent_dim]))
        .collect()
}

/// Record the in-shader generation of every noise row, row i from stream i of `seed`.
fn record_noise(gpu: &Gpu, program: &mut Program, noise: &[Tensor], seed: &Tensor) -> Result<()> {
    for (row, t) in noise.iter().enumerate() {
        random::record_fill_normal(gpu, program, "noise", t, seed, row as u32)?;
    }
    Ok(())
}

/// The DDPM loop for `samples` samples planned once: start, every denoiser step with its
/// posterior update, and the decoder.
pub struct SamplingPlan {
    program: Program,
    samples: usize,
    tokens: usize,
    latent_dim: usize,
    z_noisy: Tensor,
    z_scene: Tensor,
    noise: Vec<Tensor>,
    seed: Option<Tensor>,
    latent: Tensor,
    motion: Tensor,
}

/// Record the loop from `z_noisy` `[S, T', d]` and `z_scene` `[S or 1, d_S]` into `program`;
/// returns (final x̂0, decoded motion).
pub(crate) fn record_loop(
    gpu: &Gpu,
    program: &mut Program,
    model: &MotionModel,
    z_noisy: &Tensor,
    z_scene: &Tensor,
    noise: &[Tensor],
    samples: usize,
) -> Result<(Tensor, Tensor)> {
    let (tokens, d) = (model.config().latent_tokens, model.config().latent_dim);
    let n = samples * tokens * d;
    let ab = model.alphas_cumprod();
    let ts = model.timesteps();
    let den = model.denoiser();
    let cond = den.record_conditioning(gpu, program, z_noisy, z_scene, samples, tokens)?;
    let mut x = Tensor::scratch(gpu, "sample.x", &[samples, tokens, d]);
    let start = &model.config().diffusion.start;
    match start.get() {
        Some(StartRule::NoisyLatent) => sampler::record_ddpm_start(
            gpu,
            program,
            "sample.start",
            ab[ts[0]],
            z_noisy,
            &noise[0],
            &x,
        )?,
        Some(StartRule::PureNoise) => {
            elementwise::record_scale(gpu, program, "sample.start", &noise[0], 1.0, &x)?
        }
        None => {
            return Err(Error::shape(
                "sample",
                format!(
                    "motion.diffusion.start {:?}: noisy_latent or pure_noise",
                    start.name()
                ),
            ))
        }
    }
    let mut x0 = x.clone();
    // The timestep embedding and positional encoding of every step: computed once, here.
    let constants = den.step_constants(gpu, ts, tokens)?;
    for (i, (&t, step)) in ts.iter().zip(&constants).enumerate() {
        let ab_s = if i + 1 < ts.len() { ab[ts[i + 1]] } else { 1.0 };
        // The posterior mean at t = 0 is x̂0 itself: the last step has no update.
        let update = (i + 1 < ts.len() || t != 0).then(|| {
            let coef = sampler::DdpmStep::new(ab[t], ab_s, t > 0);
            (coef, (t > 0).then(|| &noise[i + 1]))
        });
        let (x0_t, next) =
            den.record_planned_step(gpu, program, &cond, &x, step, update, samples, tokens)?;
        x0 = x0_t;
        if let Some(next) = next {
            x = next;
        }
        debug_assert_eq!(x.numel(), n);
    }
    let latent = if ts.last() == Some(&0) { x0 } else { x };
    let motion = model
        .decoder()
        .record(gpu, program, &latent, samples, tokens)?;
    Ok((latent, motion))
}

/// The most bytes one tensor of a plan takes per sample (a bound: every activation of the
/// encoders, the denoiser and the decoder is at most this), for refusing a sample count the
/// adapter cannot bind before anything is recorded.
pub fn bytes_per_sample(c: &crate::weights::config::MotionConfig) -> u64 {
    let stacks = [
        &c.encoder.transformer,
        &c.noisy_encoder.transformer,
        &c.decoder.transformer,
        &c.denoiser.transformer,
    ];
    let per_frame = [
        c.encoder.in_features,
        c.noisy_encoder.in_features,
        c.decoder.out_features,
        c.latent_dim,
    ]
    .into_iter()
    .chain(stacks.iter().map(|t| t.d_model))
    .max()
    .unwrap_or(0) as u64;
    let per_token = stacks
        .iter()
        .map(|t| (3 * t.d_model).max(t.ff).max(t.heads * c.window))
        .max()
        .unwrap_or(0) as u64;
    4 * (c.window as u64 * per_frame).max(c.window as u64 * per_token)
}

/// Refuse `samples` when a tensor of the plan would exceed the adapter's binding limit.
pub fn check_samples_fit(gpu: &Gpu, model: &MotionModel, samples: usize, call: &str) -> Result<()> {
    let limit = gpu.max_tensor_bytes();
    let per = bytes_per_sample(model.config()).max(1);
    let most = limit / per;
    if samples as u64 > most {
        return Err(Error::Input {
            call: call.into(),
            problem: format!(
                "{samples} samples need up to {} bytes in one tensor, over the adapter's \
                 max_storage_buffer_binding_size / max_buffer_size of {limit}: at most {most} samples per call",
                (samples as u64).saturating_mul(per)
            ),
        });
    }
    Ok(())
}

impl SamplingPlan {
    /// Plan the loop for `samples` samples; z_S has `scene_rows` rows (1, shared by all samples,
    /// or one per sample).
    pub fn new(
        gpu: &Gpu,
        model: &MotionModel,
        samples: usize,
        scene_rows: usize,
        source: NoiseSource,
    ) -> Result<Self> {
        if samples == 0 || (scene_rows != 1 && scene_rows != samples) {
            return Err(Error::Input {
                call: "sample".into(),
                problem: format!(
                    "{samples} samples with {scene_rows} scene rows (1 or one per sample)"
                ),
            });
        }
        check_samples_fit(gpu, model, samples, "sample")?;
        let c = model.config();
        let (tokens, d) = (c.latent_tokens, c.latent_dim);
        let mut program = Program::new();
        let z_noisy = Tensor::zeros(gpu, "sample.z_noisy", &[samples, tokens, d]);
        let z_scene = Tensor::zeros(
            gpu,
            "sample.z_scene",
            &[scene_rows, c.scene_encoder.out_features],
        );
        let noise = noise_tensors(gpu, model, samples);
        let seed = match source {
            NoiseSource::Generated => {
                let seed = random::seed_tensor(gpu, 0);
                record_noise(gpu, &mut program, &noise, &seed)?;
                Some(seed)
            }
            NoiseSource::Injected => None,
        };
        let (latent, motion) = record_loop(
            gpu,
            &mut program,
            model,
            &z_noisy,
            &z_scene,
            &noise,
            samples,
        )?;
        program.keep(&latent);
        program.keep(&motion);
        program.finish(gpu)?;
        gpu.check_errors("planning SamplingPlan")?;
        Ok(SamplingPlan {
            program,
            samples,
            tokens,
            latent_dim: d,
            z_noisy,
            z_scene,
            noise,
            seed,
            latent,
            motion,
        })
    }

    /// Dispatches in the planned program.
    pub fn dispatches(&self) -> usize {
        self.program.len()
    }

    /// The planned program (for stage timing).
    pub fn program(&self) -> &Program {
        &self.program
    }

    /// Write the inputs of one run: z_noisy `[S·T'·d]`, z_S, and either a seed (generated noise)
    /// or the noise rows `[rows·S·T'·d]` (injected).
    pub fn write_inputs(
        &self,
        gpu: &Gpu,
        z_noisy: &[f32],
        z_scene: &[f32],
        seed: u64,
        noise: Option<&[f32]>,
    ) -> Result<()> {
        self.z_noisy.write_f32(gpu, z_noisy)?;
        self.z_scene.write_f32(gpu, z_scene)?;
        match (&self.seed, noise) {
            (Some(s), None) => random::set_seed(gpu, s, seed)?,
            (None, Some(rows)) => {
                let per = self.samples * self.tokens * self.latent_dim;
                if rows.len() < per * self.noise.len() {
                    return Err(Error::Input {
                        call: "sample".into(),
                        problem: format!(
                            "noise holds {} values, {} rows of {per} are needed",
                            rows.len(),
                            self.noise.len()
                        ),
                    });
                }
                for (i, t) in self.noise.iter().enumerate() {
                    t.write_f32(gpu, &rows[i * per..(i + 1) * per])?;
                }
            }
            (Some(_), Some(_)) => {
                return Err(Error::Input {
                    call: "sample".into(),
                    problem: "planned with generated noise, given noise rows".into(),
                })
            }
            (None, None) => {
                return Err(Error::Input {
                    call: "sample".into(),
                    problem: "planned for injected noise, given none".into(),
                })
            }
        }
        Ok(())
    }

    /// Run once with the written inputs; returns (latent x̂0 `[S, T', d]`, motion `[S, T, F]`).
    pub fn run(&self, gpu: &Gpu) -> Result<(Vec<f32>, Vec<f32>)> {
        self.program.run(gpu)?;
        Ok((self.latent.read_f32(gpu)?, self.motion.read_f32(gpu)?))
    }
}

/// Tracking + forecasting for one observed window, planned once (SPEC §3): E_B(observation)
/// once, E_S(grid) once, the DDPM loop for S samples in one batch, D(x̂0) — one submission, one
/// readback.
pub struct TrackForecastPlan {
    program: Program,
    observation: Tensor,
    grid: Tensor,
    seed: Tensor,
    z_noisy: Tensor,
    motion: Tensor,
    samples: usize,
}

impl TrackForecastPlan {
    /// Plan for `samples` samples with generated noise.
    pub fn new(gpu: &Gpu, model: &MotionModel, samples: usize) -> Result<Self> {
        if samples == 0 {
            return Err(Error::Input {
                call: "track_forecast".into(),
                problem: "needs ≥ 1 sample".into(),
            });
        }
        check_samples_fit(gpu, model, samples, "track_forecast")?;
        let c = model.config();
        let (tokens, d) = (c.latent_tokens, c.latent_dim);
        let mut program = Program::new();
        let observation = Tensor::zeros(
            gpu,
            "observation",
            &[1, c.window, c.noisy_encoder.in_features],
        );
        let grid_dims = c.scene_encoder.grid;
        let grid = Tensor::zeros(gpu, "grid", &[1, grid_dims[0], grid_dims[1], grid_dims[2]]);
        let z1 = model
            .noisy_encoder()
            .record(gpu, &mut program, &observation, 1, c.window)?;
        let z_noisy = Tensor::zeros(gpu, "z_noisy", &[samples, tokens, d]);
        elementwise::record_repeat(gpu, &mut program, "z_noisy.repeat", &z1, samples, &z_noisy)?;
        let z_scene = model.scene_encoder().record(gpu, &mut program, &grid, 1)?;
        let seed = random::seed_tensor(gpu, 0);
        let noise = noise_tensors(gpu, model, samples);
        record_noise(gpu, &mut program, &noise, &seed)?;
        let (_, motion) = record_loop(
            gpu,
            &mut program,
            model,
            &z_noisy,
            &z_scene,
            &noise,
            samples,
        )?;
        program.keep(&z1);
        program.keep(&motion);
        program.finish(gpu)?;
        gpu.check_errors("planning TrackForecastPlan")?;
        Ok(TrackForecastPlan {
            program,
            observation,
            grid,
            seed,
            z_noisy: z1,
            motion,
            samples,
        })
    }

    /// The planned program (for stage timing).
    pub fn program(&self) -> &Program {
        &self.program
    }

    /// Run once on a zero observation and grid, so that the adapter compiles every pipeline
    /// now (software adapters compile at a pipeline's first dispatch) and the first real run
    /// pays only its own time.
    pub fn warm_up(&self, gpu: &Gpu) -> Result<()> {
        self.observation
            .write_f32(gpu, &vec![0.0; self.observation.numel()])?;
        self.grid.write_f32(gpu, &vec![0.0; self.grid.numel()])?;
        self.program.run(gpu)
    }

    /// Samples per run.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// E_B(observation) `[T', d]` of the last run (one more readback).
    pub fn last_z_noisy(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        self.z_noisy.read_f32(gpu)
    }

    /// Run on an observation `[T, F_in + J]` (filled joints ++ visibility mask, canonical frame)
    /// and an occupancy grid `[X·Y·Z]`; returns S motions `[S, T, 3J]` in the canonical frame.
    pub fn run(&self, gpu: &Gpu, observation: &[f32], grid: &[f32], seed: u64) -> Result<Vec<f32>> {
        self.observation.write_f32(gpu, observation)?;
        self.grid.write_f32(gpu, grid)?;
        random::set_seed(gpu, &self.seed, seed)?;
        self.program.run(gpu)?;
        self.motion.read_f32(gpu)
    }
}
