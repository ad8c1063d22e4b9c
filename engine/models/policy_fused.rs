//! The policy's whole act() as one dispatch (`shaders/policy_act.wgsl`): the weights packed
//! transposed as vec4 into one buffer, and the plan (offsets into it and into workgroup memory)
//! as a uniform. The per-layer path of `policy.rs` is its tested reference.

use crate::error::Result;
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};
use crate::models::policy_weights::{
    first_columns, rest_activation, rest_dims, token_activation, PolicyWeights,
};
use crate::ops::{expect_distinct, expect_numel};
use crate::weights::PolicyConfig;

/// Floats of workgroup memory the fused kernel has (`SCRATCH` in `shaders/policy_act.wgsl`).
pub const FUSED_SCRATCH_FLOATS: usize = 4096;
/// Layers the fused kernel's plan can describe (token MLPs twice, plus the velocity MLP's rest).
pub const FUSED_MAX_LAYERS: usize = 24;

/// The whole act() as one dispatch (`shaders/policy_act.wgsl`): every weight packed transposed
/// into one buffer, and the plan (offsets into it and into workgroup memory) as a uniform.
pub struct FusedPolicy {
    params: Tensor,
    plan: Vec<u32>,
    scratch_floats: usize,
}

impl FusedPolicy {
    /// Pack `w`; `None` where the activations of one batch row do not fit the kernel's
    /// workgroup memory or its layer table (then only the per-layer path runs).
    pub(crate) fn new(gpu: &Gpu, p: &PolicyConfig, w: &PolicyWeights) -> Result<Option<Self>> {
        let (t, d, ylen, h0) = (p.latent_tokens, p.latent_dim, p.y_len(), p.hidden[0]);
        let tok = p.token_out();
        let widest_token = p.token_mlp.iter().copied().max().unwrap_or(0);
        let widest_hidden = p.hidden.iter().copied().max().unwrap_or(0);
        let cols = p.input_features();
        let [_, _, n_cond, y_end, _] = first_columns(p);
        let n_rest = rest_dims(p).len() - 1;
        // Workgroup memory: [condition | first-layer condition | y], then the token phase and the
        // Euler phase share what follows.
        let (cat, cond, y) = (0, n_cond, n_cond + h0);
        let union = y + ylen;
        let (zn, zs) = (union, union + t * d);
        let (ping, pong) = (zs + d, zs + d + t * widest_token);
        let token_end = pong + t * widest_token;
        let (e_ping, e_pong, vel) = (union, union + widest_hidden, union + 2 * widest_hidden);
        let euler_end = vel + ylen;
        let scratch_floats = token_end.max(euler_end);
        let layers = 2 * p.token_mlp.len() + n_rest;
        if scratch_floats > FUSED_SCRATCH_FLOATS || layers > FUSED_MAX_LAYERS {
            return Ok(None);
        }
        // Every block is whole vec4s, so offsets are in vec4 units (`params` is vec4 in WGSL).
        let mut params: Vec<f32> = Vec::new();
        // Columns from..to of a row-major [rows, cols] matrix, transposed to [to − from][rows],
        // each row of the result zero-padded to whole vec4s.
        let push_transposed = |params: &mut Vec<f32>, m: &[f32], rows: usize, cols, from, to| {
            let at = params.len() / 4;
            let padded = rows.div_ceil(4) * 4;
            for i in from..to {
                params.extend((0..padded).map(|r| if r < rows { m[r * cols + i] } else { 0.0 }));
            }
            at
        };
        let push_padded = |params: &mut Vec<f32>, v: &[f32]| {
            let at = params.len() / 4;
            params.extend_from_slice(v);
            params.resize(params.len().next_multiple_of(4), 0.0);
            at
        };
        let mut table: Vec<[usize; 4]> = Vec::new();
        let mut acts: Vec<u32> = Vec::new();
        for mlp in [&w.cm, &w.cs] {
            let mut i = d;
            for (k, (l, &o)) in mlp.iter().zip(&p.token_mlp).enumerate() {
                let wo = push_transposed(&mut params, &l.weight, o, i, 0, i);
                let bo = push_padded(&mut params, &l.bias);
                table.push([wo, bo, i, o]);
                acts.push(token_activation(p, k, p.token_mlp.len()).code());
                i = o;
            }
        }
        let dims = rest_dims(p);
        for k in 1..dims.len() {
            let l = &w.net[k];
            let wo = push_transposed(&mut params, &l.weight, dims[k], dims[k - 1], 0, dims[k - 1]);
            let bo = push_padded(&mut params, &l.bias);
            table.push([wo, bo, dims[k - 1], dims[k]]);
            acts.push(rest_activation(k, dims.len()).code());
        }
        let net0 = &w.net[0].weight;
        let first_cond = push_transposed(&mut params, net0, h0, cols, 0, n_cond);
        let first_bias = push_padded(&mut params, &w.net[0].bias);
        let first_y = push_transposed(&mut params, net0, h0, cols, n_cond, y_end);
        let first_t = push_transposed(&mut params, net0, h0, cols, y_end, cols);
        let norm = push_padded(&mut params, &w.y_std);
        push_padded(&mut params, &w.y_mean);
        if params.len() / 4 >= u32::MAX as usize {
            return Ok(None);
        }
        let u = |v: usize| v as u32;
        let mut plan: Vec<u32> = vec![
            u(t),
            u(d),
            u(p.token_mlp.len()),
            u(n_rest),
            u(ylen),
            u(h0),
            u(n_cond),
            u(p.euler_steps),
            u(first_cond),
            u(first_bias),
            u(first_y),
            u(first_t),
            u(norm),
            u(tok),
            u(widest_token),
            u(widest_hidden),
            u(cat),
            u(cond),
            u(y),
            u(union),
            u(zn),
            u(zs),
            u(ping),
            u(pong),
            u(e_ping),
            u(e_pong),
            u(vel),
            u(p.state_features()),
        ];
        for k in 0..FUSED_MAX_LAYERS {
            plan.extend(table.get(k).unwrap_or(&[0; 4]).map(u));
        }
        acts.resize(FUSED_MAX_LAYERS, 0);
        plan.extend(acts);
        Ok(Some(FusedPolicy {
            params: Tensor::from_f32(gpu, "policy.fused.params", &[params.len()], &params)?,
            plan,
            scratch_floats,
        }))
    }

    /// Floats of workgroup memory one batch row uses (at most [`FUSED_SCRATCH_FLOATS`]).
    pub fn scratch_floats(&self) -> usize {
        self.scratch_floats
    }

    /// Record the whole act() for `batch` rows as one dispatch: z_noisy `[batch, T', d]`, z_S
    /// `[batch, d]`, state `[batch, s]` (s = [`PolicyConfig::state_features`]), y(0) `[batch, horizon·controls]` into the controls
    /// `[batch, horizon, controls]`.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        p: &PolicyConfig,
        z_noisy: &Tensor,
        z_scene: &Tensor,
        state: &Tensor,
        y0: &Tensor,
        controls: &Tensor,
        batch: usize,
    ) -> Result<()> {
        let op = "policy.act (fused)";
        expect_numel(
            op,
            "z_noisy",
            z_noisy,
            batch * p.latent_tokens * p.latent_dim,
        )?;
        expect_numel(op, "z_scene", z_scene, batch * p.latent_dim)?;
        expect_numel(op, "state", state, batch * p.state_features())?;
        expect_numel(op, "y0", y0, batch * p.y_len())?;
        expect_numel(op, "controls", controls, batch * p.y_len())?;
        expect_distinct(op, controls, &[z_noisy, z_scene, state, y0])?;
        program.dispatch(
            gpu,
            op,
            PipelineKey::new("policy_act", "act"),
            &[
                Binding::Uniform(bytemuck::cast_slice(&self.plan)),
                Binding::Tensor(&self.params),
                Binding::Tensor(z_noisy),
                Binding::Tensor(z_scene),
                Binding::Tensor(state),
                Binding::Tensor(y0),
                Binding::Tensor(controls),
            ],
            [batch as u32, 1, 1],
        )
    }
}
