//! The motion autoencoder (SPEC §2): the encoders E and E_B, and the decoder D; with the
//! trajectory path ([`crate::weights::config::PathConfig`]) each carries its path module: the
//! same convolution blocks at the path's width, without a transformer, whose latent features
//! follow the pose's (encoders) or whose output is added to D's (decoder).

use crate::error::Result;
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::load;
use crate::models::transformer::EncoderLayer;
use crate::ops::{conv1d::Conv1d, elementwise, embedding, upsample, Activation};
use crate::weights::config::{DecoderConfig, EncoderConfig};
use crate::weights::manifest::{BlockSpec, DecoderSpec, EncoderSpec};
use crate::weights::Weights;

/// A path module's tensors and width, where the file has a trajectory path.
pub type PathPart<'a, T> = Option<(&'a T, usize)>;

/// Run a stack of encoder layers on `x` `[rows, d]`; returns the last output.
pub(crate) fn record_stack(
    gpu: &Gpu,
    program: &mut Program,
    layers: &[EncoderLayer],
    x: &Tensor,
    batch: usize,
    seq: usize,
    name: &str,
) -> Result<Tensor> {
    let mut h = x.clone();
    for (i, layer) in layers.iter().enumerate() {
        let out = Tensor::scratch(gpu, &format!("{name}.{i}.out"), h.shape());
        layer.record(gpu, program, &h, &out, batch, seq)?;
        h = out;
    }
    Ok(h)
}

/// E or E_B: stride-2 conv blocks (time ÷ 2 each), + positional encoding, a transformer
/// (none in a path module); with a path, its features follow.
pub struct MotionEncoder {
    name: String,
    in_features: usize,
    latent_dim: usize,
    blocks: Vec<(Conv1d, Conv1d)>,
    layers: Vec<EncoderLayer>,
    path: Option<Box<MotionEncoder>>,
}

/// A module's convolution blocks: `c1` (kernel 3, the given stride and padding) then `c2`
/// (kernel 1).
fn blocks(
    gpu: &Gpu,
    w: &Weights,
    specs: &[BlockSpec],
    stride: usize,
) -> Result<Vec<(Conv1d, Conv1d)>> {
    specs
        .iter()
        .map(|b| {
            Ok((
                load::conv1d(gpu, w, &b.c1, stride, 1, Activation::Relu)?,
                load::conv1d(gpu, w, &b.c2, 1, 0, Activation::Relu)?,
            ))
        })
        .collect()
}

impl MotionEncoder {
    /// Load E or E_B (`spec`) of width `latent_dim`, and with `path` its path module
    /// (`path_encoder` or `noisy_path_encoder`) of the given width.
    pub fn load(
        gpu: &Gpu,
        w: &Weights,
        spec: &EncoderSpec,
        path: PathPart<EncoderSpec>,
        cfg: &EncoderConfig,
        latent_dim: usize,
    ) -> Result<Self> {
        let own = |s: &EncoderSpec, width: usize| -> Result<MotionEncoder> {
            Ok(MotionEncoder {
                name: format!("{}.", s.name),
                in_features: cfg.in_features,
                latent_dim: width,
                blocks: blocks(gpu, w, &s.down, 2)?,
                layers: load::transformer(gpu, w, &s.layers, &cfg.transformer)?,
                path: None,
            })
        };
        let mut e = own(spec, latent_dim)?;
        if let Some((ps, width)) = path {
            e.path = Some(Box::new(own(ps, width)?));
        }
        Ok(e)
    }

    /// Input features per frame.
    pub fn in_features(&self) -> usize {
        self.in_features
    }

    /// Features per latent token (the pose's and the path's).
    pub fn out_features(&self) -> usize {
        self.latent_dim + self.path.as_ref().map_or(0, |p| p.latent_dim)
    }

    /// Record `z = E(x)` for x `[batch, frames, in_features]`; returns z
    /// `[batch, tokens, out_features]`.
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        batch: usize,
        frames: usize,
    ) -> Result<Tensor> {
        let z = self.record_own(gpu, program, x, batch, frames)?;
        let Some(path) = &self.path else {
            return Ok(z);
        };
        let zp = path.record_own(gpu, program, x, batch, frames)?;
        let tokens = z.shape()[1];
        let out = Tensor::scratch(
            gpu,
            &format!("{}latent", self.name),
            &[batch, tokens, self.out_features()],
        );
        elementwise::record_concat(
            gpu,
            program,
            &format!("{}concat", self.name),
            &z,
            &zp,
            &out,
            batch * tokens,
            self.latent_dim,
            path.latent_dim,
        )?;
        Ok(out)
    }

    /// This module alone (without its path).
    fn record_own(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        x: &Tensor,
        batch: usize,
        frames: usize,
    ) -> Result<Tensor> {
        let mut h = x.clone();
        let mut len = frames;
        for (c1, c2) in &self.blocks {
            let l1 = c1.out_length(len).unwrap_or(0);
            let a = Tensor::scratch(
                gpu,
                &format!("{}c1", self.name),
                &[batch, l1, self.latent_dim],
            );
            c1.record(gpu, program, &h, &a, batch, len)?;
            let b = Tensor::scratch(
                gpu,
                &format!("{}c2", self.name),
                &[batch, l1, self.latent_dim],
            );
            c2.record(gpu, program, &a, &b, batch, l1)?;
            h = b;
            len = l1;
        }
        let pe = Tensor::scratch(
            gpu,
            &format!("{}pe", self.name),
            &[batch * len, self.latent_dim],
        );
        embedding::record_add_positional(
            gpu,
            program,
            &format!("{}pe", self.name),
            &h,
            &pe,
            batch,
            len,
            self.latent_dim,
        )?;
        let z = record_stack(
            gpu,
            program,
            &self.layers,
            &pe,
            batch,
            len,
            &format!("{}tf", self.name),
        )?;
        z.reshaped(&[batch, len, self.latent_dim])
    }
}

/// D: + positional encoding, a transformer (none in a path module), upsampling conv blocks
/// (time × 2 each), a k1 projection to the joints; with a path, the path module decodes the
/// latent's last features and its output is added.
pub struct MotionDecoder {
    name: String,
    latent_dim: usize,
    out_features: usize,
    layers: Vec<EncoderLayer>,
    blocks: Vec<(Conv1d, Conv1d)>,
    proj: Conv1d,
    path: Option<Box<MotionDecoder>>,
}

impl MotionDecoder {
    /// Load D (`spec`) of width `latent_dim`, and with `path` its path module (`path_decoder`)
    /// of the given width.
    pub fn load(
        gpu: &Gpu,
        w: &Weights,
        spec: &DecoderSpec,
        path: PathPart<DecoderSpec>,
        cfg: &DecoderConfig,
        latent_dim: usize,
    ) -> Result<Self> {
        let own = |s: &DecoderSpec, width: usize| -> Result<MotionDecoder> {
            Ok(MotionDecoder {
                name: format!("{}.", s.name),
                latent_dim: width,
                out_features: cfg.out_features,
                layers: load::transformer(gpu, w, &s.layers, &cfg.transformer)?,
                blocks: blocks(gpu, w, &s.up, 1)?,
                proj: load::conv1d(gpu, w, &s.proj, 1, 0, Activation::None)?,
                path: None,
            })
        };
        let mut d = own(spec, latent_dim)?;
        if let Some((ps, width)) = path {
            d.path = Some(Box::new(own(ps, width)?));
        }
        Ok(d)
    }

    /// Features per latent token it reads (the pose's and the path's).
    pub fn in_features(&self) -> usize {
        self.latent_dim + self.path.as_ref().map_or(0, |p| p.latent_dim)
    }

    /// Record `h = D(z)` for z `[batch, tokens, in_features]`; returns h
    /// `[batch, frames, out_features]`.
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        z: &Tensor,
        batch: usize,
        tokens: usize,
    ) -> Result<Tensor> {
        let Some(path) = &self.path else {
            return self.record_own(gpu, program, z, batch, tokens);
        };
        let (rows, width) = (batch * tokens, self.in_features());
        let part = |offset: usize, cols: usize, what: &str, program: &mut Program| {
            let t = Tensor::scratch(gpu, &format!("{}{what}", self.name), &[batch, tokens, cols]);
            elementwise::record_slice(
                gpu,
                program,
                &format!("{}{what}", self.name),
                z,
                &t,
                rows,
                width,
                offset,
                cols,
            )
            .map(|()| t)
        };
        let zp = part(0, self.latent_dim, "pose", program)?;
        let zq = part(self.latent_dim, path.latent_dim, "path", program)?;
        let hp = self.record_own(gpu, program, &zp, batch, tokens)?;
        let hq = path.record_own(gpu, program, &zq, batch, tokens)?;
        let out = Tensor::scratch(gpu, &format!("{}sum", self.name), hp.shape());
        elementwise::record_add(gpu, program, &format!("{}sum", self.name), &hp, &hq, &out)?;
        Ok(out)
    }

    /// This module alone (without its path), on z `[batch, tokens, latent_dim]`.
    fn record_own(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        z: &Tensor,
        batch: usize,
        tokens: usize,
    ) -> Result<Tensor> {
        let d = self.latent_dim;
        let n = &self.name;
        let pe = Tensor::scratch(gpu, &format!("{n}pe"), &[batch * tokens, d]);
        embedding::record_add_positional(
            gpu,
            program,
            &format!("{n}pe"),
            z,
            &pe,
            batch,
            tokens,
            d,
        )?;
        let mut h = record_stack(
            gpu,
            program,
            &self.layers,
            &pe,
            batch,
            tokens,
            &format!("{n}tf"),
        )?;
        let mut len = tokens;
        for (i, (c1, c2)) in self.blocks.iter().enumerate() {
            let up = Tensor::scratch(gpu, &format!("{n}up"), &[batch, 2 * len, d]);
            upsample::record(
                gpu,
                program,
                &format!("{n}up.{i}.upsample"),
                &h,
                &up,
                batch,
                len,
                d,
                2,
            )?;
            len *= 2;
            let a = Tensor::scratch(gpu, &format!("{n}up.c1"), &[batch, len, d]);
            c1.record(gpu, program, &up, &a, batch, len)?;
            let b = Tensor::scratch(gpu, &format!("{n}up.c2"), &[batch, len, d]);
            c2.record(gpu, program, &a, &b, batch, len)?;
            h = b;
        }
        let out = Tensor::scratch(gpu, &format!("{n}out"), &[batch, len, self.out_features]);
        self.proj.record(gpu, program, &h, &out, batch, len)?;
        Ok(out)
    }
}
