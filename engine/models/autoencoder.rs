//! The motion autoencoder (SPEC §2): the encoders E and E_B, and the decoder D; with the
//! trajectory path ([`crate::weights::config::PathConfig`]) each carries its path module: the
//! same convolution blocks at the path's width, without a transformer, whose latent features
//! follow the pose's (encoders) or whose output is added to D's (decoder).

use crate::error::Result;
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::scope::Scope;
use crate::models::transformer::EncoderLayer;
use crate::ops::{conv1d::Conv1d, elementwise, embedding, upsample, Activation};
use crate::weights::config::{DecoderConfig, EncoderConfig};

/// A path module's scope and width, where the file has a trajectory path.
pub type PathPart<'a, 'b> = Option<(&'b Scope<'a>, usize)>;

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

fn down_blocks(
    gpu: &Gpu,
    scope: &Scope,
    in_features: usize,
    count: usize,
    width: usize,
) -> Result<Vec<(Conv1d, Conv1d)>> {
    let mut blocks = Vec::new();
    let mut i = in_features;
    for b in 0..count {
        let blk = scope.sub(&format!("down.{b}"));
        blocks.push((
            blk.conv1d(gpu, "c1", i, width, 3, 2, 1, Activation::Relu)?,
            blk.conv1d(gpu, "c2", width, width, 1, 1, 0, Activation::Relu)?,
        ));
        i = width;
    }
    Ok(blocks)
}

impl MotionEncoder {
    /// Load `encoder` or `noisy_encoder` of width `latent_dim`, and with `path` its path module
    /// (`path_encoder` or `noisy_path_encoder`) of the given width.
    pub fn load(
        gpu: &Gpu,
        scope: &Scope,
        path: PathPart,
        cfg: &EncoderConfig,
        latent_dim: usize,
    ) -> Result<Self> {
        let own = |s: &Scope, width: usize, layers: Vec<EncoderLayer>| -> Result<MotionEncoder> {
            Ok(MotionEncoder {
                name: s.name(""),
                in_features: cfg.in_features,
                latent_dim: width,
                blocks: down_blocks(gpu, s, cfg.in_features, cfg.down_blocks, width)?,
                layers,
                path: None,
            })
        };
        let mut e = own(
            scope,
            latent_dim,
            scope.transformer(gpu, "tf.layers", &cfg.transformer)?,
        )?;
        if let Some((ps, width)) = path {
            e.path = Some(Box::new(own(ps, width, Vec::new())?));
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

fn up_blocks(
    gpu: &Gpu,
    scope: &Scope,
    count: usize,
    width: usize,
) -> Result<Vec<(Conv1d, Conv1d)>> {
    let mut blocks = Vec::new();
    for b in 0..count {
        let blk = scope.sub(&format!("up.{b}"));
        blocks.push((
            blk.conv1d(gpu, "c1", width, width, 3, 1, 1, Activation::Relu)?,
            blk.conv1d(gpu, "c2", width, width, 1, 1, 0, Activation::Relu)?,
        ));
    }
    Ok(blocks)
}

impl MotionDecoder {
    /// Load `decoder` of width `latent_dim`, and with `path` its path module (`path_decoder`)
    /// of the given width.
    pub fn load(
        gpu: &Gpu,
        scope: &Scope,
        path: PathPart,
        cfg: &DecoderConfig,
        latent_dim: usize,
    ) -> Result<Self> {
        let own = |s: &Scope, width: usize, layers: Vec<EncoderLayer>| -> Result<MotionDecoder> {
            Ok(MotionDecoder {
                name: s.name(""),
                latent_dim: width,
                out_features: cfg.out_features,
                layers,
                blocks: up_blocks(gpu, s, cfg.up_blocks, width)?,
                proj: s.conv1d(
                    gpu,
                    "proj",
                    width,
                    cfg.out_features,
                    1,
                    1,
                    0,
                    Activation::None,
                )?,
                path: None,
            })
        };
        let mut d = own(
            scope,
            latent_dim,
            scope.transformer(gpu, "tf.layers", &cfg.transformer)?,
        )?;
        if let Some((ps, width)) = path {
            d.path = Some(Box::new(own(ps, width, Vec::new())?));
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
