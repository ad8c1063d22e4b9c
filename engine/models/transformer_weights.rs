//! One `nn.TransformerEncoderLayer` on the host: its weights in PyTorch's layouts and its shape
//! and semantics, shared by the per-kernel path (`transformer.rs`) and the fused kernel
//! (`transformer_fused.rs`).

use crate::ops::Activation;

/// Weights of one `nn.TransformerEncoderLayer` in PyTorch's layouts.
#[derive(Debug, Clone)]
pub struct EncoderLayerWeights {
    /// `self_attn.in_proj_weight` `[3d, d]`.
    pub in_proj_weight: Vec<f32>,
    /// `self_attn.in_proj_bias` `[3d]`.
    pub in_proj_bias: Vec<f32>,
    /// `self_attn.out_proj.weight` `[d, d]`.
    pub out_proj_weight: Vec<f32>,
    /// `self_attn.out_proj.bias` `[d]`.
    pub out_proj_bias: Vec<f32>,
    /// `linear1.weight` `[ff, d]`.
    pub linear1_weight: Vec<f32>,
    /// `linear1.bias` `[ff]`.
    pub linear1_bias: Vec<f32>,
    /// `linear2.weight` `[d, ff]`.
    pub linear2_weight: Vec<f32>,
    /// `linear2.bias` `[d]`.
    pub linear2_bias: Vec<f32>,
    /// `norm1.weight`, `norm1.bias` `[d]`.
    pub norm1: (Vec<f32>, Vec<f32>),
    /// `norm2.weight`, `norm2.bias` `[d]`.
    pub norm2: (Vec<f32>, Vec<f32>),
}

/// Shape and semantics of one encoder layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderLayerConfig {
    /// Model width d.
    pub d_model: usize,
    /// Attention heads (d_model must divide by it).
    pub heads: usize,
    /// Feed-forward width.
    pub ff: usize,
    /// Pre-norm (`norm_first=True`) or PyTorch's default post-norm.
    pub norm_first: bool,
    /// Feed-forward activation.
    pub activation: Activation,
    /// Layer-norm epsilon.
    pub eps: f32,
}
