//! The motion autoencoder (SPEC §2): the encoders E and E_B, and the decoder D.

use crate::error::Result;
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::scope::Scope;
use crate::models::transformer::EncoderLayer;
use crate::ops::{conv1d::Conv1d, embedding, upsample, Activation};
use crate::weights::config::{DecoderConfig, EncoderConfig};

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

/// E or E_B: stride-2 conv blocks (time ÷ 2 each), + positional encoding, a transformer.
pub struct MotionEncoder {
    name: String,
    in_features: usize,
    latent_dim: usize,
    blocks: Vec<(Conv1d, Conv1d)>,
    layers: Vec<EncoderLayer>,
}

impl MotionEncoder {
    /// Load `encoder` or `noisy_encoder`.
    pub fn load(gpu: &Gpu, scope: &Scope, cfg: &EncoderConfig, latent_dim: usize) -> Result<Self> {
        let mut blocks = Vec::new();
        let mut i = cfg.in_features;
        for b in 0..cfg.down_blocks {
            let blk = scope.sub(&format!("down.{b}"));
            blocks.push((
                blk.conv1d(gpu, "c1", i, latent_dim, 3, 2, 1, Activation::Relu)?,
                blk.conv1d(gpu, "c2", latent_dim, latent_dim, 1, 1, 0, Activation::Relu)?,
            ));
            i = latent_dim;
        }
        Ok(MotionEncoder {
            name: scope.name(""),
            in_features: cfg.in_features,
            latent_dim,
            blocks,
            layers: scope.transformer(gpu, "tf.layers", &cfg.transformer)?,
        })
    }

    /// Input features per frame.
    pub fn in_features(&self) -> usize {
        self.in_features
    }

    /// Record `z = E(x)` for x `[batch, frames, in_features]`; returns z `[batch, tokens, d]`.
    pub fn record(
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

/// D: + positional encoding, a transformer, upsampling conv blocks (time × 2 each), a k1
/// projection to the joints.
pub struct MotionDecoder {
    latent_dim: usize,
    out_features: usize,
    layers: Vec<EncoderLayer>,
    blocks: Vec<(Conv1d, Conv1d)>,
    proj: Conv1d,
}

impl MotionDecoder {
    /// Load `decoder`.
    pub fn load(gpu: &Gpu, scope: &Scope, cfg: &DecoderConfig, latent_dim: usize) -> Result<Self> {
        let mut blocks = Vec::new();
        for b in 0..cfg.up_blocks {
            let blk = scope.sub(&format!("up.{b}"));
            blocks.push((
                blk.conv1d(gpu, "c1", latent_dim, latent_dim, 3, 1, 1, Activation::Relu)?,
                blk.conv1d(gpu, "c2", latent_dim, latent_dim, 1, 1, 0, Activation::Relu)?,
            ));
        }
        Ok(MotionDecoder {
            latent_dim,
            out_features: cfg.out_features,
            layers: scope.transformer(gpu, "tf.layers", &cfg.transformer)?,
            blocks,
            proj: scope.conv1d(
                gpu,
                "proj",
                latent_dim,
                cfg.out_features,
                1,
                1,
                0,
                Activation::None,
            )?,
        })
    }

    /// Record `h = D(z)` for z `[batch, tokens, d]`; returns h `[batch, frames, out_features]`.
    pub fn record(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        z: &Tensor,
        batch: usize,
        tokens: usize,
    ) -> Result<Tensor> {
        let d = self.latent_dim;
        let pe = Tensor::scratch(gpu, "decoder.pe", &[batch * tokens, d]);
        embedding::record_add_positional(gpu, program, "decoder.pe", z, &pe, batch, tokens, d)?;
        let mut h = record_stack(gpu, program, &self.layers, &pe, batch, tokens, "decoder.tf")?;
        let mut len = tokens;
        for (i, (c1, c2)) in self.blocks.iter().enumerate() {
            let up = Tensor::scratch(gpu, "decoder.up", &[batch, 2 * len, d]);
            upsample::record(
                gpu,
                program,
                &format!("decoder.up.{i}.upsample"),
                &h,
                &up,
                batch,
                len,
                d,
                2,
            )?;
            len *= 2;
            let a = Tensor::scratch(gpu, "decoder.up.c1", &[batch, len, d]);
            c1.record(gpu, program, &up, &a, batch, len)?;
            let b = Tensor::scratch(gpu, "decoder.up.c2", &[batch, len, d]);
            c2.record(gpu, program, &a, &b, batch, len)?;
            h = b;
        }
        let out = Tensor::scratch(gpu, "decoder.out", &[batch, len, self.out_features]);
        self.proj.record(gpu, program, &h, &out, batch, len)?;
        Ok(out)
    }
}
