//! The flow-matching MAV policy (SPEC §4): token MLPs on z_noisy and z_S, then a velocity MLP
//! on `[cm(z_noisy), cs(z_S), goal, velocity, pitch, roll, y, t]`; the Euler loop that integrates
//! it is in `crate::sampling::flow` (models only record their layers).
//!
//! The first layer of the velocity MLP is split by input columns: the conditioning part
//! (latents and state) is computed once per act(), the t part is a constant row per step
//! (t_k = k/n is known at load), and only the y part runs every step.

use crate::error::{Error, Result};
use crate::gpu::{Gpu, Program, Tensor};
use crate::ops::{columns, elementwise, film, linear::Linear, Activation};
use crate::weights::manifest::PolicySpec;
use crate::weights::{PolicyConfig, Weights};

pub use crate::models::policy_fused::{FusedPolicy, FUSED_MAX_LAYERS, FUSED_SCRATCH_FLOATS};
use crate::models::policy_weights::{first_columns, rest_activation, rest_dims, token_activation};
pub use crate::models::policy_weights::{DenseWeights, PolicyWeights};

/// The policy's weights on the GPU: the per-layer path (one dispatch per layer, the reference)
/// and, where its activations fit one workgroup's memory, the fused path of
/// `shaders/policy_act.wgsl` (one dispatch for the whole act()).
pub struct Policy {
    cfg: PolicyConfig,
    cm: Vec<Linear>,
    cs: Vec<Linear>,
    first_latents: Linear,
    first_scene: Linear,
    first_state: Linear,
    first_y: Linear,
    t_rows: Vec<Tensor>,
    rest: Vec<Linear>,
    denormalise: Tensor,
    y_mean: Vec<f32>,
    y_std: Vec<f32>,
    fused: Option<FusedPolicy>,
}

fn token_mlp(gpu: &Gpu, name: &str, mlp: &[DenseWeights], p: &PolicyConfig) -> Result<Vec<Linear>> {
    let mut i = p.latent_dim;
    let n = p.token_mlp.len();
    p.token_mlp
        .iter()
        .zip(mlp)
        .enumerate()
        .map(|(k, (&o, w))| {
            let l = Linear::new(
                gpu,
                &format!("policy.{name}.{}", 2 * k),
                &w.weight,
                Some(&w.bias),
                i,
                o,
                token_activation(p, k, n),
            );
            i = o;
            l
        })
        .collect()
}

impl Policy {
    /// Load the policy's tensors (`spec`) from `w`.
    pub fn load(gpu: &Gpu, w: &Weights, spec: &PolicySpec, p: &PolicyConfig) -> Result<Self> {
        Self::new(gpu, p, &PolicyWeights::read(w, spec)?)
    }

    /// Upload host weights for `p`.
    pub fn new(gpu: &Gpu, p: &PolicyConfig, w: &PolicyWeights) -> Result<Self> {
        w.check(p)?;
        let h = p.hidden[0];
        let cols = p.input_features();
        let (net0, b) = (&w.net[0].weight, &w.net[0].bias);
        let [a0, a1, a2, a3, _] = first_columns(p);
        let first_latents = Linear::new(
            gpu,
            "policy.net.0[cm]",
            &columns(net0, h, cols, 0, a0),
            Some(b),
            a0,
            h,
            Activation::None,
        )?;
        let first_scene = Linear::new(
            gpu,
            "policy.net.0[cs]",
            &columns(net0, h, cols, a0, a1),
            None,
            a1 - a0,
            h,
            Activation::None,
        )?;
        let first_state = Linear::new(
            gpu,
            "policy.net.0[state]",
            &columns(net0, h, cols, a1, a2),
            None,
            p.state_features(),
            h,
            Activation::None,
        )?;
        let first_y = Linear::new(
            gpu,
            "policy.net.0[y]",
            &columns(net0, h, cols, a2, a3),
            None,
            p.y_len(),
            h,
            Activation::Relu,
        )?;
        let w_t = columns(net0, h, cols, a3, cols);
        let n = p.euler_steps;
        let t_rows = (0..n)
            .map(|k| {
                let t = k as f32 / n as f32;
                let row: Vec<f32> = w_t.iter().map(|v| v * t).collect();
                Tensor::from_f32(gpu, "policy.net.0[t]", &[1, h], &row)
            })
            .collect::<Result<_>>()?;
        let dims = rest_dims(p);
        let rest = (1..dims.len())
            .map(|k| {
                Linear::new(
                    gpu,
                    &format!("policy.net.{}", 2 * k),
                    &w.net[k].weight,
                    Some(&w.net[k].bias),
                    dims[k - 1],
                    dims[k],
                    rest_activation(k, dims.len()),
                )
            })
            .collect::<Result<_>>()?;
        // y·std + mean as FiLM with γ = std − 1, β = mean.
        let gb: Vec<f32> = w
            .y_std
            .iter()
            .map(|s| s - 1.0)
            .chain(w.y_mean.iter().copied())
            .collect();
        Ok(Policy {
            cfg: p.clone(),
            cm: token_mlp(gpu, "cm", &w.cm, p)?,
            cs: token_mlp(gpu, "cs", &w.cs, p)?,
            first_latents,
            first_scene,
            first_state,
            first_y,
            t_rows,
            rest,
            denormalise: Tensor::from_f32(gpu, "policy_norm", &[1, 2 * p.y_len()], &gb)?,
            y_mean: w.y_mean.clone(),
            y_std: w.y_std.clone(),
            fused: FusedPolicy::new(gpu, p, w)?,
        })
    }

    /// The fused one-dispatch act(), where this policy's activations fit one workgroup's memory.
    pub fn fused(&self) -> Option<&FusedPolicy> {
        self.fused.as_ref()
    }

    /// The normalisation of y (`policy_norm`): act() returns controls y·std + mean, each
    /// `[horizon · controls]` (step-major). A caller that gives its own y(0) in control units
    /// (a warm start from an earlier plan) normalises it with these: (u − mean) / std.
    pub fn y_norm(&self) -> (&[f32], &[f32]) {
        (&self.y_mean, &self.y_std)
    }

    /// The configuration.
    pub fn config(&self) -> &PolicyConfig {
        &self.cfg
    }

    fn record_mlp(
        gpu: &Gpu,
        program: &mut Program,
        layers: &[Linear],
        x: &Tensor,
        rows: usize,
    ) -> Result<Tensor> {
        let mut h = x.clone();
        for l in layers {
            let out = Tensor::scratch(gpu, "policy.mlp", &[rows, l.out_features()]);
            l.record(gpu, program, &h, &out, rows)?;
            h = out;
        }
        Ok(h)
    }

    /// Record the conditioning of act(): z_noisy `[batch, tokens, d]`, z_S `[batch, d]`, state
    /// `[batch, s]` = `[goal (3), velocity (3), pitch, roll]` in the body frame (s = 8; with
    /// [`PolicyConfig::human_position`], then the vector to the human, s = 11), through the
    /// token MLPs and the first layer's condition part; returns `[batch, hidden₀]`, the same for
    /// every Euler step.
    pub fn record_conditioning(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        z_noisy: &Tensor,
        z_scene: &Tensor,
        state: &Tensor,
        batch: usize,
    ) -> Result<Tensor> {
        let p = &self.cfg;
        let h = p.hidden[0];
        let sw = p.state_features();
        if state.numel() != sw * batch {
            return Err(Error::shape(
                "policy",
                format!("state must be [{batch}, {sw}], got {:?}", state.shape()),
            ));
        }
        let cm = Self::record_mlp(gpu, program, &self.cm, z_noisy, batch * p.latent_tokens)?;
        let cs = Self::record_mlp(gpu, program, &self.cs, z_scene, batch)?;
        let c0 = Tensor::scratch(gpu, "policy.cond0", &[batch, h]);
        self.first_latents.record(gpu, program, &cm, &c0, batch)?;
        let c1 = Tensor::scratch(gpu, "policy.cond1", &[batch, h]);
        self.first_scene
            .record_with_addend(gpu, program, &cs, Some(&c0), &c1, batch)?;
        let cond = Tensor::scratch(gpu, "policy.cond", &[batch, h]);
        self.first_state
            .record_with_addend(gpu, program, state, Some(&c1), &cond, batch)?;
        Ok(cond)
    }

    /// Euler steps of the flow (the config's).
    pub fn steps(&self) -> usize {
        self.t_rows.len()
    }

    /// Record the velocity v(y, t_k | condition) of Euler step `k`: y `[batch, horizon·controls]`
    /// (normalised), `cond` from [`Policy::record_conditioning`]; returns v like y.
    pub fn record_velocity(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        cond: &Tensor,
        y: &Tensor,
        k: usize,
        batch: usize,
    ) -> Result<Tensor> {
        let h = self.cfg.hidden[0];
        let t_row = self.t_rows.get(k).ok_or_else(|| {
            Error::shape("policy", format!("Euler step {k} of {}", self.t_rows.len()))
        })?;
        let ck = Tensor::scratch(gpu, "policy.cond_t", &[batch, h]);
        elementwise::record_add_broadcast(
            gpu,
            program,
            &format!("policy.step{k}.t"),
            cond,
            t_row,
            &ck,
            batch,
            h,
            batch,
        )?;
        let h1 = Tensor::scratch(gpu, "policy.h1", &[batch, h]);
        self.first_y
            .record_with_addend(gpu, program, y, Some(&ck), &h1, batch)?;
        Self::record_mlp(gpu, program, &self.rest, &h1, batch)
    }

    /// Record the de-normalisation of the final y `[batch, horizon·controls]` into controls
    /// `[batch, horizon, controls]` (policy_norm).
    pub fn record_denormalise(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        y: &Tensor,
        batch: usize,
    ) -> Result<Tensor> {
        let p = &self.cfg;
        let out = Tensor::scratch(gpu, "policy.controls", &[batch, p.horizon, p.controls]);
        film::record(
            gpu,
            program,
            "policy.denormalise",
            y,
            &self.denormalise,
            &out,
            batch,
            1,
            p.y_len(),
        )?;
        Ok(out)
    }
}
