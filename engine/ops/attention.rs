//! Fused multi-head self-attention core (`shaders/attention.wgsl`).

use super::{expect_distinct, expect_numel, grid_1d, groups_of_64};
use crate::error::{Error, Result};
use crate::gpu::{Binding, Gpu, PipelineKey, Program, Tensor};

/// Largest head dimension the kernel holds in registers.
pub const MAX_HEAD_DIM: usize = 128;

/// Record softmax(q kᵀ/√dh) v for every (batch, head, query): `qkv` is the fused in-projection
/// `[batch·seq, 3·heads·head_dim]` (q | k | v), `out` is `[batch·seq, heads·head_dim]`.
#[allow(clippy::too_many_arguments)]
pub fn record(
    gpu: &Gpu,
    program: &mut Program,
    label: &str,
    qkv: &Tensor,
    out: &Tensor,
    batch: usize,
    seq: usize,
    heads: usize,
    head_dim: usize,
) -> Result<()> {
    if head_dim == 0 || head_dim > MAX_HEAD_DIM {
        return Err(Error::shape(
            label,
            format!("head dimension {head_dim} is outside 1..={MAX_HEAD_DIM}"),
        ));
    }
    if seq == 0 || heads == 0 {
        return Err(Error::shape(label, "attention needs seq ≥ 1 and heads ≥ 1"));
    }
    let d = heads * head_dim;
    expect_numel(label, "qkv", qkv, batch * seq * 3 * d)?;
    expect_numel(label, "output", out, batch * seq * d)?;
    expect_distinct(label, out, &[qkv])?;
    // Batch, sequence length and head dimension at run time (see the shader): one pipeline
    // per head count.
    let key = PipelineKey::new("attention", "main").with("H", heads as u32);
    let shape = [batch as u32, seq as u32, head_dim as u32, 0];
    program.dispatch(
        gpu,
        label,
        key,
        &[
            Binding::Tensor(qkv),
            Binding::Tensor(out),
            Binding::Uniform(bytemuck::cast_slice(&shape)),
        ],
        grid_1d(groups_of_64(batch * heads * seq)),
    )
}
