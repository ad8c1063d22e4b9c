//! The denoiser (SPEC §2): x̂0 = out(FiLM-conditioned transformer(inp(`[x_t ‖ z_noisy]`) + t
//! embedding + positional encoding)).
//!
//! The input projection of the concatenation is split by columns, inp(`[x ‖ z]`) equals
//! W_x·x plus W_z·z plus b, so the z_noisy half (and FiLM's γ, β from z_S) is computed once per
//! sampling run, not once per step.

use crate::error::{Error, Result};
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::denoiser_fused::{FusedDenoiser, HeadAddends};
use crate::models::load;
use crate::models::transformer::EncoderLayer;
use crate::models::transformer_fused::fusion_wanted;
use crate::ops::linear::{Epilogue, Linear};
use crate::ops::sampler::{self, DdpmStep};
use crate::ops::{columns, elementwise, embedding, Activation};
use crate::weights::manifest::DenoiserSpec;
use crate::weights::{MotionConfig, Weights};

/// The denoiser's weights on the GPU.
pub struct Denoiser {
    latent_dim: usize,
    d_model: usize,
    train_steps: usize,
    inp_z: Linear,
    t_emb: Tensor,
    t_embed_dim: usize,
    t_mlp0: Linear,
    t_mlp2: Linear,
    body: Body,
}

/// The step from the layers' input on: one fused dispatch, or kernel by kernel.
enum Body {
    Fused(Box<FusedDenoiser>),
    Layers(Box<Layers>),
}

/// The per-layer path (the fused step's reference, and the path for shapes it does not cover).
struct Layers {
    inp_x: Linear,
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
    /// Load `denoiser`, with the whole step as one fused dispatch where
    /// [`fusion_wanted`] says so and the kernel covers it.
    pub fn load(gpu: &Gpu, w: &Weights, spec: &DenoiserSpec, m: &MotionConfig) -> Result<Self> {
        Self::load_with(gpu, w, spec, m, fusion_wanted(gpu)?)
    }

    /// Load `denoiser` with the whole step as one fused dispatch, on any adapter, where the
    /// kernel covers it.
    pub fn load_fused(
        gpu: &Gpu,
        w: &Weights,
        spec: &DenoiserSpec,
        m: &MotionConfig,
    ) -> Result<Self> {
        Self::load_with(gpu, w, spec, m, true)
    }

    /// Load `denoiser` kernel by kernel (the fused step's reference).
    pub fn load_unfused(
        gpu: &Gpu,
        w: &Weights,
        spec: &DenoiserSpec,
        m: &MotionConfig,
    ) -> Result<Self> {
        Self::load_with(gpu, w, spec, m, false)
    }

    /// Whether a step runs as one fused dispatch.
    pub fn is_fused(&self) -> bool {
        matches!(self.body, Body::Fused(_))
    }

    fn load_with(
        gpu: &Gpu,
        w: &Weights,
        spec: &DenoiserSpec,
        m: &MotionConfig,
        fuse: bool,
    ) -> Result<Self> {
        let den = &m.denoiser;
        let (d, dm) = (m.latent_dim, den.transformer.d_model);
        let (inp, b) = load::affine(w, &spec.inp)?;
        let inp_z = Linear::new(
            gpu,
            "denoiser.inp[z_noisy]",
            &columns(inp, dm, 2 * d, d, 2 * d),
            Some(b),
            d,
            dm,
            Activation::None,
        )?;
        let t = &den.transformer;
        let ds = m.scene_encoder.out_features;
        let fused = if fuse {
            let parts = spec
                .layers
                .iter()
                .map(|l| load::encoder_layer_weights(w, l, t))
                .collect::<Result<Vec<_>>>()?;
            let film = spec
                .film
                .iter()
                .map(|f| load::affine(w, f))
                .collect::<Result<Vec<_>>>()?;
            let (cfgs, weights): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
            match cfgs.first() {
                Some(cfg) => FusedDenoiser::new(
                    gpu,
                    *cfg,
                    &weights,
                    d,
                    &columns(inp, dm, 2 * d, 0, d),
                    load::affine(w, &spec.out)?,
                    &film,
                    ds,
                )?,
                None => None,
            }
        } else {
            None
        };
        let body = match fused {
            Some(f) => Body::Fused(Box::new(f)),
            None => Body::Layers(Box::new(Layers {
                inp_x: Linear::new(
                    gpu,
                    "denoiser.inp[x_t]",
                    &columns(inp, dm, 2 * d, 0, d),
                    None,
                    d,
                    dm,
                    Activation::None,
                )?,
                layers: if fuse {
                    load::transformer(gpu, w, &spec.layers, t)?
                } else {
                    spec.layers
                        .iter()
                        .map(|l| {
                            let (cfg, lw) = load::encoder_layer_weights(w, l, t)?;
                            EncoderLayer::unfused(gpu, &l.name, cfg, &lw)
                        })
                        .collect::<Result<_>>()?
                },
                film: spec
                    .film
                    .iter()
                    .map(|f| load::linear(gpu, w, f, Activation::None))
                    .collect::<Result<_>>()?,
                out: load::linear(gpu, w, &spec.out, Activation::None)?,
            })),
        };
        let steps = m.diffusion.train_steps;
        Ok(Denoiser {
            latent_dim: d,
            d_model: dm,
            train_steps: steps,
            inp_z,
            t_emb: Tensor::from_f32(
                gpu,
                &spec.t_emb.name,
                &[steps, den.t_embed_dim],
                load::values(w, &spec.t_emb)?,
            )?,
            t_embed_dim: den.t_embed_dim,
            t_mlp0: load::linear(gpu, w, &spec.t_mlp0, Activation::Silu)?,
            t_mlp2: load::linear(gpu, w, &spec.t_mlp2, Activation::None)?,
            body,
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
        match &self.body {
            Body::Fused(f) => gamma_beta.extend(f.record_film(gpu, program, z_scene, scene_rows)?),
            Body::Layers(l) => {
                for f in &l.film {
                    let gb = Tensor::scratch(gpu, "denoiser.film", &[scene_rows, 2 * self.d_model]);
                    f.record(gpu, program, z_scene, &gb, scene_rows)?;
                    gamma_beta.push(gb);
                }
            }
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
        let l = match &self.body {
            Body::Fused(f) => {
                let add = HeadAddends {
                    z_proj: &c2,
                    step: None,
                };
                let gb = cond.gamma_beta.first();
                return Ok(f
                    .record_step(gpu, program, x_t, add, gb, None, batch, tokens)?
                    .0);
            }
            Body::Layers(l) => l,
        };
        let h = Tensor::scratch(gpu, "denoiser.h", &[rows, dm]);
        l.inp_x
            .record_with_addend(gpu, program, x_t, Some(&c2), &h, rows)?;
        self.record_layers_and_out(gpu, program, l, cond, h, batch, tokens)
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
    /// [`Denoiser::step_constants`], then with `update` (the step's coefficients and its ε
    /// where it adds noise) the DDPM posterior x_s. Returns (x̂0, x_s). Fused, the whole step
    /// is one dispatch; kernel by kernel, the input projection adds W_z·z_noisy + b and that
    /// constant in its epilogue, then the layers, the output and the posterior.
    #[allow(clippy::too_many_arguments)]
    pub fn record_planned_step(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        cond: &Conditioning,
        x_t: &Tensor,
        step: &Tensor,
        update: Option<(DdpmStep, Option<&Tensor>)>,
        batch: usize,
        tokens: usize,
    ) -> Result<(Tensor, Option<Tensor>)> {
        let l = match &self.body {
            Body::Fused(f) => {
                let add = HeadAddends {
                    z_proj: &cond.z_proj,
                    step: Some(step),
                };
                let gb = cond.gamma_beta.first();
                return f.record_step(gpu, program, x_t, add, gb, update, batch, tokens);
            }
            Body::Layers(l) => l,
        };
        let rows = batch * tokens;
        let h = Tensor::scratch(gpu, "denoiser.h", &[rows, self.d_model]);
        let epilogue = Epilogue {
            addend: Some(&cond.z_proj),
            row_addend: Some((step, tokens)),
            film: None,
        };
        l.inp_x
            .record_fused(gpu, program, x_t, epilogue, &h, rows)?;
        let x0 = self.record_layers_and_out(gpu, program, l, cond, h, batch, tokens)?;
        let Some((coef, eps)) = update else {
            return Ok((x0, None));
        };
        let next = Tensor::scratch(gpu, "sample.x", &[batch, tokens, self.latent_dim]);
        sampler::record_ddpm_posterior(
            gpu,
            program,
            "sample.step",
            coef,
            &x0,
            x_t,
            eps.unwrap_or(&x0),
            &next,
        )?;
        Ok((x0, Some(next)))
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
    #[allow(clippy::too_many_arguments)]
    fn record_layers_and_out(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        l: &Layers,
        cond: &Conditioning,
        mut h: Tensor,
        batch: usize,
        tokens: usize,
    ) -> Result<Tensor> {
        let (dm, rows) = (self.d_model, batch * tokens);
        for (i, layer) in l.layers.iter().enumerate() {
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
        l.out.record(gpu, program, &h, &x0, rows)?;
        Ok(x0)
    }
}
