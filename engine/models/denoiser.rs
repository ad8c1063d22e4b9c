//! The denoiser (SPEC §2): x̂0 = out(FiLM-conditioned transformer(inp(`[x_t ‖ z_noisy]`) + t
//! embedding + positional encoding)).
//!
//! The input projection of the concatenation is split by columns, inp(`[x ‖ z]`) equals
//! W_x·x plus W_z·z plus b, so the z_noisy half (and FiLM's γ, β from z_S) is computed once per
//! sampling run, not once per step.

use crate::error::{Error, Result};
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::scope::Scope;
use crate::models::transformer::EncoderLayer;
use crate::ops::linear::{Epilogue, Linear};
use crate::ops::{columns, elementwise, embedding, Activation};
use crate::weights::MotionConfig;

/// The denoiser's weights on the GPU.
pub struct Denoiser {
    latent_dim: usize,
    d_model: usize,
    train_steps: usize,
    inp_x: Linear,
    inp_z: Linear,
    t_emb: Tensor,
    t_embed_dim: usize,
    t_mlp0: Linear,
    t_mlp2: Linear,
    layers: Vec<EncoderLayer>,
    film: Vec<Linear>,
    out: Linear,
}

/// What a sampling run computes once: W_z·z_noisy + b `[batch·tokens, d_model]` and each layer's
/// FiLM `[γ | β]` `[scene rows, 2·d_model]`.
pub struct Conditioning {
    z_proj: Tensor,
    gamma_beta: Vec<Tensor>,
}

impl Denoiser {
    /// Load `denoiser`.
    pub fn load(gpu: &Gpu, scope: &Scope, m: &MotionConfig) -> Result<Self> {
        let den = &m.denoiser;
        let (d, dm) = (m.latent_dim, den.transformer.d_model);
        let w = scope.get("inp.weight")?;
        let b = scope.get("inp.bias")?;
        let inp_x = Linear::new(
            gpu,
            "denoiser.inp[x_t]",
            &columns(w, dm, 2 * d, 0, d),
            None,
            d,
            dm,
            Activation::None,
        )?;
        let inp_z = Linear::new(
            gpu,
            "denoiser.inp[z_noisy]",
            &columns(w, dm, 2 * d, d, 2 * d),
            Some(b),
            d,
            dm,
            Activation::None,
        )?;
        let film = if den.film {
            (0..den.transformer.layers)
                .map(|i| {
                    scope.linear(
                        gpu,
                        &format!("film.{i}"),
                        m.scene_encoder.out_features,
                        2 * dm,
                        Activation::None,
                    )
                })
                .collect::<Result<_>>()?
        } else {
            Vec::new()
        };
        let steps = m.diffusion.train_steps;
        Ok(Denoiser {
            latent_dim: d,
            d_model: dm,
            train_steps: steps,
            inp_x,
            inp_z,
            t_emb: Tensor::from_f32(
                gpu,
                "denoiser.t_emb.weight",
                &[steps, den.t_embed_dim],
                scope.get("t_emb.weight")?,
            )?,
            t_embed_dim: den.t_embed_dim,
            t_mlp0: scope.linear(gpu, "t_mlp.0", den.t_embed_dim, dm, Activation::Silu)?,
            t_mlp2: scope.linear(gpu, "t_mlp.2", dm, dm, Activation::None)?,
            layers: scope.transformer(gpu, "layers", &den.transformer)?,
            film,
            out: scope.linear(gpu, "out", dm, d, Activation::None)?,
        })
    }

    /// Rows of the timestep embedding (training steps).
    pub fn train_steps(&self) -> usize {
        self.train_steps
    }

    /// Record the per-run conditioning from z_noisy `[batch, tokens, d]` and z_S `[batch or 1, d_S]`.
    pub fn record_conditioning(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        z_noisy: &Tensor,
        z_scene: &Tensor,
        batch: usize,
        tokens: usize,
    ) -> Result<Conditioning> {
        let z_proj = Tensor::scratch(gpu, "denoiser.z_proj", &[batch * tokens, self.d_model]);
        self.inp_z
            .record(gpu, program, z_noisy, &z_proj, batch * tokens)?;
        let scene_rows = z_scene.shape()[0];
        if scene_rows != 1 && scene_rows != batch {
            return Err(Error::shape(
                "denoiser",
                format!("z_scene has {scene_rows} rows for a batch of {batch}"),
            ));
        }
        let mut gamma_beta = Vec::new();
        for f in &self.film {
            let gb = Tensor::scratch(gpu, "denoiser.film", &[scene_rows, 2 * self.d_model]);
            f.record(gpu, program, z_scene, &gb, scene_rows)?;
            gamma_beta.push(gb);
        }
        Ok(Conditioning { z_proj, gamma_beta })
    }

    /// Record one denoiser evaluation x̂0 = f(x_t, t) `[batch, tokens, d]` with the conditioning of
    /// [`Denoiser::record_conditioning`]; `t` holds one u32 timestep per sample.
    #[allow(clippy::too_many_arguments)]
    pub fn record_step(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        cond: &Conditioning,
        x_t: &Tensor,
        t: &Tensor,
        batch: usize,
        tokens: usize,
    ) -> Result<Tensor> {
        let (dm, rows) = (self.d_model, batch * tokens);
        if t.numel() != batch {
            return Err(Error::shape(
                "denoiser",
                format!("{} timesteps for a batch of {batch}", t.numel()),
            ));
        }
        let t2 = self.record_t_mlp(gpu, program, t, batch)?;
        let c1 = Tensor::scratch(gpu, "denoiser.cond", &[rows, dm]);
        elementwise::record_add_broadcast(
            gpu,
            program,
            "denoiser.add_t",
            &cond.z_proj,
            &t2,
            &c1,
            rows,
            dm,
            tokens,
        )?;
        let c2 = Tensor::scratch(gpu, "denoiser.cond_pe", &[rows, dm]);
        embedding::record_add_positional(gpu, program, "denoiser.pe", &c1, &c2, batch, tokens, dm)?;
        let h = Tensor::scratch(gpu, "denoiser.h", &[rows, dm]);
        self.inp_x
            .record_with_addend(gpu, program, x_t, Some(&c2), &h, rows)?;
        self.record_layers_and_out(gpu, program, cond, h, batch, tokens)
    }

    /// The timestep part of a step's input, `t_mlp(t_emb[t])` + positional encoding
    /// `[tokens, d_model]`, for each of `timesteps`: a function of the weights alone, computed
    /// now by one small program, so a planned step ([`Denoiser::record_planned_step`]) adds it
    /// in its input projection's epilogue instead of running five kernels.
    pub fn step_constants(
        &self,
        gpu: &Gpu,
        timesteps: &[usize],
        tokens: usize,
    ) -> Result<Vec<Tensor>> {
        let dm = self.d_model;
        let mut p = Program::new();
        let zeros = Tensor::zeros(gpu, "denoiser.zeros", &[tokens, dm]);
        let mut out = Vec::with_capacity(timesteps.len());
        for &t in timesteps {
            if t >= self.train_steps {
                return Err(Error::shape(
                    "denoiser",
                    format!(
                        "timestep {t} is past the {} training steps",
                        self.train_steps
                    ),
                ));
            }
            let ti = Tensor::from_u32(gpu, "denoiser.t", &[1], &[t as u32])?;
            let t2 = self.record_t_mlp(gpu, &mut p, &ti, 1)?;
            let tb = Tensor::scratch(gpu, "denoiser.t_rows", &[tokens, dm]);
            elementwise::record_add_broadcast(
                gpu,
                &mut p,
                "denoiser.t_rows",
                &zeros,
                &t2,
                &tb,
                tokens,
                dm,
                tokens,
            )?;
            let c = Tensor::zeros(gpu, "denoiser.step_constant", &[tokens, dm]);
            embedding::record_add_positional(gpu, &mut p, "denoiser.pe", &tb, &c, 1, tokens, dm)?;
            out.push(c);
        }
        p.run(gpu)?;
        Ok(out)
    }

    /// Record one step of a planned loop: x̂0 = f(x_t, t) with the step's constant from
    /// [`Denoiser::step_constants`]. The input projection adds W_z·z_noisy + b and that
    /// constant in its epilogue, so a step is one kernel plus its layers and the output.
    #[allow(clippy::too_many_arguments)]
    pub fn record_planned_step(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        cond: &Conditioning,
        x_t: &Tensor,
        step: &Tensor,
        batch: usize,
        tokens: usize,
    ) -> Result<Tensor> {
        let rows = batch * tokens;
        let h = Tensor::scratch(gpu, "denoiser.h", &[rows, self.d_model]);
        let epilogue = Epilogue {
            addend: Some(&cond.z_proj),
            row_addend: Some((step, tokens)),
            film: None,
        };
        self.inp_x
            .record_fused(gpu, program, x_t, epilogue, &h, rows)?;
        self.record_layers_and_out(gpu, program, cond, h, batch, tokens)
    }

    /// t_mlp(t_emb[t]) `[batch, d_model]` for one u32 timestep per row.
    fn record_t_mlp(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        t: &Tensor,
        batch: usize,
    ) -> Result<Tensor> {
        let dm = self.d_model;
        let te = Tensor::scratch(gpu, "denoiser.t_emb", &[batch, self.t_embed_dim]);
        embedding::record_gather_rows(
            gpu,
            program,
            "denoiser.t_emb",
            &self.t_emb,
            t,
            &te,
            self.train_steps,
            self.t_embed_dim,
        )?;
        let t1 = Tensor::scratch(gpu, "denoiser.t_mlp.0", &[batch, dm]);
        self.t_mlp0.record(gpu, program, &te, &t1, batch)?;
        let t2 = Tensor::scratch(gpu, "denoiser.t_mlp.2", &[batch, dm]);
        self.t_mlp2.record(gpu, program, &t1, &t2, batch)?;
        Ok(t2)
    }

    /// The layers (FiLM fused into each) and the output projection from the layers' input h.
    fn record_layers_and_out(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        cond: &Conditioning,
        mut h: Tensor,
        batch: usize,
        tokens: usize,
    ) -> Result<Tensor> {
        let (dm, rows) = (self.d_model, batch * tokens);
        for (i, layer) in self.layers.iter().enumerate() {
            let out = Tensor::scratch(gpu, &format!("denoiser.layers.{i}.out"), &[rows, dm]);
            layer.record_film(
                gpu,
                program,
                &h,
                &out,
                batch,
                tokens,
                cond.gamma_beta.get(i),
            )?;
            h = out;
        }
        let x0 = Tensor::scratch(gpu, "denoiser.x0", &[batch, tokens, self.latent_dim]);
        self.out.record(gpu, program, &h, &x0, rows)?;
        Ok(x0)
    }
}
