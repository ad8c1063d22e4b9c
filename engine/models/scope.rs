//! Reading a model's layers out of a [`Weights`] file by name prefix, the way the checkpoint
//! names them (SPEC §8): `Scope::new(w, "encoder").sub("down.0").conv1d("c1", …)`.

use crate::error::Result;
use crate::gpu::Gpu;
use crate::models::transformer::EncoderLayerWeights;
use crate::models::transformer::{EncoderLayer, EncoderLayerConfig};
use crate::ops::{conv1d::Conv1d, conv3d::Conv3d, linear::Linear, Activation};
use crate::weights::{TransformerConfig, Weights};
use crate::Error;

/// A view of the weights under one name prefix.
#[derive(Clone)]
pub struct Scope<'a> {
    weights: &'a Weights,
    prefix: String,
}

impl<'a> Scope<'a> {
    /// The weights under `prefix` (no trailing dot).
    pub fn new(weights: &'a Weights, prefix: &str) -> Self {
        Scope {
            weights,
            prefix: prefix.into(),
        }
    }

    /// A narrower scope, `prefix.name`.
    pub fn sub(&self, name: &str) -> Scope<'a> {
        Scope {
            weights: self.weights,
            prefix: self.name(name),
        }
    }

    /// The full name of `name` in this scope.
    pub fn name(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.into()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }

    /// A tensor's values.
    pub fn get(&self, name: &str) -> Result<&'a [f32]> {
        self.weights.get(&self.name(name))
    }

    /// `name.weight` `[out, in]` and `name.bias` `[out]` as a linear layer.
    pub fn linear(
        &self,
        gpu: &Gpu,
        name: &str,
        i: usize,
        o: usize,
        act: Activation,
    ) -> Result<Linear> {
        let s = self.sub(name);
        Linear::new(
            gpu,
            &s.prefix,
            s.get("weight")?,
            Some(s.get("bias")?),
            i,
            o,
            act,
        )
    }

    /// `name.weight` `[out, in, k]` and `name.bias` as a Conv1d.
    #[allow(clippy::too_many_arguments)]
    pub fn conv1d(
        &self,
        gpu: &Gpu,
        name: &str,
        i: usize,
        o: usize,
        k: usize,
        stride: usize,
        pad: usize,
        act: Activation,
    ) -> Result<Conv1d> {
        let s = self.sub(name);
        Conv1d::new(
            gpu,
            &s.prefix,
            s.get("weight")?,
            Some(s.get("bias")?),
            i,
            o,
            k,
            stride,
            pad,
            act,
        )
    }

    /// `name.weight` `[out, in, 3, 3, 3]` and `name.bias` as a Conv3d (k3, p1).
    pub fn conv3d(
        &self,
        gpu: &Gpu,
        name: &str,
        i: usize,
        o: usize,
        act: Activation,
    ) -> Result<Conv3d> {
        let s = self.sub(name);
        Conv3d::new(
            gpu,
            &s.prefix,
            s.get("weight")?,
            Some(s.get("bias")?),
            i,
            o,
            act,
        )
    }

    /// An `nn.TransformerEncoderLayer` under `name`.
    pub fn encoder_layer(
        &self,
        gpu: &Gpu,
        name: &str,
        t: &TransformerConfig,
    ) -> Result<EncoderLayer> {
        let (cfg, w) = self.encoder_layer_weights(name, t)?;
        EncoderLayer::new(gpu, &self.name(name), cfg, &w)
    }

    /// The host weights and shape of the `nn.TransformerEncoderLayer` under `name`.
    pub fn encoder_layer_weights(
        &self,
        name: &str,
        t: &TransformerConfig,
    ) -> Result<(EncoderLayerConfig, EncoderLayerWeights)> {
        let s = self.sub(name);
        let v = |n: &str| s.get(n).map(<[f32]>::to_vec);
        let w = EncoderLayerWeights {
            in_proj_weight: v("self_attn.in_proj_weight")?,
            in_proj_bias: v("self_attn.in_proj_bias")?,
            out_proj_weight: v("self_attn.out_proj.weight")?,
            out_proj_bias: v("self_attn.out_proj.bias")?,
            linear1_weight: v("linear1.weight")?,
            linear1_bias: v("linear1.bias")?,
            linear2_weight: v("linear2.weight")?,
            linear2_bias: v("linear2.bias")?,
            norm1: (v("norm1.weight")?, v("norm1.bias")?),
            norm2: (v("norm2.weight")?, v("norm2.bias")?),
        };
        let cfg = EncoderLayerConfig {
            d_model: t.d_model,
            heads: t.heads,
            ff: t.ff,
            norm_first: t.norm_first,
            activation: t.activation.get().ok_or_else(|| Error::Weights {
                file: s.weights.file().into(),
                problems: vec![format!(
                    "{name}: unknown activation {:?}",
                    t.activation.name()
                )],
            })?,
            eps: t.layer_norm_eps as f32,
        };
        Ok((cfg, w))
    }

    /// The `layers` layers of a transformer stack under `name.{i}`.
    pub fn transformer(
        &self,
        gpu: &Gpu,
        name: &str,
        t: &TransformerConfig,
    ) -> Result<Vec<EncoderLayer>> {
        (0..t.layers)
            .map(|i| self.encoder_layer(gpu, &format!("{name}.{i}"), t))
            .collect()
    }
}
