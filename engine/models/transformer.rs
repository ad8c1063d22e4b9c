//! `nn.TransformerEncoderLayer` on the GPU, with PyTorch's semantics (SPEC §2): fused q|k|v
//! in-projection, scale 1/√head_dim, post-norm or pre-norm, ReLU or GELU feed-forward.

use crate::error::{Error, Result};
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::transformer_fused::{fusion_wanted, FusedEncoderLayer};
pub use crate::models::transformer_weights::{EncoderLayerConfig, EncoderLayerWeights};
use crate::ops::linear::{Epilogue, Linear};
use crate::ops::{attention, layer_norm::LayerNorm, Activation, Film};

/// One encoder layer, weights on the GPU: the fused one-dispatch kernel
/// ([`FusedEncoderLayer`]) where it covers the shapes, else the seven-dispatch path, which is
/// also the tested reference ([`EncoderLayer::unfused`]).
pub struct EncoderLayer {
    name: String,
    cfg: EncoderLayerConfig,
    path: Path,
}

enum Path {
    Fused(FusedEncoderLayer),
    Unfused(Box<Unfused>),
}

/// The seven-dispatch path's weights: one launcher per sub-layer.
struct Unfused {
    in_proj: Linear,
    out_proj: Linear,
    linear1: Linear,
    linear2: Linear,
    norm1: LayerNorm,
    norm2: LayerNorm,
}

fn check_heads(name: &str, cfg: &EncoderLayerConfig) -> Result<()> {
    let d = cfg.d_model;
    if cfg.heads == 0 || !d.is_multiple_of(cfg.heads) {
        return Err(Error::shape(
            name,
            format!("d_model {d} does not divide into {} heads", cfg.heads),
        ));
    }
    Ok(())
}

impl EncoderLayer {
    /// Upload a layer's weights: for the fused kernel where [`fusion_wanted`] says so and
    /// the kernel covers the shapes, else for the seven-dispatch path.
    pub fn new(
        gpu: &Gpu,
        name: &str,
        cfg: EncoderLayerConfig,
        w: &EncoderLayerWeights,
    ) -> Result<Self> {
        if fusion_wanted(gpu)? {
            Self::fused(gpu, name, cfg, w)
        } else {
            Self::unfused(gpu, name, cfg, w)
        }
    }

    /// Upload a layer's weights for the fused kernel, on any adapter, where it covers the
    /// shapes (else for the seven-dispatch path).
    pub fn fused(
        gpu: &Gpu,
        name: &str,
        cfg: EncoderLayerConfig,
        w: &EncoderLayerWeights,
    ) -> Result<Self> {
        check_heads(name, &cfg)?;
        match FusedEncoderLayer::new(gpu, name, cfg, w)? {
            Some(f) => Ok(EncoderLayer {
                name: name.into(),
                cfg,
                path: Path::Fused(f),
            }),
            None => Self::unfused(gpu, name, cfg, w),
        }
    }

    /// Upload a layer's weights for the seven-dispatch path (one kernel per sub-layer): the
    /// reference of the fused kernel, and the path for shapes it does not cover.
    pub fn unfused(
        gpu: &Gpu,
        name: &str,
        cfg: EncoderLayerConfig,
        w: &EncoderLayerWeights,
    ) -> Result<Self> {
        check_heads(name, &cfg)?;
        let d = cfg.d_model;
        let p = |s: &str| format!("{name}.{s}");
        let unfused = Unfused {
            in_proj: Linear::new(
                gpu,
                &p("self_attn.in_proj"),
                &w.in_proj_weight,
                Some(&w.in_proj_bias),
                d,
                3 * d,
                Activation::None,
            )?,
            out_proj: Linear::new(
                gpu,
                &p("self_attn.out_proj"),
                &w.out_proj_weight,
                Some(&w.out_proj_bias),
                d,
                d,
                Activation::None,
            )?,
            linear1: Linear::new(
                gpu,
                &p("linear1"),
                &w.linear1_weight,
                Some(&w.linear1_bias),
                d,
                cfg.ff,
                cfg.activation,
            )?,
            linear2: Linear::new(
                gpu,
                &p("linear2"),
                &w.linear2_weight,
                Some(&w.linear2_bias),
                cfg.ff,
                d,
                Activation::None,
            )?,
            norm1: LayerNorm::new(gpu, &p("norm1"), &w.norm1.0, &w.norm1.1, d, cfg.eps)?,
            norm2: LayerNorm::new(gpu, &p("norm2"), &w.norm2.0, &w.norm2.1, d, cfg.eps)?,
        };
        Ok(EncoderLayer {
            name: name.into(),
            cfg,
            path: Path::Unfused(Box::new(unfused)),
        })
    }

    /// Whether the layer runs as one fused dispatch.
    pub fn is_fused(&self) -> bool {
        matches!(self.path, Path::Fused(_))
    }

    /// The configuration.
    pub fn config(&self) -> &EncoderLayerConfig {
        &self.cfg
    }

    /// Record the layer on `x` `[batch·seq, d]` into `out`. Intermediates are allocated here, once,
    /// when the program is planned.
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        out: &Tensor,
        batch: usize,
        seq: usize,
    ) -> Result<()> {
        self.record_film(gpu, program, x, out, batch, seq, None)
    }

    /// Record the layer followed by a FiLM `[γ | β]` (the denoiser's scene conditioning): one
    /// dispatch on the fused path; on the unfused path the FiLM is fused into the layer's last
    /// kernel (the second norm (post-norm) or the feed-forward's output projection with its
    /// residual (pre-norm)), and the residual adds of a pre-norm layer are the addends of the
    /// output projections, so a layer is 7 dispatches either way, FiLM included.
    #[allow(clippy::too_many_arguments)]
    pub fn record_film(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        out: &Tensor,
        batch: usize,
        seq: usize,
        film: Option<&Tensor>,
    ) -> Result<()> {
        let film = film.map(|gb| Film {
            gamma_beta: gb,
            rows_per_sample: seq,
        });
        let u = match &self.path {
            Path::Fused(f) => return f.record(gpu, program, x, out, batch, seq, film),
            Path::Unfused(u) => u,
        };
        let c = &self.cfg;
        let (d, rows) = (c.d_model, batch * seq);
        let t = |s: &str, cols: usize| {
            Tensor::scratch(gpu, &format!("{}.{s}", self.name), &[rows, cols])
        };
        let qkv = t("qkv", 3 * d);
        let att = t("attention", d);
        let x1 = t("x1", d);
        let hidden = t("ff_hidden", c.ff);
        let label = format!("{}.self_attn.core", self.name);
        if c.norm_first {
            let n1 = t("norm1_out", d);
            let n2 = t("norm2_out", d);
            u.norm1.record(gpu, program, x, None, &n1, rows)?;
            u.in_proj.record(gpu, program, &n1, &qkv, rows)?;
            attention::record(
                gpu,
                program,
                &label,
                &qkv,
                &att,
                batch,
                seq,
                c.heads,
                d / c.heads,
            )?;
            // x1 = x + out_proj(attention), out = x1 + linear2(…): the residuals as addends.
            u.out_proj
                .record_with_addend(gpu, program, &att, Some(x), &x1, rows)?;
            u.norm2.record(gpu, program, &x1, None, &n2, rows)?;
            u.linear1.record(gpu, program, &n2, &hidden, rows)?;
            let epilogue = Epilogue {
                addend: Some(&x1),
                film,
                ..Epilogue::default()
            };
            u.linear2
                .record_fused(gpu, program, &hidden, epilogue, out, rows)
        } else {
            let sa = t("self_attention", d);
            let ffo = t("ff_out", d);
            u.in_proj.record(gpu, program, x, &qkv, rows)?;
            attention::record(
                gpu,
                program,
                &label,
                &qkv,
                &att,
                batch,
                seq,
                c.heads,
                d / c.heads,
            )?;
            u.out_proj.record(gpu, program, &att, &sa, rows)?;
            u.norm1.record(gpu, program, &sa, Some(x), &x1, rows)?;
            u.linear1.record(gpu, program, &x1, &hidden, rows)?;
            u.linear2.record(gpu, program, &hidden, &ffo, rows)?;
            u.norm2
                .record_film(gpu, program, &ffo, Some(&x1), film, out, rows)
        }
    }
}
