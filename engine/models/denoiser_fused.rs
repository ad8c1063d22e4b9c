//! The denoiser's whole step as one dispatch (`shaders/encoder_layer.wgsl` with a head and a
//! tail): the input projection of x_t, every layer with its FiLM, the output projection x̂0 and
//! the DDPM posterior, one workgroup per sample. Every matrix of the step lives in one weights
//! buffer, and the FiLMs of all layers come from one linear layer on z_S. The per-layer path of
//! [`crate::models::denoiser`] is its tested reference.

use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, Program, Tensor};
use crate::models::transformer::{EncoderLayerConfig, EncoderLayerWeights};
use crate::models::transformer_fused::{
    adapter_binds_enough, layer_key, pack_layer, FusedEncoderLayer, Plan,
};
use crate::ops::linear::{upload_weights4, Linear};
use crate::ops::sampler::DdpmStep;
use crate::ops::{expect_distinct, expect_numel, repack_columns, Activation};

/// The denoiser's step weights packed for the fused kernel.
pub(crate) struct FusedDenoiser {
    cfg: EncoderLayerConfig,
    layers: usize,
    latent: usize,
    w4: Tensor,
    p4: Tensor,
    f16: bool,
    offsets: [u32; 12],
    /// vec4 per layer in `w4` and `p4`.
    layer_w4: u32,
    layer_p4: u32,
    /// (weights, bias) vec4 offsets of the input projection of x_t and of the output projection.
    head: (u32, u32),
    tail: (u32, u32),
    /// All layers' FiLM `[γ_l | β_l]` from z_S in one linear layer (rows of 2·d per layer).
    film: Option<Linear>,
}

/// What a fused step adds to the layers' input: the per-run z_noisy part (+ bias) `[rows, d]`
/// and, for a planned step, the step's rows `[tokens, d]`.
pub(crate) struct HeadAddends<'a> {
    pub z_proj: &'a Tensor,
    pub step: Option<&'a Tensor>,
}

impl FusedDenoiser {
    /// Pack the step: `inp_x` `[d, latent]` (x_t's columns of `inp`, no bias), the layers,
    /// `out` `[latent, d]` with its bias, and the FiLM layers (`[2d, d_S]` each, with biases).
    /// `None` where the kernel does not cover the shapes or the adapter's bindings.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        gpu: &Gpu,
        cfg: EncoderLayerConfig,
        layers: &[EncoderLayerWeights],
        latent: usize,
        inp_x: &[f32],
        out: (&[f32], &[f32]),
        film: &[(&[f32], &[f32])],
        scene_features: usize,
    ) -> Result<Option<Self>> {
        let d = cfg.d_model;
        if !FusedEncoderLayer::supports(&cfg)
            || !adapter_binds_enough(gpu)
            || layers.is_empty()
            || latent == 0
            || !latent.is_multiple_of(4)
            || latent > d
            || latent > cfg.ff
            || (!film.is_empty() && film.len() != layers.len())
        {
            return Ok(None);
        }
        let (mut weights, mut small) = (Vec::new(), Vec::new());
        let mut offsets = [0u32; 12];
        let mut layer_sizes = None;
        for (i, w) in layers.iter().enumerate() {
            let (w0, s0) = (weights.len(), small.len());
            offsets = pack_layer(
                &format!("denoiser.layers.{i}"),
                &cfg,
                w,
                &mut weights,
                &mut small,
            )?;
            let sizes = (weights.len() - w0, small.len() - s0);
            if *layer_sizes.get_or_insert(sizes) != sizes {
                return Err(Error::shape("denoiser", "layers of different sizes"));
            }
        }
        let v4 = |floats: usize| {
            u32::try_from(floats / 4)
                .map_err(|_| Error::shape("denoiser", "the packed step exceeds 2³² vec4 offsets"))
        };
        let (lw, lp) = layer_sizes.unwrap_or_default();
        let head_w = v4(weights.len())?;
        if inp_x.len() != d * latent || out.0.len() != latent * d || out.1.len() != latent {
            return Err(Error::shape(
                "denoiser",
                format!("inp[x_t] or out does not match d {d}, latent {latent}"),
            ));
        }
        weights.extend(repack_columns(inp_x, d, latent));
        let tail_w = v4(weights.len())?;
        weights.extend(repack_columns(out.0, latent, d));
        let head_p = v4(small.len())?;
        small.extend(std::iter::repeat_n(0.0, d));
        let tail_p = v4(small.len())?;
        small.extend_from_slice(out.1);
        // A step too big for one binding runs kernel by kernel, where each matrix is its own.
        if 4 * weights.len() as u64 > gpu.max_tensor_bytes() {
            return Ok(None);
        }
        let (w4, f16) = upload_weights4(gpu, "denoiser.fused.weights", &weights)?;
        let p4 = Tensor::from_f32(gpu, "denoiser.fused.vectors", &[small.len()], &small)?;
        let film = if film.is_empty() {
            None
        } else {
            let mut w = Vec::with_capacity(film.len() * 2 * d * scene_features);
            let mut b = Vec::with_capacity(film.len() * 2 * d);
            for (fw, fb) in film {
                w.extend_from_slice(fw);
                b.extend_from_slice(fb);
            }
            Some(Linear::new(
                gpu,
                "denoiser.film",
                &w,
                Some(&b),
                scene_features,
                film.len() * 2 * d,
                Activation::None,
            )?)
        };
        Ok(Some(FusedDenoiser {
            cfg,
            layers: layers.len(),
            latent,
            w4,
            p4,
            f16,
            offsets,
            layer_w4: v4(lw)?,
            layer_p4: v4(lp)?,
            head: (head_w, head_p),
            tail: (tail_w, tail_p),
            film,
        }))
    }

    /// Every layer's `[γ | β]` from z_S `[rows, d_S]` as one `[rows, layers·2d]`, or `None`
    /// without FiLM.
    pub(crate) fn record_film(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        z_scene: &Tensor,
        rows: usize,
    ) -> Result<Option<Tensor>> {
        let Some(f) = &self.film else {
            return Ok(None);
        };
        let gb = Tensor::scratch(
            gpu,
            "denoiser.film",
            &[rows, self.layers * 2 * self.cfg.d_model],
        );
        f.record(gpu, program, z_scene, &gb, rows)?;
        Ok(Some(gb))
    }

    /// Record one step on x_t `[batch, tokens, latent]`: x̂0, and with `update` the next x_t
    /// by the DDPM posterior (ε where it adds noise). Returns (x̂0, next).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn record_step(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x_t: &Tensor,
        add: HeadAddends<'_>,
        gamma_beta: Option<&Tensor>,
        update: Option<(DdpmStep, Option<&Tensor>)>,
        batch: usize,
        tokens: usize,
    ) -> Result<(Tensor, Option<Tensor>)> {
        let op = "denoiser.step (fused)";
        let (d, rows) = (self.cfg.d_model, batch * tokens);
        let n = rows * self.latent;
        expect_numel(op, "x_t", x_t, n)?;
        expect_numel(op, "z_noisy part", add.z_proj, rows * d)?;
        if let Some(s) = add.step {
            expect_numel(op, "step rows", s, tokens * d)?;
        }
        let film_rows = match (gamma_beta, &self.film) {
            (Some(gb), Some(_)) => {
                let per_row = self.layers * 2 * d;
                let r = gb.numel() / per_row.max(1);
                if (r != 1 && r != batch) || r * per_row != gb.numel() {
                    return Err(Error::shape(
                        op,
                        format!(
                            "γβ {} has {} values for {batch} samples",
                            gb.name(),
                            gb.numel()
                        ),
                    ));
                }
                Some(r)
            }
            (None, None) => None,
            _ => {
                return Err(Error::shape(
                    op,
                    "γβ given to a denoiser without FiLM, or missing for one with it",
                ))
            }
        };
        let x0 = Tensor::scratch(gpu, "denoiser.x0", &[batch, tokens, self.latent]);
        let next = Tensor::scratch(gpu, "sample.x", &[batch, tokens, self.latent]);
        let zeros;
        let step_rows = match add.step {
            Some(s) => s,
            None => {
                zeros = Tensor::zeros(gpu, "denoiser.no_step_rows", &[tokens, d]);
                &zeros
            }
        };
        let eps = update.and_then(|(_, e)| e);
        if let Some(e) = eps {
            expect_numel(op, "ε", e, n)?;
        }
        expect_distinct(op, &next, &[x_t])?;
        let scratch = Tensor::scratch(
            gpu,
            "denoiser.fused.scratch",
            &[batch * FusedEncoderLayer::scratch_floats(&self.cfg, tokens)],
        );
        let step = update.map(|(s, _)| s).unwrap_or(DdpmStep {
            c_x0: 1.0,
            c_xt: 0.0,
            sigma: 0.0,
        });
        let u = |v: usize| v as u32;
        let plan = Plan {
            head: [1, self.head.0, self.head.1, 0],
            tail: [1, self.tail.0, self.tail.1, u(usize::from(eps.is_some()))],
            coef: [step.c_x0, step.c_xt, step.sigma, 0.0],
            misc: [u(self.latent), 0, 0, 0],
            ..Plan::layers(
                &self.cfg,
                self.offsets,
                tokens,
                [
                    u(self.layers),
                    self.layer_w4,
                    self.layer_p4,
                    u(self.layers * 2 * d / 4),
                ],
            )
        };
        let key = layer_key(gpu, "step", &self.cfg, self.f16, tokens, film_rows);
        program.dispatch(
            gpu,
            op,
            key,
            &[
                Binding::Tensor(x_t),
                Binding::Tensor(&self.w4),
                Binding::Tensor(&self.p4),
                Binding::Tensor(&next),
                Binding::Tensor(&scratch),
                Binding::Tensor(gamma_beta.unwrap_or(&self.p4)),
                Binding::Tensor(add.z_proj),
                Binding::Tensor(step_rows),
                Binding::Tensor(eps.unwrap_or(&self.p4)),
                Binding::Tensor(&x0),
                Binding::Uniform(bytemuck::bytes_of(&plan)),
            ],
            [u(batch), 1, 1],
        )?;
        Ok((x0, update.map(|_| next)))
    }
}
