//! Reading a model's layers out of a [`Weights`] file by the names and shapes the manifest
//! gives ([`crate::weights::manifest`]): a loader is handed its part of the manifest and never
//! spells a tensor name.

use crate::error::Result;
use crate::gpu::Gpu;
use crate::models::transformer::EncoderLayerWeights;
use crate::models::transformer::{EncoderLayer, EncoderLayerConfig};
use crate::ops::{conv1d::Conv1d, conv3d::Conv3d, linear::Linear, Activation};
use crate::weights::manifest::{Affine, LayerSpec, TensorSpec};
use crate::weights::{TransformerConfig, Weights};
use crate::Error;

/// A tensor's values.
pub fn values<'a>(w: &'a Weights, t: &TensorSpec) -> Result<&'a [f32]> {
    w.get(&t.name)
}

/// A layer's weight and bias values.
pub fn affine<'a>(w: &'a Weights, a: &Affine) -> Result<(&'a [f32], &'a [f32])> {
    Ok((values(w, &a.weight)?, values(w, &a.bias)?))
}

/// A linear layer `[out, in]`.
pub fn linear(gpu: &Gpu, w: &Weights, a: &Affine, act: Activation) -> Result<Linear> {
    let (weight, bias) = affine(w, a)?;
    Linear::new(
        gpu,
        &a.name,
        weight,
        Some(bias),
        a.inputs(),
        a.outputs(),
        act,
    )
}

/// A Conv1d `[out, in, k]` of the given stride and padding.
pub fn conv1d(
    gpu: &Gpu,
    w: &Weights,
    a: &Affine,
    stride: usize,
    pad: usize,
    act: Activation,
) -> Result<Conv1d> {
    let (weight, bias) = affine(w, a)?;
    Conv1d::new(
        gpu,
        &a.name,
        weight,
        Some(bias),
        a.inputs(),
        a.outputs(),
        a.kernel(),
        stride,
        pad,
        act,
    )
}

/// A Conv3d `[out, in, 3, 3, 3]` (k3, p1).
pub fn conv3d(gpu: &Gpu, w: &Weights, a: &Affine, act: Activation) -> Result<Conv3d> {
    let (weight, bias) = affine(w, a)?;
    Conv3d::new(
        gpu,
        &a.name,
        weight,
        Some(bias),
        a.inputs(),
        a.outputs(),
        act,
    )
}

/// The host weights and shape of one `nn.TransformerEncoderLayer`.
pub fn encoder_layer_weights(
    w: &Weights,
    l: &LayerSpec,
    t: &TransformerConfig,
) -> Result<(EncoderLayerConfig, EncoderLayerWeights)> {
    let v = |a: &Affine| -> Result<(Vec<f32>, Vec<f32>)> {
        let (weight, bias) = affine(w, a)?;
        Ok((weight.to_vec(), bias.to_vec()))
    };
    let (in_proj_weight, in_proj_bias) = v(&l.in_proj)?;
    let (out_proj_weight, out_proj_bias) = v(&l.out_proj)?;
    let (linear1_weight, linear1_bias) = v(&l.linear1)?;
    let (linear2_weight, linear2_bias) = v(&l.linear2)?;
    let weights = EncoderLayerWeights {
        in_proj_weight,
        in_proj_bias,
        out_proj_weight,
        out_proj_bias,
        linear1_weight,
        linear1_bias,
        linear2_weight,
        linear2_bias,
        norm1: v(&l.norm1)?,
        norm2: v(&l.norm2)?,
    };
    let cfg = EncoderLayerConfig {
        d_model: t.d_model,
        heads: t.heads,
        ff: t.ff,
        norm_first: t.norm_first,
        activation: t.activation.get().ok_or_else(|| Error::Weights {
            file: w.file().into(),
            problems: vec![format!(
                "{}: unknown activation {:?}",
                l.name,
                t.activation.name()
            )],
        })?,
        eps: t.layer_norm_eps as f32,
    };
    Ok((cfg, weights))
}

/// One `nn.TransformerEncoderLayer` on the GPU.
pub fn encoder_layer(
    gpu: &Gpu,
    w: &Weights,
    l: &LayerSpec,
    t: &TransformerConfig,
) -> Result<EncoderLayer> {
    let (cfg, weights) = encoder_layer_weights(w, l, t)?;
    EncoderLayer::new(gpu, &l.name, cfg, &weights)
}

/// A transformer stack.
pub fn transformer(
    gpu: &Gpu,
    w: &Weights,
    layers: &[LayerSpec],
    t: &TransformerConfig,
) -> Result<Vec<EncoderLayer>> {
    layers.iter().map(|l| encoder_layer(gpu, w, l, t)).collect()
}
