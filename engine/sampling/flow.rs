//! The policy's act(): 10 Euler steps of the flow in one submission (SPEC §4).

use crate::error::{Error, Result};
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::policy::Policy;
use crate::ops::{random, sampler};

/// Which kernels an [`ActPlan`] records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActPath {
    /// The whole act() in one dispatch (`shaders/policy_act.wgsl`), where the policy fits it.
    Fused,
    /// One dispatch per layer and Euler update: the reference path.
    Layers,
}

/// act() for a batch of B observations, planned once.
pub struct ActPlan {
    program: Program,
    path: ActPath,
    batch: usize,
    z_noisy: Tensor,
    z_scene: Tensor,
    state: Tensor,
    y0: Tensor,
    seed: Option<Tensor>,
    controls: Tensor,
}

impl ActPlan {
    /// Plan for `batch` observations; y(0) from the in-shader generator (`generated`) or
    /// written by the caller. Records the fused kernel where the policy fits it and the batch
    /// fits one grid dimension, else the per-layer path.
    pub fn new(gpu: &Gpu, policy: &Policy, batch: usize, generated: bool) -> Result<Self> {
        let max = gpu.report().limits.max_compute_workgroups_per_dimension as usize;
        let path = if policy.fused().is_some() && batch <= max {
            ActPath::Fused
        } else {
            ActPath::Layers
        };
        Self::with_path(gpu, policy, batch, generated, path)
    }

    /// Plan with the kernels of `path`; [`ActPath::Fused`] errors where the policy does not fit
    /// the fused kernel.
    pub fn with_path(
        gpu: &Gpu,
        policy: &Policy,
        batch: usize,
        generated: bool,
        path: ActPath,
    ) -> Result<Self> {
        if batch == 0 {
            return Err(Error::Input {
                call: "act".into(),
                problem: "needs a batch ≥ 1".into(),
            });
        }
        let p = policy.config();
        let limit = gpu.max_tensor_bytes();
        let widest = p
            .hidden
            .iter()
            .chain(&p.token_mlp)
            .copied()
            .chain([p.input_features(), p.latent_tokens * p.latent_dim])
            .max()
            .unwrap_or(1) as u64;
        let per_row = 4 * widest.max(p.latent_tokens as u64 * p.token_out() as u64);
        if batch as u64 > limit / per_row.max(1) {
            return Err(Error::Input {
                call: "act".into(),
                problem: format!(
                    "a batch of {batch} needs {} bytes in one tensor, over the adapter's binding limit of {limit}: at most {} rows per call",
                    (batch as u64).saturating_mul(per_row),
                    limit / per_row.max(1)
                ),
            });
        }
        let mut program = Program::new();
        let z_noisy = Tensor::zeros(
            gpu,
            "policy.z_noisy",
            &[batch, p.latent_tokens, p.latent_dim],
        );
        let z_scene = Tensor::zeros(gpu, "policy.z_scene", &[batch, p.latent_dim]);
        let state = Tensor::zeros(gpu, "policy.state", &[batch, p.state_features()]);
        let y0 = Tensor::zeros(gpu, "policy.y0", &[batch, p.y_len()]);
        let seed = if generated {
            let s = random::seed_tensor(gpu, 0);
            random::record_fill_normal(gpu, &mut program, "policy.y0", &y0, &s, 0)?;
            Some(s)
        } else {
            None
        };
        let controls = match path {
            ActPath::Layers => record_act(
                gpu,
                &mut program,
                policy,
                &z_noisy,
                &z_scene,
                &state,
                &y0,
                batch,
            )?,
            ActPath::Fused => {
                let fused = policy.fused().ok_or_else(|| Error::Input {
                    call: "act".into(),
                    problem: format!(
                        "the policy's activations do not fit the fused kernel's {} floats of workgroup memory",
                        crate::models::policy::FUSED_SCRATCH_FLOATS
                    ),
                })?;
                let controls =
                    Tensor::zeros(gpu, "policy.controls", &[batch, p.horizon, p.controls]);
                fused.record(
                    gpu,
                    &mut program,
                    p,
                    &z_noisy,
                    &z_scene,
                    &state,
                    &y0,
                    &controls,
                    batch,
                )?;
                controls
            }
        };
        program.keep(&controls);
        program.finish(gpu)?;
        gpu.check_errors("planning ActPlan")?;
        Ok(ActPlan {
            program,
            path,
            batch,
            z_noisy,
            z_scene,
            state,
            y0,
            seed,
            controls,
        })
    }

    /// The planned program.
    pub fn program(&self) -> &Program {
        &self.program
    }

    /// The controls tensor each run writes (`[B, horizon, controls]`).
    pub fn output(&self) -> &Tensor {
        &self.controls
    }

    /// The kernels it runs.
    pub fn path(&self) -> ActPath {
        self.path
    }

    /// Batch size.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Write one call's inputs: z_noisy `[B·T'·d]`, z_S `[B·d]`, state `[B·s]` = [goal, velocity,
    /// pitch, roll] per row (s = 8; with `human_position`, then the vector to the human, s = 11), and y(0) `[B·3T]` when planned without the generator (else `seed`).
    pub fn write_inputs(
        &self,
        gpu: &Gpu,
        z_noisy: &[f32],
        z_scene: &[f32],
        state: &[f32],
        y0: Option<&[f32]>,
        seed: u64,
    ) -> Result<()> {
        self.z_noisy.write_f32(gpu, z_noisy)?;
        self.z_scene.write_f32(gpu, z_scene)?;
        self.state.write_f32(gpu, state)?;
        match (&self.seed, y0) {
            (Some(s), None) => random::set_seed(gpu, s, seed),
            (None, Some(y)) => self.y0.write_f32(gpu, y),
            (Some(_), Some(_)) => Err(Error::Input {
                call: "act".into(),
                problem: "planned with generated y(0), given y0".into(),
            }),
            (None, None) => Err(Error::Input {
                call: "act".into(),
                problem: "planned for a given y(0), given none".into(),
            }),
        }
    }

    /// Run once; returns the controls `[B, horizon, controls]`.
    pub fn run(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        self.program.run(gpu)?;
        self.controls.read_f32(gpu)
    }
}

/// Record a whole act(): the policy's conditioning once, then its Euler loop from y(0)
/// `[batch, horizon·controls]` over t = 0 … 1 (each step one velocity evaluation and one Euler
/// update), then the de-normalisation; returns the controls `[batch, horizon, controls]`.
#[allow(clippy::too_many_arguments)]
pub fn record_act(
    gpu: &Gpu,
    program: &mut Program,
    policy: &Policy,
    z_noisy: &Tensor,
    z_scene: &Tensor,
    state: &Tensor,
    y0: &Tensor,
    batch: usize,
) -> Result<Tensor> {
    let cond = policy.record_conditioning(gpu, program, z_noisy, z_scene, state, batch)?;
    let ylen = policy.config().y_len();
    let dt = 1.0 / policy.steps() as f32;
    let mut y = y0.clone();
    for k in 0..policy.steps() {
        let v = policy.record_velocity(gpu, program, &cond, &y, k, batch)?;
        let next = Tensor::scratch(gpu, "policy.y", &[batch, ylen]);
        sampler::record_euler_step(
            gpu,
            program,
            &format!("policy.step{k}.euler"),
            dt,
            &v,
            &y,
            &next,
        )?;
        y = next;
    }
    policy.record_denormalise(gpu, program, &y, batch)
}
